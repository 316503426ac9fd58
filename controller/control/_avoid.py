"""Compiled adapted-pivot obstacle avoidance (private; see controller.control.avoidance for the math).

One call per control period: control-point positions on the inverse model's (deformed) link 3,
clearances to every hand, per-point pivot velocities (eqs. 2-7), their mapping to the EE through
the rigid 3x3 Jacobians (eq. 11), the combination and normalisation (12-13), the 12 Hz low-pass
of the critical distance and the magnitude (14).
"""

from __future__ import annotations

import numpy as np

from rigsim import kernels as K
from rigsim.dynamics import project
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import kernel
from rigsim.numerics.linalg import lu_solve_inplace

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
# out: v_piv_all (3), d_crit_raw, d_crit_filt, cp index, obstacle index, magnitude
OUT_V, OUT_DRAW, OUT_DFILT, OUT_CP, OUT_OBS, OUT_MAG = 0, 3, 4, 5, 6, 7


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
        "out": (8,),
    }
    return [(name, shapes[name]) for name in AVOID_NAMES]


@kernel
def repulsion_magnitude(d, rho, sigma, vmax):
    """v of eq. (4) for a clearance d [m]."""
    return vmax / (1.0 + np.exp((d * 2.0 / rho - 1.0) * sigma))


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
    A = (ab, al)
    cp_coef = v2(ab, al, 0)
    pivot = v1(ab, al, 1)
    prm = v1(ab, al, 2)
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
    lp = v2(ab, al, 15)
    out = v1(ab, al, 16)
    rho, sigma, vmax, mu, cc = prm[PRM_RHO], prm[PRM_SIGMA], prm[PRM_VMAX], prm[PRM_MU], prm[PRM_C]
    sgn = prm[PRM_NORMAL]
    eps_v = prm[PRM_EPS_V]
    eps_d = prm[PRM_EPS_D]
    n_cp = cp_coef.shape[0]
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv = W[0], W[1], W[2]
    zero = v1(ab, al, 4)
    for i in range(q_ctrl.shape[0]):
        zero[i] = 0.0
    # control-point positions on the (deformed) link 3 of the inverse model
    K.vectors(q_ctrl, zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    for p in range(n_cp):
        K.point_combination(cp_coef[p], ee_k0, val, jac, conv, rp, Jp, wp)
        cp_pos[p, 0] = rp[0]
        cp_pos[p, 1] = rp[1]
    # clearances; the critical pair
    d_crit = 1e300
    best_p = -1
    best_o = -1
    for p in range(n_cp):
        dmin = 1e300
        for o in range(n_obs):
            dx = cp_pos[p, 0] - obstacles[o, 0]
            dy = cp_pos[p, 1] - obstacles[o, 1]
            d = np.sqrt(dx * dx + dy * dy) - obstacles[o, 2]
            if d < dmin:
                dmin = d
            if d < d_crit:
                d_crit = d
                best_p = p
                best_o = o
        cp_dist[p] = dmin
    # 12 Hz low-pass of the critical distance (clamped to a range where v is flat)
    d_in = min(max(d_crit, -rho), 10.0 * rho)
    if lp[2, 0] == 0.0:
        lp[0, 0] = d_in
        lp[1, 0] = 0.0
        lp[2, 0] = 1.0
    x0 = lp[0, 0]
    x1 = lp[1, 0]
    lp[0, 0] = lp_ad[0, 0] * x0 + lp_ad[0, 1] * x1 + lp_bd[0] * d_in
    lp[1, 0] = lp_ad[1, 0] * x0 + lp_ad[1, 1] * x1 + lp_bd[1] * d_in
    d_filt = lp[0, 0]
    out[OUT_DRAW] = d_crit if n_obs > 0 else np.inf
    out[OUT_DFILT] = d_filt
    out[OUT_CP] = best_p
    out[OUT_OBS] = best_o
    for k in range(3):
        out[OUT_V + k] = 0.0
    out[OUT_MAG] = 0.0
    if n_obs == 0:
        return True
    # rigid Jacobians at q_a (eq. 11)
    if not _rigid_jacobians(q_a, P, W, A):
        return False
    q_rigid = v1(ab, al, 3)
    K.vectors(q_rigid, zero, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    K.point_combination(cp_coef[0], ee_k0, val, jac, conv, rp, Jp, wp)
    _map_jacobian(Jp, ee_grad, T, Jef)
    vc0 = 0.0
    vc1 = 0.0
    vc2 = 0.0
    for p in range(n_cp):
        # eqs. 3-6: combined repulsion direction, magnitude of the closest obstacle
        sx = 0.0
        sy = 0.0
        for o in range(n_obs):
            dx = cp_pos[p, 0] - obstacles[o, 0]
            dy = cp_pos[p, 1] - obstacles[o, 1]
            norm = np.sqrt(dx * dx + dy * dy + eps_d * eps_d)
            d = np.sqrt(dx * dx + dy * dy) - obstacles[o, 2]
            v = repulsion_magnitude(d, rho, sigma, vmax)
            sx += v * dx / norm
            sy += v * dy / norm
        snorm = np.sqrt(sx * sx + sy * sy + eps_v * eps_v)
        vmag = repulsion_magnitude(cp_dist[p], rho, sigma, vmax)
        vrx = vmag * sx / snorm
        vry = vmag * sy / snorm
        # eq. 7: normal action (fixed rotation by sgn * pi/2) blended by the pivot sigmoid
        vnx = -sgn * vry
        vny = sgn * vrx
        s = pivot[p] / (1.0 + np.exp((cp_dist[p] * 2.0 / mu - 1.0) * cc))
        vpx = vrx * (1.0 - s) + vnx * s
        vpy = vry * (1.0 - s) + vny * s
        if p == 0:
            vc0 += vpx
            vc1 += vpy
            continue
        # eq. 11: v_ef = J_ef J_m^-1 [v_p; 0]
        K.point_combination(cp_coef[p], ee_k0, val, jac, conv, rp, Jp, wp)
        _map_jacobian(Jp, ee_grad, T, Jm)
        b3[0] = vpx
        b3[1] = vpy
        b3[2] = 0.0
        if not lu_solve_inplace(Jm, b3):
            continue  # a singular control point (motor point: no lever) adds nothing
        for r in range(3):
            s = 0.0
            for k in range(3):
                s += Jef[r, k] * b3[k]
            x3[r] = s
        vc0 += x3[0]
        vc1 += x3[1]
        vc2 += x3[2]
    # eqs. 13-14: direction of the sum, magnitude of the (filtered) critical pair
    cnorm = np.sqrt(vc0 * vc0 + vc1 * vc1 + vc2 * vc2 + eps_v * eps_v)
    mag = repulsion_magnitude(d_filt, rho, sigma, vmax)
    out[OUT_V] = mag * vc0 / cnorm
    out[OUT_V + 1] = mag * vc1 / cnorm
    out[OUT_V + 2] = mag * vc2 / cnorm
    out[OUT_MAG] = mag
    return True
