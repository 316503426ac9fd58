"""Compiled rigid inversion step (private; see controller.control.inversion.RigidInversion).

Newton on F(x) = [c(q); r_ef(q) - y_d,xy; theta_ef(q) - y_d,theta] = 0 over the rigid
coordinates x = (a, b, alpha, beta, gamma) with q_e = 0, then [C; H] q' = [0; y_d'].
"""

from __future__ import annotations

import numpy as np

from rigsim import kernels as K
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import kernel
from rigsim.numerics.linalg import lu_solve_inplace

RIGID_NAMES = ("q", "qd", "ee_coef", "ee_grad", "Jac", "F", "out")
RIGID_OK, RIGID_SINGULAR, RIGID_NOT_CONVERGED, RIGID_NON_FINITE = 0, 1, 2, 3
RIGID_INPUT_NON_FINITE, RIGID_OUTSIDE = 4, 5  # refused inputs; actuators beyond their range


def rigid_shapes(n: int, n3: int) -> list[tuple[str, tuple[int, ...]]]:
    shapes = {
        "q": (n,),
        "qd": (n,),
        "ee_coef": (2 + n3,),
        "ee_grad": (n,),
        "Jac": (5, 5),
        "F": (5,),
        "out": (12,),
    }
    return [(name, shapes[name]) for name in RIGID_NAMES]


@kernel
def _residual(q, y_d, P, W, ee_coef, ee_k0, ee_grad, Jac, F):
    """F and its Jacobian over the 5 rigid coordinates at q (q_e = 0)."""
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv, c, C, cdd, r, J, w = W[0], W[1], W[2], W[7], W[8], W[9], W[19], W[20], W[21]
    zero = W[16]  # tq scratch: a zero velocity
    for i in range(q.shape[0]):
        zero[i] = 0.0
    K.vectors(q, zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    K.constraint(geo, val, jac, conv, c, C, cdd)
    K.point_combination(ee_coef, ee_k0, val, jac, conv, r, J, w)
    th = 0.0
    for i in range(q.shape[0]):
        th += ee_grad[i] * q[i]
    F[0] = c[0]
    F[1] = c[1]
    F[2] = r[0] - y_d[0]
    F[3] = r[1] - y_d[1]
    F[4] = th - y_d[2]
    for j in range(5):
        Jac[0, j] = C[0, j]
        Jac[1, j] = C[1, j]
        Jac[2, j] = J[0, j]
        Jac[3, j] = J[1, j]
        Jac[4, j] = ee_grad[j]


@kernel
def rigid_step(rb, rl, pb, pl, wb, wl, y_d, yd_d, ee_k0, tol, max_iter):
    """Newton to y_d from the current q, then velocities; out = [q_a, q'_a, y_ef, |F|, iters, -]."""
    q = v1(rb, rl, 0)
    qd = v1(rb, rl, 1)
    ee_coef = v1(rb, rl, 2)
    ee_grad = v1(rb, rl, 3)
    Jac = v2(rb, rl, 4)
    F = v1(rb, rl, 5)
    out = v1(rb, rl, 6)
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    n = q.shape[0]
    for i in range(5, n):
        q[i] = 0.0
    converged = False
    res = 0.0
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        _residual(q, y_d, P, W, ee_coef, ee_k0, ee_grad, Jac, F)
        res = 0.0
        for i in range(5):
            res = max(res, abs(F[i]))
        if not np.isfinite(res):
            return RIGID_NON_FINITE
        if res < tol:
            converged = True
            break
        if not lu_solve_inplace(Jac, F):
            return RIGID_SINGULAR
        for i in range(5):
            q[i] -= F[i]
    if not converged:
        return RIGID_NOT_CONVERGED
    # velocities: [C; H] q' = [0; y_d'] with the Jacobian at the solution
    F[0] = 0.0
    F[1] = 0.0
    for d in range(3):
        F[2 + d] = yd_d[d]
    if not lu_solve_inplace(Jac, F):
        return RIGID_SINGULAR
    for i in range(n):
        qd[i] = F[i] if i < 5 else 0.0
    r = W[19]
    out[0] = q[0]
    out[1] = q[1]
    out[2] = q[4]
    out[3] = qd[0]
    out[4] = qd[1]
    out[5] = qd[4]
    out[6] = r[0]
    out[7] = r[1]
    th = 0.0
    for i in range(n):
        th += ee_grad[i] * q[i]
    out[8] = th
    out[9] = res
    out[10] = iterations
    return RIGID_OK


@kernel
def rigid_checked_step(rb, rl, pb, pl, wb, wl, yd, ydv, save, rng, y_d, yd_d, ydd_d, ee_k0, tol, max_iter):
    """The rigid inversion's period (controller.control.inversion.RigidInversion.step) in one call.

    Copies y_d, y_d' into yd, ydv, refuses non-finite inputs, runs :func:`rigid_step` and refuses
    actuators beyond ``rng``; on any failure the rigid buffer is restored from ``save`` (its copy
    before the step). Returns a RIGID_* code.
    """
    for d in range(3):
        yd[d] = y_d[d]
        ydv[d] = yd_d[d]
    for d in range(3):
        if not (np.isfinite(yd[d]) and np.isfinite(ydv[d]) and np.isfinite(ydd_d[d])):
            return RIGID_INPUT_NON_FINITE
    for i in range(rb.shape[0]):
        save[i] = rb[i]
    status = rigid_step(rb, rl, pb, pl, wb, wl, yd, ydv, ee_k0, tol, max_iter)
    if status == RIGID_OK:
        out = v1(rb, rl, 6)
        for k in range(3):
            if abs(out[k]) > rng[k]:
                status = RIGID_OUTSIDE
    if status != RIGID_OK:
        out = v1(rb, rl, 6)
        for k in range(3):  # keep the refused actuators for the message
            save[rb.shape[0] + k] = out[k]
        for i in range(rb.shape[0]):
            rb[i] = save[i]
    return status
