"""Compiled 1 kHz step of the flexible inversion: RK4 over the inverse model (private; see
controller.control.inversion).

One period h [s] (:func:`flexible_step`): the desired output derivatives y_d', y_d'' (x, y [m],
theta [rad] and their rates, inertial frame of :mod:`rigsim.model`) at the step's start and end
are interpolated as a cubic Hermite in y_d' inside the step (:func:`_hermite_inputs`), y_d is
checked against the exact integral of that cubic, and :func:`inverse_rk4_step` integrates the
inverse model (21) of :mod:`controller.control._inverse_model` with classical RK4 (stage
arithmetic: :mod:`rigsim.numerics.rk4`). :func:`inverse_step` then checks health (finite state,
loop residual max|c| [m], servo residual max|y_r - y_d|) and writes the desired actuator states
a, b [m], gamma [rad] and their velocities; a failed step restores the state.

State and stage scratch are the rows :data:`RK_NAMES` of the rk buffer (q, q' of the model's
coordinates; kq, kv stage slopes; tq, tv stage state; out; save).
"""

from __future__ import annotations

import numpy as np

from controller.control._inverse_model import inv_views, inverse_rhs, redefined_output, velocity_projection
from rigsim import kernels as K
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import kernel
from rigsim.numerics.rk4 import RK4_STAGES, rk4_combine, rk4_node, rk4_set_slope, rk4_stage_state


@kernel
def _hermite_inputs(inp, s, h, yd, ydd):
    """Desired y', y'' at fraction s in [0, 1] of the step from cubic Hermite interpolation of y'
    between the step's ends: inp = [y'_0 (3), y''_0 (3), y'_1 (3), y''_1 (3)]."""
    s2 = s * s
    s3 = s2 * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    d00 = (6 * s2 - 6 * s) / h
    d10 = 3 * s2 - 4 * s + 1
    d01 = (-6 * s2 + 6 * s) / h
    d11 = 3 * s2 - 2 * s
    for d in range(3):
        p0 = inp[d]
        m0 = inp[3 + d]
        p1 = inp[6 + d]
        m1 = inp[9 + d]
        yd[d] = h00 * p0 + h10 * h * m0 + h01 * p1 + h11 * h * m1
        ydd[d] = d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1


RK_NAMES = ("q", "qd", "kq", "kv", "tq", "tv", "dq", "ddq", "yd", "ydd", "out", "save")


def rk_shapes(n: int) -> list[tuple[str, tuple[int, ...]]]:
    shapes = {
        "q": (n,),
        "qd": (n,),
        "kq": (4, n),
        "kv": (4, n),
        "tq": (n,),
        "tv": (n,),
        "dq": (n,),
        "ddq": (n,),
        "yd": (3,),
        "ydd": (3,),
        "out": (11,),
        "save": (2 * n,),
    }
    return [(name, shapes[name]) for name in RK_NAMES]


OUT_OK, OUT_SINGULAR, OUT_NON_FINITE, OUT_RESIDUAL = 0, 1, 2, 3
# refused before the RK4 step (nothing changed): non-finite inputs, y_d off the integral of y_d'
OUT_INPUT_NON_FINITE, OUT_INCONSISTENT = 4, 5


@kernel
def flexible_step(rb, rl, pb, pl, wb, wl, ib, il, inp, prev, y_ref, yd, y_d, yd_d, ydd_d, h, c_tol, s_tol, in_tol):
    """The flexible inversion's period (controller.control.inversion.FlexibleInversion.step) in one call.

    inp (12,) is filled with [prev (the last step's y'_d, y''_d), yd_d, ydd_d]; yd (3,) becomes
    the exact integral of the cubic Hermite y'_d over the step from y_ref, and y_d must lie within
    in_tol of it. Then :func:`inverse_step`; on success prev <- (yd_d, ydd_d) and y_ref <- yd.
    Returns an OUT_* code; after OUT_INCONSISTENT the refused gap is in the rk buffer's out[9].
    A refusal changes nothing but inp, yd and that slot.
    """
    for d in range(3):
        inp[d] = prev[d]
        inp[3 + d] = prev[3 + d]
        inp[6 + d] = yd_d[d]
        inp[9 + d] = ydd_d[d]
    for i in range(12):
        if not np.isfinite(inp[i]):
            return OUT_INPUT_NON_FINITE
    for d in range(3):
        if not np.isfinite(y_d[d]):
            return OUT_INPUT_NON_FINITE
    gap = 0.0
    for d in range(3):
        yd[d] = y_ref[d] + 0.5 * h * (inp[d] + inp[6 + d]) + h * h / 12.0 * (inp[3 + d] - inp[9 + d])
        gap = max(gap, abs(y_d[d] - yd[d]))
    if gap > in_tol:
        v1(rb, rl, 10)[9] = gap
        return OUT_INCONSISTENT
    status = inverse_step(rb, rl, pb, pl, wb, wl, ib, il, inp, yd, h, c_tol, s_tol)
    if status == OUT_OK:
        for d in range(3):
            prev[d] = yd_d[d]
            prev[3 + d] = ydd_d[d]
            y_ref[d] = yd[d]
    return status


@kernel
def inverse_step(rb, rl, pb, pl, wb, wl, ib, il, inp, y_d, h, c_tol, s_tol):
    """The whole 1 kHz inversion step: RK4 over h, then health checks and outputs.

    Writes out = [q_a,d (3), q'_a,d (3), y_r (3), max|c|, max|y_r - y_d|] and returns a status
    code (OUT_*); on any failure the state is restored to what it was before the step.
    """
    q = v1(rb, rl, 0)
    qd = v1(rb, rl, 1)
    save = v1(rb, rl, 11)
    out = v1(rb, rl, 10)
    n = q.shape[0]
    for i in range(n):
        save[i] = q[i]
        save[n + i] = qd[i]
    status = OUT_OK
    if not inverse_rk4_step(rb, rl, pb, pl, wb, wl, ib, il, inp, h):
        status = OUT_SINGULAR
    else:
        for i in range(n):
            if not (np.isfinite(q[i]) and np.isfinite(qd[i])):
                status = OUT_NON_FINITE
    if status == OUT_OK:
        P = K.params_views(pb, pl)
        W = K.work_views(wb, wl)
        IW = inv_views(ib, il)
        if not velocity_projection(q, qd, inp[6:9], P, W, IW):
            status = OUT_SINGULAR
        else:
            c, y, qd_new = W[7], IW[15], IW[10]
            c_res = max(abs(c[0]), abs(c[1]))
            s_res = 0.0
            for d in range(3):
                s_res = max(s_res, abs(y[d] - y_d[d]))
                out[6 + d] = y[d]
            out[9] = c_res
            out[10] = s_res
            out[0] = q[0]
            out[1] = q[1]
            out[2] = q[4]
            out[3] = qd_new[0]
            out[4] = qd_new[1]
            out[5] = qd_new[4]
            if not (c_res <= c_tol and s_res <= s_tol):
                status = OUT_RESIDUAL
    if status != OUT_OK:
        for i in range(n):
            q[i] = save[i]
            qd[i] = save[n + i]
    return status


@kernel
def inverse_rk4_step(rb, rl, pb, pl, wb, wl, ib, il, inp, h):
    """One classical RK4 step of the inverse model (21) over h [s], state in the rk buffer.

    inp = [y'_d, y''_d at the step start; y'_d, y''_d at its end]. False on a singular step
    (the state is then only partly advanced: callers restore it, see :func:`inverse_step`).
    """
    q = v1(rb, rl, 0)
    qd = v1(rb, rl, 1)
    kq = v2(rb, rl, 2)
    kv = v2(rb, rl, 3)
    tq = v1(rb, rl, 4)
    tv = v1(rb, rl, 5)
    dq = v1(rb, rl, 6)
    ddq = v1(rb, rl, 7)
    yd = v1(rb, rl, 8)
    ydd = v1(rb, rl, 9)
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    IW = inv_views(ib, il)
    for s in range(RK4_STAGES):
        rk4_stage_state(q, kq, s, h, tq)
        rk4_stage_state(qd, kv, s, h, tv)
        _hermite_inputs(inp, rk4_node(s), h, yd, ydd)
        if not inverse_rhs(tq, tv, yd, ydd, P, W, IW, dq, ddq):
            return False
        rk4_set_slope(kq, s, dq)
        rk4_set_slope(kv, s, ddq)
    rk4_combine(q, kq, h)
    rk4_combine(qd, kv, h)
    return True


@kernel
def inverse_eval(rb, rl, pb, pl, wb, wl, ib, il, yd_d, ydd_d):
    """Evaluate (21) once at the rk buffer's state into its dq, ddq rows (diagnostics, tests)."""
    return inverse_rhs(
        v1(rb, rl, 0),
        v1(rb, rl, 1),
        yd_d,
        ydd_d,
        K.params_views(pb, pl),
        K.work_views(wb, wl),
        inv_views(ib, il),
        v1(rb, rl, 6),
        v1(rb, rl, 7),
    )


@kernel
def output_eval(rb, rl, pb, pl, wb, wl, ib, il):
    """Redefined output, H and h'' at the rk buffer's (q, q') into the inversion buffer's y, H, hdd."""
    q = v1(rb, rl, 0)
    qd = v1(rb, rl, 1)
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    IW = inv_views(ib, il)
    K.vectors(q, qd, P[0], P[1], P[2], P[3], P[4], W[0], W[1], W[2])
    redefined_output(q, qd, P, W, IW[18], IW[19], IW[15], IW[16], IW[17])
