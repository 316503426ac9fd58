"""Compiled adapted-pivot obstacle avoidance (private; see controller.control.avoidance for the math).

One call per control period: control-point positions on the inverse model's (deformed) link 3,
clearances to every hand, per-point pivot velocities (eqs. 2-7), their mapping to the EE through
the rigid 3x3 Jacobians (eq. 11), the combination and normalisation (12-13), the 12 Hz low-pass
of the critical distance and the magnitude (14). Each equation is one helper of
:mod:`controller.control._avoid_equations`; :func:`avoidance_step` composes them with the
buffers and the rigid Jacobians built here.
"""

from __future__ import annotations

import numpy as np

from controller.control import _avoid_equations as E
from controller.control._avoid_equations import repulsion_magnitude as repulsion_magnitude  # re-export
from rigsim import kernels as K
from rigsim.dynamics import project
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import helper, kernel

# params layout
PRM_RHO, PRM_SIGMA, PRM_VMAX, PRM_MU, PRM_C, PRM_NORMAL, PRM_EPS_V, PRM_EPS_D, PRM_O2 = range(9)
AVOID_NAMES = (
    "cp_coef",
    "pivot",
    "prm",
    "q_rigid",
    "zero",
    "rp",
    "Jp",
    "wp",
    "T",
    "Jm",
    "Jef",
    "x3",
    "b3",
    "cp_pos",
    "cp_dist",
    "lp",
    "out",
)
# out: v_piv_all (3), d_crit_raw, d_crit_filt, cp index, obstacle index, magnitude, and the
# critical pair's clearance gradient in actuator space (3): d' = grad . q_a' (0 without hands)
OUT_V, OUT_DRAW, OUT_DFILT, OUT_CP, OUT_OBS, OUT_MAG, OUT_GRAD, OUT_SIZE = 0, 3, 4, 5, 6, 7, 8, 11


def avoid_shapes(n: int, n3: int, n_cp: int) -> list[tuple[str, tuple[int, ...]]]:
    shapes = {
        "cp_coef": (n_cp, 2 + n3),
        "pivot": (n_cp,),
        "prm": (9,),
        "q_rigid": (n,),
        "zero": (n,),
        "rp": (2,),
        "Jp": (2, n),
        "wp": (2,),
        "T": (n, 3),
        "Jm": (3, 3),
        "Jef": (3, 3),
        "x3": (3,),
        "b3": (3,),
        "cp_pos": (n_cp, 2),
        "cp_dist": (n_cp,),
        "lp": (3, 3),
        "out": (OUT_SIZE,),
    }
    return [(name, shapes[name]) for name in AVOID_NAMES]


@kernel
def _rigid_jacobians(q_a, P, W, A):
    """Rigid pose for q_a (q_e = 0) into A's q_rigid and T = dq_rigid/dq_a (n, 3); fills the
    vectors at the rigid pose. False if the loop cannot close."""
    q = v1(A[0], A[1], 3)
    zero = v1(A[0], A[1], 4)
    T = v2(A[0], A[1], 8)
    prm = v1(A[0], A[1], 2)
    n = q.shape[0]
    for i in range(n):
        q[i] = 0.0
        zero[i] = 0.0
    q[0] = q_a[0]
    q[1] = q_a[1]
    q[4] = q_a[2]
    if not project(q, zero, P[0], prm[PRM_O2]):
        return False
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv, c, C, cdd = W[0], W[1], W[2], W[7], W[8], W[9]
    K.vectors(q, zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    K.constraint(geo, val, jac, conv, c, C, cdd)
    # alpha', beta' = -C_dep^-1 C_a q_a'
    m00, m01, m10, m11 = C[0, 2], C[0, 3], C[1, 2], C[1, 3]
    det = m00 * m11 - m01 * m10
    if det == 0.0:
        return False
    for i in range(n):
        for k in range(3):
            T[i, k] = 0.0
    T[0, 0] = 1.0
    T[1, 1] = 1.0
    T[4, 2] = 1.0
    for k in range(3):
        col = (0, 1, 4)[k]
        r0 = -C[0, col]
        r1 = -C[1, col]
        T[2, k] = (m11 * r0 - m01 * r1) / det
        T[3, k] = (m00 * r1 - m10 * r0) / det
    return True


@kernel
def _map_jacobian(J2, grad, T, out3):
    """out3 (3, 3) = [J2 T; grad T] : [v_point; omega_ef] per unit actuator velocity."""
    n = T.shape[0]
    for k in range(3):
        for d in range(2):
            s = 0.0
            for i in range(n):
                s += J2[d, i] * T[i, k]
            out3[d, k] = s
        s = 0.0
        for i in range(n):
            s += grad[i] * T[i, k]
        out3[2, k] = s


@helper
def _point_jacobian(coef, k0, ee_grad, val, jac, conv, rp, Jp, wp, T, out3):
    """Eq. (9)'s mixed Jacobian J_m,p,rigid (3, 3) into out3 for the material point ``coef`` on
    link 3 at the rigid pose whose vectors are in val/jac/conv: [v_p [m/s]; omega_ef [rad/s]]
    per unit actuator velocity (inertial frame); at the EE point it is J_ef,rigid (8a)."""
    K.point_combination(coef, k0, val, jac, conv, rp, Jp, wp)
    _map_jacobian(Jp, ee_grad, T, out3)


@helper
def _clearance_gradient(p, o, Jm, out):
    """The critical pair's clearance rate per unit actuator velocity into out[OUT_GRAD:] (3,):
    d' = n . v_p, n the unit vector from the hand's centre ``o`` (x, y, r) to the control point
    ``p`` (2,) [m], v_p = Jm[:2] q_a' (the point's rigid Jacobian, eq. 9) [m/s per m/s or m/rad];
    zero where the point sits on the hand's centre (no direction)."""
    nx, ny = p[0] - o[0], p[1] - o[1]
    r = (nx * nx + ny * ny) ** 0.5
    if not r > 0.0:
        return
    nx, ny = nx / r, ny / r
    for k in range(3):
        out[OUT_GRAD + k] = nx * Jm[0, k] + ny * Jm[1, k]


@kernel
def avoidance_step(q_ctrl, q_a, obstacles, n_obs, ee_k0, ee_grad, lp_ad, lp_bd, pb, pl, wb, wl, ab, al):
    """The pivot velocity v_piv,all (3,) [m/s, m/s, rad/s] into the avoid buffer's ``out``.

    q_ctrl: model coordinates placing the control points (inverse model's state); q_a: actuator
    positions for the rigid Jacobians; obstacles (>= n_obs, 3): x, y, radius [m]. lp_ad (2, 2),
    lp_bd (2,): the critical-distance low-pass (the buffer's ``lp`` row 0..1 is its state, row 2
    [0] a flag 'initialised'). Returns False if the rigid pose cannot be built.
    """
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    cp_coef = v2(ab, al, 0)
    pivot = v1(ab, al, 1)
    prm = v1(ab, al, 2)
    zero = v1(ab, al, 4)
    rp = v1(ab, al, 5)
    Jp = v2(ab, al, 6)
    wp = v1(ab, al, 7)
    T = v2(ab, al, 8)
    Jm = v2(ab, al, 9)
    Jef = v2(ab, al, 10)
    x3 = v1(ab, al, 11)
    b3 = v1(ab, al, 12)
    cp_pos = v2(ab, al, 13)
    cp_dist = v1(ab, al, 14)
    out = v1(ab, al, 16)
    rho, sigma, vmax, mu, cc = prm[PRM_RHO], prm[PRM_SIGMA], prm[PRM_VMAX], prm[PRM_MU], prm[PRM_C]
    sgn, eps_v, eps_d = prm[PRM_NORMAL], prm[PRM_EPS_V], prm[PRM_EPS_D]
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv = W[0], W[1], W[2]
    for i in range(q_ctrl.shape[0]):
        zero[i] = 0.0
    # control-point positions on the (deformed) link 3 of the inverse model
    K.vectors(q_ctrl, zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    for p in range(cp_coef.shape[0]):
        K.point_combination(cp_coef[p], ee_k0, val, jac, conv, rp, Jp, wp)
        cp_pos[p, 0] = rp[0]
        cp_pos[p, 1] = rp[1]
    d_crit, best_p, best_o = E.critical_pair(cp_pos, obstacles, n_obs, cp_dist)
    d_filt = E.filtered_critical_distance(v2(ab, al, 15), lp_ad, lp_bd, d_crit, rho)
    out[OUT_DRAW] = d_crit if n_obs > 0 else np.inf
    out[OUT_DFILT] = d_filt
    out[OUT_CP] = best_p
    out[OUT_OBS] = best_o
    for k in range(3):
        out[OUT_V + k] = 0.0
        out[OUT_GRAD + k] = 0.0
    out[OUT_MAG] = 0.0
    if n_obs == 0:
        return True
    # the rigid Jacobians at q_a (eqs. 8a, 9)
    if not _rigid_jacobians(q_a, P, W, (ab, al)):
        return False
    K.vectors(v1(ab, al, 3), zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    _point_jacobian(cp_coef[0], ee_k0, ee_grad, val, jac, conv, rp, Jp, wp, T, Jef)
    vc0 = 0.0
    vc1 = 0.0
    vc2 = 0.0
    for p in range(cp_coef.shape[0]):
        vrx, vry = E.repulsive_velocity_all(
            cp_pos[p, 0], cp_pos[p, 1], obstacles, n_obs, cp_dist[p], rho, sigma, vmax, eps_d, eps_v
        )
        vpx, vpy = E.pivot_velocity(vrx, vry, cp_dist[p], pivot[p], mu, cc, sgn)
        if p == 0:  # eq. 12's first term: the EE's own pivot velocity
            if best_p == 0:
                _clearance_gradient(cp_pos[0], obstacles[best_o], Jef, out)
            vc0 += vpx
            vc1 += vpy
            continue
        _point_jacobian(cp_coef[p], ee_k0, ee_grad, val, jac, conv, rp, Jp, wp, T, Jm)
        if p == best_p:
            _clearance_gradient(cp_pos[p], obstacles[best_o], Jm, out)
        if not E.ee_velocity_of_point(Jef, Jm, vpx, vpy, b3, x3):
            continue  # a singular control point (motor point: no lever) adds nothing
        vc0 += x3[0]
        vc1 += x3[1]
        vc2 += x3[2]
    out[OUT_MAG], out[OUT_V], out[OUT_V + 1], out[OUT_V + 2] = E.pivot_velocity_all(
        vc0, vc1, vc2, d_filt, rho, sigma, vmax, eps_v
    )
    return True


@kernel
def rigid_ee_jacobian(q_a, ee_k0, ee_grad, pb, pl, wb, wl, ab, al, J):
    """J_ef,rigid (eq. 8a) at actuator positions q_a into J (3, 3): [v_EE [m/s]; omega [rad/s]]
    per unit actuator velocity (inertial frame), on the avoid buffer's scratch rows (free once
    :func:`avoidance_step` is done). False if the loop cannot close at q_a."""
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    if not _rigid_jacobians(q_a, P, W, (ab, al)):
        return False
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv = W[0], W[1], W[2]
    zero = v1(ab, al, 4)
    for i in range(zero.shape[0]):
        zero[i] = 0.0
    K.vectors(v1(ab, al, 3), zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    _point_jacobian(v2(ab, al, 0)[0], ee_k0, ee_grad, val, jac, conv, v1(ab, al, 5), v2(ab, al, 6), v1(ab, al, 7),
                    v2(ab, al, 8), J)  # fmt: skip
    return True
