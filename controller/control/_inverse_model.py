"""Compiled inverse model of the flexible inversion: redefined output and the right-hand side of
(21) (private; see controller.control.inversion, stepped by controller.control._inverse).

Coordinates and frame are those of :mod:`rigsim.model`: q = [a, b, alpha, beta, gamma, q_e2 (n2),
q_e3 (n3)] with a, b, q_e [m] and angles [rad]; the output y = (x [m], y [m], theta [rad]) in the
inertial frame (x along the rail, origin at slider a's middle, angles counter-clockwise).

Redefined output (eq. 22), weights w = (w_p2, w_r2, w_p3, w_r3):

    r_r = [o + b; 0] + R(beta) [l22; w_p2 sum_j phi2_j q2_j] + R(th~) [l3; w_p3 sum_j phi3_j q3_j]
    th~ = beta + gamma + w_r2 sum_j psi2_j q2_j                     (weighted third-frame angle)
    theta_r = beta + gamma + w_r2 sum_j psi2_j q2_j + w_r3 sum_j psi3_j q3_j

(phi, psi: mode deflection and slope at the link tips). In the model's vector functions
(rigsim.kernels) the link-2 part is B + l22 e2 + w_p2 sum phi2_j m2_j; the link-3 part is
written here with the weighted angle. With all weights 1 it is the end-effector.

Inverse model (eqs. 19-21): with Gamma = [C; H], G^T = [C^T B] and their QR factors,

    theta'  = Q_r1 R_r^-T [0; y_d']                    theta'' = Q_r1 R_r^-T [-c''; y_d'' - h'']
    q'_new  = J_r J_r^T (q' - theta') + theta'                                           (21a)
    q''     = J_r (J_l^T M J_r)^-1 J_l^T (f - M theta'') + theta''                      (21b)

f, c'', h'' are evaluated with q'_new (the velocity that satisfies the constraints). The QR
factors stay implicit (reflectors, rigsim.numerics.linalg); J_r is formed as rows (m, n). B selects the
actuated coordinates a, b, gamma (indices 0, 1, 4), so the null space of G is that of C on the
other n - 3 ("free") coordinates alpha, beta, q_e, padded with zeros: J_l is the orthonormal
basis (m, n - 3) of that small QR. Any orthonormal bases serve: (21) depends on J_r only through
J_r J_r^T and J_r A^-1, and on J_l only through the span of its columns.

The scratch of all this is the inversion buffer (:data:`INV_WORK`, views :func:`inv_views`).
The functions that take the view tuples P, W, IW are helpers (inlined): a kernel call passes
every array of the tuples as separate arguments (~60), measured ~1 us of the 1 kHz step.
"""

from __future__ import annotations

import numpy as np

from rigsim import kernels as K
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import helper, kernel
from rigsim.numerics.linalg import householder_qr, lu_solve_inplace, qr_null_basis, qr_particular

N_C = 2  # loop constraints
N_S = 3  # servo constraints = actuators

N_FREE_SKIP = 3  # coordinates selected by B: a, b, gamma

INV_WORK = (
    "Rr",
    "hr",
    "Jr",
    "Rl",
    "hl",
    "Jl",
    "MJ",
    "b5",
    "th1",
    "th2",
    "qd_new",
    "tmp",
    "A",
    "rhs",
    "piv",
    "y",
    "H",
    "hdd",
    "phi3t",
    "w",
)


def inverse_work_shapes(n: int, n3: int) -> list[tuple[str, tuple[int, ...]]]:
    """Shapes of the inversion scratch rows, in :data:`INV_WORK` order."""
    m = n - N_C - N_S
    mm = max(m, 1)
    shapes = {
        "Rr": (n, N_C + N_S),
        "hr": (2, N_C + N_S),
        "Jr": (mm, n),
        "Rl": (n - N_FREE_SKIP, N_C),
        "hl": (2, N_C),
        "Jl": (mm, n - N_FREE_SKIP),
        "MJ": (mm, n),
        "b5": (N_C + N_S,),
        "th1": (n,),
        "th2": (n,),
        "qd_new": (n,),
        "tmp": (n,),
        "A": (max(m, 1), max(m, 1)),
        "rhs": (max(m, 1),),
        "piv": (max(m, 1),),
        "y": (3,),
        "H": (3, n),
        "hdd": (3,),
        "phi3t": (n3,),
        "w": (4,),
    }
    return [(name, shapes[name]) for name in INV_WORK]


@kernel
def inv_views(ib, il):
    return (
        v2(ib, il, 0),
        v2(ib, il, 1),
        v2(ib, il, 2),
        v2(ib, il, 3),
        v2(ib, il, 4),
        v2(ib, il, 5),
        v2(ib, il, 6),
        v1(ib, il, 7),
        v1(ib, il, 8),
        v1(ib, il, 9),
        v1(ib, il, 10),
        v1(ib, il, 11),
        v2(ib, il, 12),
        v1(ib, il, 13),
        v1(ib, il, 14),
        v1(ib, il, 15),
        v2(ib, il, 16),
        v1(ib, il, 17),
        v1(ib, il, 18),
        v1(ib, il, 19),
    )


@helper
def redefined_output(q, qd, P, W, phi3t, w, y, H, hdd):
    """y_r (3,), H = dy_r/dq (3, n), h'' = H' q' (3,) from vectors already filled for (q, q')."""
    geo, n2, n3, phi2t, psi2t, psi3t = P[0], P[1], P[2], P[3], P[4], P[5]
    val, jac, conv = W[0], W[1], W[2]
    n = q.shape[0]
    l22 = geo[K.GEO_L22]
    l3 = geo[K.GEO_L3]
    wp2, wr2, wp3, wr3 = w[0], w[1], w[2], w[3]
    i2 = K.N_RIGID
    i3 = K.N_RIGID + n2
    # weighted third-frame angle and its (constant) gradient
    th = q[3] + q[4]
    thd = qd[3] + qd[4]
    for j in range(n2):
        th += wr2 * psi2t[j] * q[i2 + j]
        thd += wr2 * psi2t[j] * qd[i2 + j]
    ce = np.cos(th)
    se = np.sin(th)
    dfl = 0.0  # link-3 weighted tip deflection sum phi3_j q3_j
    dfld = 0.0
    for j in range(n3):
        dfl += phi3t[j] * q[i3 + j]
        dfld += phi3t[j] * qd[i3 + j]
    for d in range(2):
        y[d] = val[2, d] + l22 * val[3, d]
        hdd[d] = conv[2, d] + l22 * conv[3, d]
        for i in range(n):
            H[d, i] = jac[2, d, i] + l22 * jac[3, d, i]
        for j in range(n2):
            c = wp2 * phi2t[j]
            y[d] += c * val[4 + j, d]
            hdd[d] += c * conv[4 + j, d]
            for i in range(n):
                H[d, i] += c * jac[4 + j, d, i]
    # link 3: l3 e~ + wp3 dfl n~, e~ = (ce, se), n~ = (-se, ce); d e~ = n~ dth, d n~ = -e~ dth
    y[0] += l3 * ce - wp3 * dfl * se
    y[1] += l3 * se + wp3 * dfl * ce
    # derivative wrt th: l3 n~ - wp3 dfl e~
    ux = -l3 * se - wp3 * dfl * ce
    uy = l3 * ce - wp3 * dfl * se
    H[0, 3] += ux
    H[1, 3] += uy
    H[0, 4] += ux
    H[1, 4] += uy
    for j in range(n2):
        H[0, i2 + j] += wr2 * psi2t[j] * ux
        H[1, i2 + j] += wr2 * psi2t[j] * uy
    for j in range(n3):
        H[0, i3 + j] += -wp3 * phi3t[j] * se
        H[1, i3 + j] += wp3 * phi3t[j] * ce
    # convective: l3 (-thd^2 e~) + wp3 (dfl'' = 0) ... : d2/dt2 (dfl n~) = -2 dfld thd e~ - dfl thd^2 n~
    hdd[0] += -l3 * thd * thd * ce + wp3 * (-2.0 * dfld * thd * ce + dfl * thd * thd * se)
    hdd[1] += -l3 * thd * thd * se + wp3 * (-2.0 * dfld * thd * se - dfl * thd * thd * ce)
    # rotation (linear in q)
    y[2] = th
    for i in range(n):
        H[2, i] = 0.0
    H[2, 3] = 1.0
    H[2, 4] = 1.0
    for j in range(n2):
        H[2, i2 + j] = wr2 * psi2t[j]
    for j in range(n3):
        y[2] += wr3 * psi3t[j] * q[i3 + j]
        H[2, i3 + j] = wr3 * psi3t[j]
    hdd[2] = 0.0


@helper
def _free(r):
    """Coordinate index of the r-th free coordinate (all but a, b, gamma = 0, 1, 4)."""
    return r + 2 if r < 2 else r + N_FREE_SKIP


@helper
def velocity_projection(q, qd, yd_d, P, W, IW):
    """QR of Gamma^T = [C^T H^T] at q, theta' and (21a) q'_new into IW (Rr, hr, Jr, th1, qd_new).

    Leaves c, C (W) and y_r, H (IW) of q filled. False if Gamma is rank deficient.
    """
    Rr, hr, Jr, b5, th1, qd_new, tmp, y, H, hdd, phi3t, w = (
        IW[0],
        IW[1],
        IW[2],
        IW[7],
        IW[8],
        IW[10],
        IW[11],
        IW[15],
        IW[16],
        IW[17],
        IW[18],
        IW[19],
    )
    geo, n2, n3, phi2t, psi2t = P[0], P[1], P[2], P[3], P[4]
    val, jac, conv, c, C, cdd = W[0], W[1], W[2], W[7], W[8], W[9]
    n = q.shape[0]
    k = N_C + N_S
    m = n - k
    K.vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    K.constraint(geo, val, jac, conv, c, C, cdd)
    redefined_output(q, qd, P, W, phi3t, w, y, H, hdd)
    for i in range(n):
        Rr[i, 0] = C[0, i]
        Rr[i, 1] = C[1, i]
        Rr[i, 2] = H[0, i]
        Rr[i, 3] = H[1, i]
        Rr[i, 4] = H[2, i]
    householder_qr(Rr, hr)
    for i in range(k):
        if abs(Rr[i, i]) < 1e-12:
            return False
    qr_null_basis(Rr, hr, Jr)
    # theta' = Q_r1 R_r^-T [0; y_d']
    b5[0] = 0.0
    b5[1] = 0.0
    for d in range(3):
        b5[2 + d] = yd_d[d]
    qr_particular(Rr, hr, b5, th1)
    # (21a): q'_new = J_r J_r^T (q' - theta') + theta'
    for i in range(n):
        tmp[i] = qd[i] - th1[i]
        qd_new[i] = th1[i]
    for a in range(m):
        s = 0.0
        for i in range(n):
            s += Jr[a, i] * tmp[i]
        for i in range(n):
            qd_new[i] += Jr[a, i] * s
    return True


@helper
def inverse_rhs(q, qd, yd_d, ydd_d, P, W, IW, dq, ddq):
    """Right-hand side of the inverse model (21) at state (q, q'), desired output derivatives
    yd_d (3,), ydd_d (3,): dq = q'_new, ddq = q''. False if a decomposition is singular."""
    Rr, hr, Jr, Rl, hl, Jl, MJ, b5, th1, th2, qd_new, tmp, A, rhs, piv, y, H, hdd, phi3t, w = IW
    geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De = P
    val, jac, conv, g3, Yg, M, F, c, C, cdd = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7], W[8], W[9]
    n = q.shape[0]
    k = N_C + N_S
    m = n - k
    nf = n - N_FREE_SKIP
    if not velocity_projection(q, qd, yd_d, P, W, IW):
        return False
    # dynamics at (q, q'_new); val, jac are those of q from velocity_projection
    K.mass_and_forces_filled(
        q, qd_new, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De, val, jac, conv, g3, Yg, M, F
    )
    K.constraint(geo, val, jac, conv, c, C, cdd)
    redefined_output(q, qd_new, P, W, phi3t, w, y, H, hdd)
    # theta'' = Q_r1 R_r^-T [-c''; y_d'' - h'']
    b5[0] = -cdd[0]
    b5[1] = -cdd[1]
    for d in range(3):
        b5[2 + d] = ydd_d[d] - hdd[d]
    qr_particular(Rr, hr, b5, th2)
    # J_l: null space of G = [C; B^T], i.e. of C on the free coordinates
    for r in range(nf):
        Rl[r, 0] = C[0, _free(r)]
        Rl[r, 1] = C[1, _free(r)]
    householder_qr(Rl, hl)
    qr_null_basis(Rl, hl, Jl)
    # tmp = f - M theta'', MJ = (M J_r)^T
    for i in range(n):
        s = F[i]
        for j in range(n):
            s -= M[i, j] * th2[j]
        tmp[i] = s
    for b in range(m):
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += M[i, j] * Jr[b, j]
            MJ[b, i] = s
    # A = J_l^T M J_r (m x m), rhs = J_l^T tmp
    for a in range(m):
        s = 0.0
        for r in range(nf):
            s += Jl[a, r] * tmp[_free(r)]
        rhs[a] = s
        for b in range(m):
            s = 0.0
            for r in range(nf):
                s += Jl[a, r] * MJ[b, _free(r)]
            A[a, b] = s
    if not lu_solve_inplace(A, rhs):
        return False
    for i in range(n):
        s = th2[i]
        for a in range(m):
            s += Jr[a, i] * rhs[a]
        ddq[i] = s
        dq[i] = qd_new[i]
    return True
