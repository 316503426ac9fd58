"""Compiled kernels of the flexible multibody model (private; see :mod:`rigsim.model`).

The model is written over a small set of planar *vector functions* v_k(q) of the coordinates
q = [a, b, alpha, beta, gamma, q_e2 (n2), q_e3 (n3)]:

    k = 0        A     = (a, 0)                        slider a / link 1 origin
    k = 1        e1    = R(alpha) e_x                   link 1 axis
    k = 2        B     = (o + b, 0)                     slider b / link 2 origin
    k = 3        e2    = R(beta) e_x                    link 2 chord axis
    k = 4 + j    m2_j  = q_e2,j R(beta) e_y             link 2 mode j
    k = 4 + n2   P_M   = B + l22 e2 + sum_j phi2_j m2_j motor point = link 3 origin
    k = 5 + n2   e3    = R(theta3) e_x                  link 3 tangent axis
    k = 6+n2+j   m3_j  = q_e3,j R(theta3) e_y           link 3 mode j

with theta3 = beta + gamma + sum_j psi2_j q_e2,j. Every material point of link L is a linear
combination r(x) = sum_k N_k(x) v_k of its block of vectors with the basis N = [1, x, phi_1..]
(the FE-interpolated mode shapes), so with the mass-weighted Gram matrices G_L of those bases the
kinetic energy is exactly T = 1/2 sum_L sum_kl G_L,kl v_k' . v_l' (+ rotary inertias on linear
angles). Lagrange's equations then give, with V_k = dv_k/dq and the convective accelerations
w_k = (dV_k/dt) q' (q'' = 0):

    M = sum_L sum_kl G_kl V_k^T V_l + sum_r J_r g_r g_r^T
    f = -sum_L sum_kl G_kl V_k^T w_l - K q_e - D q_e'

The V_k are sparse and of low rank: A -> a, e1 -> alpha, B -> b, e2 -> beta, m2_j -> beta, q2_j,
P_M -> b, beta, q2_*, and with g3 = d theta3/dq (beta, gamma, q2_*) d e3/dq = n3 g3^T,
d m3_j/dq = n3 e_q3j^T - q3_j e3 g3^T (n = R(theta) e_y). Each link's block is a floating frame
(origin, axis, modes), so :func:`mass_and_forces` forms each link's inertia and forces in the
frame's body velocities, where they have a closed form, and maps them back through the Jacobians
of the origin and the frame angle (:func:`_frame_block`); only M's upper triangle is computed.

Units and frame: a, b and the modal coordinates [m], angles [rad]; vectors in the inertial
frame of :mod:`rigsim.model` (x along the rail, origin at slider a's middle); M and f in those
coordinates (entries in kg, kg m or kg m^2; N or N m). Also here: the loop constraint c(q) and
its derivatives (:func:`constraint`), point combinations of the vectors
(:func:`point_combination`) and the row order of the flat parameter and work buffers. The dense
solves with M (Cholesky, substitution) are generic: :mod:`rigsim.numerics.linalg`.

Second order (:mod:`rigsim.second_order`, when the parameter row ``order`` is 2): links 2 and 3
get pair vectors s_p = q_i q_j e (p over i <= j, e the link's axis) after the rows above, link 3's
first (k = 6 + n2 + n3 + p, so that link 3's block stays contiguous), then link 2's; P_M gains
sum_p cM2_p s2_p and O2 sum_p cO2_p s2_p (the loop closure). Those two links' blocks then hold
[O, e, m_j, s_p], whose inertia :func:`_frame_block` forms over the extended Gram matrix in the
body velocities, in closed form as for the linear blocks; the geometric stiffening adds -dV4/dq. The ``model_*``
kernels take the flat buffers and serve both variants.

All kernels write into caller-provided arrays: nothing is allocated per call.
"""

from __future__ import annotations

import numpy as np

from rigsim.numerics.flat import v1, v2, v3
from rigsim.numerics.jit import helper, kernel

# geo layout: o, l1, l21, l22, l3
GEO_O, GEO_L1, GEO_L21, GEO_L22, GEO_L3 = 0, 1, 2, 3, 4
N_RIGID = 5  # a, b, alpha, beta, gamma
IDX_BETA = 3


@helper
def _axis_convective(k, thd, val, conv):
    """Convective acceleration -thd^2 e of the axis e = val[k] of a frame turning at thd."""
    conv[k, 0] = -thd * thd * val[k, 0]
    conv[k, 1] = -thd * thd * val[k, 1]


@helper
def _modes(k0, nm, iq0, q, c, s, val, jac):
    """Mode vectors m_j = q_j n, n = R(theta) e_y = (-s, c), j < nm, into rows k0 + j.

    Writes their value and d/dq_j column (n); the angle part of the Jacobian (-q_j e g^T) is the
    caller's.
    """
    for j in range(nm):
        k = k0 + j
        qj = q[iq0 + j]
        val[k, 0] = -qj * s
        val[k, 1] = qj * c
        jac[k, 0, iq0 + j] = -s
        jac[k, 1, iq0 + j] = c


@helper
def _modes_convective(k0, nm, iq0, q, qd, ka, thd, val, conv):
    """Convective accelerations of the mode vectors of :func:`_modes` (rows k0 + j) of the frame
    whose axis e = (c, s) is val[ka] and which turns at thd."""
    c = val[ka, 0]
    s = val[ka, 1]
    for j in range(nm):
        k = k0 + j
        qj = q[iq0 + j]
        qdj = qd[iq0 + j]
        conv[k, 0] = -2.0 * qdj * thd * c + qj * thd * thd * s
        conv[k, 1] = -2.0 * qdj * thd * s - qj * thd * thd * c


@kernel
def _motor_point(geo, n2, phi2t, val, jac):
    """P_M = B + l22 e2 + sum_j phi2_j m2_j (row 4 + n2) from the filled link 2 rows.

    Its Jacobian has only the columns b (from B), beta (from e2 and the m2_j) and q2_j.
    """
    kM = 4 + n2
    l22 = geo[GEO_L22]
    jac[kM, 0, 1] = 1.0
    for d in range(2):
        val[kM, d] = val[2, d] + l22 * val[3, d]
        jac[kM, d, 3] = l22 * jac[3, d, 3]
        for j in range(n2):
            val[kM, d] += phi2t[j] * val[4 + j, d]
            jac[kM, d, 3] += phi2t[j] * jac[4 + j, d, 3]
            jac[kM, d, N_RIGID + j] = phi2t[j] * jac[4 + j, d, N_RIGID + j]


@helper
def _add_outer_angle(jac, k, ux, uy, n2, psi2t):
    """jac[k] += u g3^T, g3 = d theta3/dq = e_beta + e_gamma + sum psi2_j e_q2j."""
    jac[k, 0, 3] += ux
    jac[k, 1, 3] += uy
    jac[k, 0, 4] += ux
    jac[k, 1, 4] += uy
    for j in range(n2):
        jac[k, 0, N_RIGID + j] += psi2t[j] * ux
        jac[k, 1, N_RIGID + j] += psi2t[j] * uy


@kernel
def _fill_positions(q, geo, n2, n3, phi2t, psi2t, val, jac):
    """val and jac of :func:`vectors` (they depend on q only): zero them, then write the (few)
    nonzeros of each row."""
    val[:] = 0.0
    jac[:] = 0.0
    i2 = N_RIGID
    i3 = N_RIGID + n2
    # link 1: A = (a, 0), e1 = R(alpha) e_x
    val[0, 0] = q[0]
    jac[0, 0, 0] = 1.0
    ca = np.cos(q[2])
    sa = np.sin(q[2])
    val[1, 0] = ca
    val[1, 1] = sa
    jac[1, 0, 2] = -sa
    jac[1, 1, 2] = ca
    # link 2: B = (o + b, 0), e2 = R(beta) e_x, m2_j = q2_j R(beta) e_y
    val[2, 0] = geo[GEO_O] + q[1]
    jac[2, 0, 1] = 1.0
    cb = np.cos(q[3])
    sb = np.sin(q[3])
    val[3, 0] = cb
    val[3, 1] = sb
    jac[3, 0, 3] = -sb
    jac[3, 1, 3] = cb
    _modes(4, n2, i2, q, cb, sb, val, jac)
    for j in range(n2):
        qj = q[i2 + j]
        jac[4 + j, 0, 3] = -qj * cb
        jac[4 + j, 1, 3] = -qj * sb
    _motor_point(geo, n2, phi2t, val, jac)
    # link 3: e3 = R(theta3) e_x, theta3 = beta + gamma + sum psi2_j q2_j (linear in q)
    th3 = q[3] + q[4]
    for j in range(n2):
        th3 += psi2t[j] * q[i2 + j]
    c3 = np.cos(th3)
    s3 = np.sin(th3)
    ke3 = 5 + n2
    val[ke3, 0] = c3
    val[ke3, 1] = s3
    # d e3 / dq = n3 g3^T with g3 = d theta3 / dq; m3_j likewise gets -q3_j e3 g3^T
    _add_outer_angle(jac, ke3, -s3, c3, n2, psi2t)
    _modes(6 + n2, n3, i3, q, c3, s3, val, jac)
    for j in range(n3):
        qj = q[i3 + j]
        _add_outer_angle(jac, 6 + n2 + j, -qj * c3, -qj * s3, n2, psi2t)


@kernel
def _fill_convective(q, qd, geo, n2, n3, phi2t, psi2t, val, conv):
    """conv of :func:`vectors` from val (filled at the same q by :func:`_fill_positions`) and q'."""
    conv[:] = 0.0
    i2 = N_RIGID
    i3 = N_RIGID + n2
    _axis_convective(1, qd[2], val, conv)
    bed = qd[3]
    _axis_convective(3, bed, val, conv)
    _modes_convective(4, n2, i2, q, qd, 3, bed, val, conv)
    kM = 4 + n2
    l22 = geo[GEO_L22]
    for d in range(2):
        conv[kM, d] = l22 * conv[3, d]
        for j in range(n2):
            conv[kM, d] += phi2t[j] * conv[4 + j, d]
    th3d = bed + qd[4]
    for j in range(n2):
        th3d += psi2t[j] * qd[i2 + j]
    ke3 = 5 + n2
    _axis_convective(ke3, th3d, val, conv)
    _modes_convective(6 + n2, n3, i3, q, qd, ke3, th3d, val, conv)


@helper
def _fill_vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv):
    """Body of :func:`vectors`."""
    _fill_positions(q, geo, n2, n3, phi2t, psi2t, val, jac)
    _fill_convective(q, qd, geo, n2, n3, phi2t, psi2t, val, conv)


@kernel
def vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv):
    """Fill val (K, 2), jac (K, 2, n) and conv (K, 2) for all vector functions (module doc)."""
    _fill_vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv)


@kernel
def theta3_gradient(n, n2, psi2t, out):
    """out = d theta3 / dq (constant)."""
    for i in range(n):
        out[i] = 0.0
    out[3] = 1.0
    out[4] = 1.0
    for j in range(n2):
        out[N_RIGID + j] = psi2t[j]


@kernel
def _frame_block(G, k0, nm, npair, kp, q, iq0, c0, c1, val, jac, conv, Y, M, f, da0, dc):
    """Upper triangle of M += sum_kl G_kl V_k^T V_l; f -= sum_kl G_kl V_k^T w_l over one link.

    A link's vectors form a floating frame: origin O (row k0), axis e = R(theta) e_x (row
    k0 + 1) and modes m_j = q_j n with n = R(theta) e_y (rows k0 + 2 + j, coordinates iq0 + j).
    In the body velocities u = [O', theta', q_j'] their Jacobians Jc_k are constant-sparse
    (O: I_2 on O'; e: n on theta'; m_j: -q_j e on theta', n on q_j'), so with e.n = 0 and
    |e| = |n| = 1 the link's inertia in u is (G indices of the modes shifted by 2)

        Ml[O, O] = G00 I_2,   Ml[O, th] = a = G01 n - (sum_j G0j q_j) e,   Ml[O, q_j] = G0j n,
        Ml[th, th] = G11 + sum_ij Gij q_i q_j,   Ml[th, q_j] = G1j,   Ml[q_i, q_j] = Gij,

    and M += R^T Ml R, f += R^T fl with R = du/dq (rows V_O, the angle gradient g and the unit
    rows of the q_j) and fl = -sum_k Jc_k^T W_k, W_k = sum_l G_kl w_l. g is read off the axis
    Jacobian (V_e = n g^T, so g = V_e^T n). V_O and g must vanish outside the columns
    [c0, c1), which lie before the mode columns (c1 <= iq0). Y (2, n) is scratch: Y[0] = g and
    Y[1] = V_O^T a on [c0, c1).

    Second order: ``npair`` > 0 pair vectors s_p = Q_p e, Q_p = q_i q_j (i <= j, rows kp + p,
    G indices 2 + nm + p) with Jc = [0 | Q_p n | e D_p], D_p = dQ_p/dq_e. With the sums
    a_k = sum_p G_kp Q_p and d_k = sum_p G_kp D_p (k = 0, 1, the modes) they add

        Ml[O, th] += a_0 n,   Ml[O, q_l] += d_0,l e,   Ml[th, th] += 2 a_1 + sum_pp' G_pp' Q_p Q_p',
        Ml[th, q_l] += a_(m_l) - sum_j q_j d_(m_j),l,   Ml[q_l, q_l'] += sum_pp' G_pp' D_p,l D_p',l'

    (e.n = 0 removes the rest), every W_k sums over the pairs too, and the pairs' own rows give
    fl[th] -= Q_p n.W_p, fl[q_l] -= D_p,l e.W_p. The caller passes da0 = a_0 and
    dc = 2 a_1 + sum_pp' G_pp' Q_p Q_p' (:func:`_pair_sums`; zeros without pairs) and adds the
    mode-column terms after the block (:func:`_frame_pairs`, which reads g from Y[0]).
    """
    ex = val[k0 + 1, 0]
    ey = val[k0 + 1, 1]
    nx = -ey
    ny = ex
    nv = 2 + nm
    # state-dependent entries of Ml
    s0 = 0.0
    c = G[1, 1]
    for i in range(nm):
        qi = q[iq0 + i]
        s0 += G[0, 2 + i] * qi
        for j in range(nm):
            c += G[2 + i, 2 + j] * qi * q[iq0 + j]
    ax = G[0, 1] * nx - s0 * ex
    ay = G[0, 1] * ny - s0 * ey
    if npair > 0:
        c += dc
        ax += da0 * nx
        ay += da0 * ny
    # fl: origin (fox, foy) and angle (fth); the modes' entries go straight into f
    fox = 0.0
    foy = 0.0
    fth = 0.0
    pi_ = 0  # the pair (pi_, pj_) of row k >= nv
    pj_ = 0
    for k in range(nv + npair):
        wx = 0.0
        wy = 0.0
        for l in range(nv + npair):
            row = k0 + l if l < nv else kp + l - nv
            wx += G[k, l] * conv[row, 0]
            wy += G[k, l] * conv[row, 1]
        if k == 0:
            fox = -wx
            foy = -wy
        elif k == 1:
            fth -= nx * wx + ny * wy
        elif k < nv:
            fth += q[iq0 + k - 2] * (ex * wx + ey * wy)
            f[iq0 + k - 2] -= nx * wx + ny * wy
        else:
            qi = q[iq0 + pi_]
            qj = q[iq0 + pj_]
            we = ex * wx + ey * wy
            fth -= qi * qj * (nx * wx + ny * wy)
            f[iq0 + pi_] -= qj * we
            f[iq0 + pj_] -= qi * we
            pj_ += 1
            if pj_ == nm:
                pi_ += 1
                pj_ = pi_
    # R^T Ml R and R^T fl on the columns [c0, c1) and the mode columns
    for i in range(c0, c1):
        Y[0, i] = nx * jac[k0 + 1, 0, i] + ny * jac[k0 + 1, 1, i]
        Y[1, i] = ax * jac[k0, 0, i] + ay * jac[k0, 1, i]
    g00 = G[0, 0]
    for i in range(c0, c1):
        oxi = jac[k0, 0, i]
        oyi = jac[k0, 1, i]
        gi = Y[0, i]
        if oxi == 0.0 and oyi == 0.0 and gi == 0.0:
            continue
        pi = Y[1, i]
        f[i] += fox * oxi + foy * oyi + fth * gi
        for j in range(i, c1):
            M[i, j] += g00 * (oxi * jac[k0, 0, j] + oyi * jac[k0, 1, j]) + pi * Y[0, j] + gi * (Y[1, j] + c * Y[0, j])
        oni = nx * oxi + ny * oyi
        for j in range(nm):
            M[i, iq0 + j] += G[0, 2 + j] * oni + G[1, 2 + j] * gi
    for i in range(nm):
        for j in range(i, nm):
            M[iq0 + i, iq0 + j] += G[2 + i, 2 + j]


@kernel
def _pair_sums(G, nm, q, iq0, pa, pd, pq, pD):
    """The pair products Q_p = q_i q_j (pq), their gradients D_p = dQ_p/dq_e (pD) and the sums
    a_k = sum_p G[k, nv + p] Q_p (pa), d_k = sum_p G[k, nv + p] D_p (pd) over a block's rows k
    (nv = 2 + nm; see :func:`_frame_block`)."""
    nv = 2 + nm
    npair = nm * (nm + 1) // 2
    p = 0
    for i in range(nm):
        qi = q[iq0 + i]
        for j in range(i, nm):
            qj = q[iq0 + j]
            pq[p] = qi * qj
            for l in range(nm):
                pD[p, l] = 0.0
            pD[p, i] += qj
            pD[p, j] += qi
            p += 1
    for k in range(nv + npair):
        acc = 0.0
        for l in range(nm):
            pd[k, l] = 0.0
        for p in range(npair):
            g = G[k, nv + p]
            acc += g * pq[p]
            for l in range(nm):
                pd[k, l] += g * pD[p, l]
        pa[k] = acc


@kernel
def _frame_pairs(nm, k0, iq0, c0, c1, q, jac, ex, ey, Y, M, pa, pd, pD):
    """The pair terms of :func:`_frame_block` on M's mode columns, from :func:`_pair_sums`:
    Ml[O, q_l] = d_0,l e, Ml[th, q_l] = a_(m_l) - sum_j q_j d_(m_j),l, Ml[q_l, q_l'] =
    sum_p D_p,l d_(s_p),l'; Y[0] = g on [c0, c1)."""
    nv = 2 + nm
    npair = nm * (nm + 1) // 2
    for l in range(nm):
        d0 = pd[0, l]
        t = pa[2 + l]
        for j in range(nm):
            t -= q[iq0 + j] * pd[2 + j, l]
        for i in range(c0, c1):
            M[i, iq0 + l] += d0 * (ex * jac[k0, 0, i] + ey * jac[k0, 1, i]) + t * Y[0, i]
        for l2 in range(l, nm):
            acc = 0.0
            for p in range(npair):
                acc += pD[p, l] * pd[nv + p, l2]
            M[iq0 + l, iq0 + l2] += acc


@kernel
def _frame_block_second_order(G, k0, nm, kp, q, iq0, c0, c1, val, jac, conv, Y, M, f, pa, pd, pq, pD):
    """:func:`_frame_block` of a link with its pair vectors (rows kp + p) over the extended Gram G."""
    nv = 2 + nm
    npair = nm * (nm + 1) // 2
    _pair_sums(G, nm, q, iq0, pa, pd, pq, pD)
    dc = 2.0 * pa[1]
    for p in range(npair):
        dc += pq[p] * pa[nv + p]
    _frame_block(G, k0, nm, npair, kp, q, iq0, c0, c1, val, jac, conv, Y, M, f, pa[0], dc)
    _frame_pairs(nm, k0, iq0, c0, c1, q, jac, val[k0 + 1, 0], val[k0 + 1, 1], Y, M, pa, pd, pD)


@kernel
def _rotary_inertias(g3, psi3t, i3, n3, j_rotor, j_grip, M):
    """Upper triangle of M += j_rotor g3 g3^T + j_grip h h^T: rotor on theta3, gripper on
    theta3 + sum_j psi3_j q3_j, so h = g3 + sum_j psi3_j e_q3j (g3 vanishes outside [beta, i3))."""
    j_both = j_rotor + j_grip
    for i in range(IDX_BETA, i3):
        for j in range(i, i3):
            M[i, j] += j_both * g3[i] * g3[j]
        for j in range(n3):
            M[i, i3 + j] += j_grip * g3[i] * psi3t[j]
    for i in range(n3):
        for j in range(i, n3):
            M[i3 + i, i3 + j] += j_grip * psi3t[i] * psi3t[j]


@kernel
def _mass_and_forces_from_vectors(
    q, qd, n2, n3, psi2t, psi3t, G1, G2, G3, rot_inertia, Ke, De, val, jac, conv, g3, Y, M, f
):
    """Body of :func:`mass_and_forces` after the vectors are filled."""
    i3 = N_RIGID + n2
    M[:] = 0.0
    f[:] = 0.0
    # link 1: origin A, angle alpha; link 2: origin B, angle beta; link 3: origin P_M, theta3
    _frame_block(G1, 0, 0, 0, 0, q, N_RIGID, 0, 3, val, jac, conv, Y, M, f, 0.0, 0.0)
    _frame_block(G2, 2, n2, 0, 0, q, N_RIGID, 1, 4, val, jac, conv, Y, M, f, 0.0, 0.0)
    _frame_block(G3, 4 + n2, n3, 0, 0, q, i3, 1, i3, val, jac, conv, Y, M, f, 0.0, 0.0)
    _rotary_elastic_and_mirror(q, qd, n2, n3, psi2t, psi3t, rot_inertia, Ke, De, g3, M, f)


@kernel
def _rotary_elastic_and_mirror(q, qd, n2, n3, psi2t, psi3t, rot_inertia, Ke, De, g3, M, f):
    """After the links' blocks: the rotary inertias, M's lower triangle, the elastic and damping forces."""
    n = q.shape[0]
    i3 = N_RIGID + n2
    theta3_gradient(n, n2, psi2t, g3)
    _rotary_inertias(g3, psi3t, i3, n3, rot_inertia[0], rot_inertia[1], M)
    for i in range(n):
        for j in range(i):
            M[i, j] = M[j, i]
    # elastic and damping forces on q_e
    ne = n2 + n3
    for i in range(ne):
        acc = 0.0
        for j in range(ne):
            acc += Ke[i, j] * q[N_RIGID + j] + De[i, j] * qd[N_RIGID + j]
        f[N_RIGID + i] -= acc


@kernel
def mass_and_forces(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot_inertia, Ke, De,
                    val, jac, conv, g3, Y, M, f):
    """M(q) (n, n) and f(q, q') (n,): Coriolis, centrifugal, elastic and modal damping forces.

    Leaves val, jac, conv filled as :func:`vectors` does and g3 = d theta3 / dq; Y is scratch.
    Each link is one :func:`_frame_block`; M is built as its upper triangle, then mirrored.
    """
    _fill_vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    _mass_and_forces_from_vectors(
        q, qd, n2, n3, psi2t, psi3t, G1, G2, G3, rot_inertia, Ke, De, val, jac, conv, g3, Y, M, f
    )


@kernel
def mass_and_forces_filled(
    q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot_inertia, Ke, De, val, jac, conv, g3, Y, M, f
):
    """:func:`mass_and_forces` when val and jac are already filled at this q (by :func:`vectors`
    or :func:`mass_and_forces` at any q'): only conv is refilled, for q'. The same numbers."""
    _fill_convective(q, qd, geo, n2, n3, phi2t, psi2t, val, conv)
    _mass_and_forces_from_vectors(
        q, qd, n2, n3, psi2t, psi3t, G1, G2, G3, rot_inertia, Ke, De, val, jac, conv, g3, Y, M, f
    )


@kernel
def constraint(geo, val, jac, conv, c, C, cdd):
    """Loop constraint at O2 from filled vectors: c = A + l1 e1 - (B - l21 e2), C = dc/dq, c'' = C' q'."""
    l1 = geo[GEO_L1]
    l21 = geo[GEO_L21]
    n = jac.shape[2]
    for d in range(2):
        c[d] = val[0, d] + l1 * val[1, d] - val[2, d] + l21 * val[3, d]
        cdd[d] = l1 * conv[1, d] + l21 * conv[3, d]
        for i in range(n):
            C[d, i] = jac[0, d, i] + l1 * jac[1, d, i] - jac[2, d, i] + l21 * jac[3, d, i]


@kernel
def point_combination(coef, k0, val, jac, conv, r, J, w):
    """r = sum_k coef_k v_{k0+k}, with Jacobian J (2, n) and convective acceleration w (2,)."""
    n = jac.shape[2]
    for d in range(2):
        r[d] = 0.0
        w[d] = 0.0
        for i in range(n):
            J[d, i] = 0.0
    for kk in range(coef.shape[0]):
        cf = coef[kk]
        if cf == 0.0:
            continue
        k = k0 + kk
        for d in range(2):
            r[d] += cf * val[k, d]
            w[d] += cf * conv[k, d]
            for i in range(n):
                J[d, i] += cf * jac[k, d, i]


# --- second order (rigsim.second_order) -----------------------------------------------------------


@helper
def pair_rows(n2, n3):
    """(first row of link 3's pair vectors, first row of link 2's) in val (module doc)."""
    k3 = 6 + n2 + n3
    return k3, k3 + n3 * (n3 + 1) // 2


@kernel
def _pair_vectors(kp, nm, iq0, q, c, s, val, jac):
    """s_p = q_i q_j e, e = (c, s), into rows kp + p (p over i <= j): values and the mode columns
    of their Jacobians (d s_p / d q_i = q_j e, d s_p / d q_j = q_i e); the angle part
    q_i q_j n g^T is the caller's. jac must be zero on those rows."""
    p = 0
    for i in range(nm):
        qi = q[iq0 + i]
        for j in range(i, nm):
            qj = q[iq0 + j]
            k = kp + p
            qq = qi * qj
            val[k, 0] = qq * c
            val[k, 1] = qq * s
            jac[k, 0, iq0 + i] += qj * c
            jac[k, 1, iq0 + i] += qj * s
            jac[k, 0, iq0 + j] += qi * c
            jac[k, 1, iq0 + j] += qi * s
            p += 1


@kernel
def _pair_convective(kp, nm, iq0, q, qd, c, s, thd, conv):
    """Convective accelerations of :func:`_pair_vectors` for the frame axis e = (c, s) turning at
    thd: (q_i q_j e)'' at q'' = 0 is (2 q_i' q_j' - q_i q_j thd^2) e + 2 (q_i q_j)' thd n."""
    p = 0
    for i in range(nm):
        qi = q[iq0 + i]
        qdi = qd[iq0 + i]
        for j in range(i, nm):
            qj = q[iq0 + j]
            qdj = qd[iq0 + j]
            k = kp + p
            a_e = 2.0 * qdi * qdj - qi * qj * thd * thd
            a_n = 2.0 * (qdi * qj + qi * qdj) * thd
            conv[k, 0] = a_e * c - a_n * s
            conv[k, 1] = a_e * s + a_n * c
            p += 1


@kernel
def _add_rows(dst, src0, count, coef, val, jac, conv):
    """Row dst += sum_p coef_p row (src0 + p) in val, jac and conv."""
    n = jac.shape[2]
    for p in range(count):
        cf = coef[p]
        k = src0 + p
        for d in range(2):
            val[dst, d] += cf * val[k, d]
            conv[dst, d] += cf * conv[k, d]
            for i in range(n):
                jac[dst, d, i] += cf * jac[k, d, i]


@kernel
def _fill_pairs(q, qd, n2, n3, psi2t, cM2, val, jac, conv):
    """The pair vectors of links 2 and 3 and the motor point's draw-in, after :func:`_fill_vectors`."""
    i2 = N_RIGID
    i3 = N_RIGID + n2
    kp3, kp2 = pair_rows(n2, n3)
    p2 = n2 * (n2 + 1) // 2
    # link 2: e2 = val[3], angle beta (column 3)
    cb = val[3, 0]
    sb = val[3, 1]
    _pair_vectors(kp2, n2, i2, q, cb, sb, val, jac)
    for p in range(p2):
        qq = val[kp2 + p, 0] * cb + val[kp2 + p, 1] * sb
        jac[kp2 + p, 0, 3] = -qq * sb
        jac[kp2 + p, 1, 3] = qq * cb
    _pair_convective(kp2, n2, i2, q, qd, cb, sb, qd[3], conv)
    # link 3: e3 = val[5 + n2], angle theta3 (gradient g3)
    ke3 = 5 + n2
    c3 = val[ke3, 0]
    s3 = val[ke3, 1]
    _pair_vectors(kp3, n3, i3, q, c3, s3, val, jac)
    for p in range(n3 * (n3 + 1) // 2):
        qq = val[kp3 + p, 0] * c3 + val[kp3 + p, 1] * s3
        _add_outer_angle(jac, kp3 + p, -qq * s3, qq * c3, n2, psi2t)
    th3d = qd[3] + qd[4]
    for j in range(n2):
        th3d += psi2t[j] * qd[i2 + j]
    _pair_convective(kp3, n3, i3, q, qd, c3, s3, th3d, conv)
    # P_M = ... + sum_p cM2_p s2_p (link 2's draw-in at the motor point)
    _add_rows(4 + n2, kp2, p2, cM2, val, jac, conv)


@kernel
def _stiffening_forces(F, nm, iq0, q, f):
    """f_m -= dV4/dq_m = sum_jkl F[m, (j nm + k) nm + l] q_j q_k q_l (rigsim.second_order)."""
    for m in range(nm):
        acc = 0.0
        for j in range(nm):
            qj = q[iq0 + j]
            for k in range(nm):
                qjk = qj * q[iq0 + k]
                base = (j * nm + k) * nm
                for l in range(nm):
                    acc += F[m, base + l] * qjk * q[iq0 + l]
        f[iq0 + m] -= acc


@kernel
def fill_model_vectors(q, qd, P, S, W):
    """val, jac, conv of the model variant (P, S: :func:`params_views`, :func:`second_views`)."""
    _fill_vectors(q, qd, P[0], P[1], P[2], P[3], P[4], W[0], W[1], W[2])
    if S[0] > 1.5:
        _fill_pairs(q, qd, P[1], P[2], P[4], S[1], W[0], W[1], W[2])


@kernel
def mass_and_forces_second_order(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, rot_inertia, Ke, De, cM2, Gx2, Gx3,
                                 F2, F3, val, jac, conv, g3, Y, M, f, pa, pd, pq, pD):
    """:func:`mass_and_forces` of the second-order variant (module doc): the vectors with the
    pair vectors, links 2 and 3 over their extended Gram matrices Gx2, Gx3, the stiffening forces
    of F2, F3 (rigsim.second_order); pa, pd, pq, pD are scratch (:func:`_pair_sums`)."""
    _fill_vectors(q, qd, geo, n2, n3, phi2t, psi2t, val, jac, conv)
    _fill_pairs(q, qd, n2, n3, psi2t, cM2, val, jac, conv)
    i3 = N_RIGID + n2
    kp3, kp2 = pair_rows(n2, n3)
    M[:] = 0.0
    f[:] = 0.0
    _frame_block(G1, 0, 0, 0, 0, q, N_RIGID, 0, 3, val, jac, conv, Y, M, f, 0.0, 0.0)
    _frame_block_second_order(Gx2, 2, n2, kp2, q, N_RIGID, 1, 4, val, jac, conv, Y, M, f, pa, pd, pq, pD)
    _frame_block_second_order(Gx3, 4 + n2, n3, kp3, q, i3, 1, i3, val, jac, conv, Y, M, f, pa, pd, pq, pD)
    _rotary_elastic_and_mirror(q, qd, n2, n3, psi2t, psi3t, rot_inertia, Ke, De, g3, M, f)
    _stiffening_forces(F2, n2, N_RIGID, q, f)
    _stiffening_forces(F3, n3, i3, q, f)


@kernel
def model_mass_and_forces_views(q, qd, P, S, W):
    """M (W's ``M``) and f (``F``) of the model variant; leaves the vectors and g3 filled."""
    geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De = P
    val, jac, conv, g3, Y, M, f = W[0], W[1], W[2], W[3], W[4], W[5], W[6]
    if S[0] < 1.5:
        mass_and_forces(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De, val, jac, conv, g3, Y, M, f)
    else:
        mass_and_forces_second_order(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, rot, Ke, De, S[1], S[3], S[4], S[5],
                                     S[6], val, jac, conv, g3, Y, M, f, W[22], W[23], W[24], W[25])


@kernel
def model_constraint_views(P, S, W):
    """c, C, c'' (W's ``c``, ``C``, ``cdd``) of the model variant from filled vectors: in the
    second-order one O2 = B - l21 e2 + sum_p cO2_p s2_p (part 21's chord shortens)."""
    val, jac, conv, c, C, cdd = W[0], W[1], W[2], W[7], W[8], W[9]
    constraint(P[0], val, jac, conv, c, C, cdd)
    if S[0] > 1.5:
        kp2 = pair_rows(P[1], P[2])[1]
        n = jac.shape[2]
        cO2 = S[2]
        for p in range(cO2.shape[0]):
            cf = cO2[p]
            for d in range(2):
                c[d] -= cf * val[kp2 + p, d]
                cdd[d] -= cf * conv[kp2 + p, d]
                for i in range(n):
                    C[d, i] -= cf * jac[kp2 + p, d, i]


@kernel
def chord21(q, qd, P, S):
    """(length [m], rate [m/s]) of part 21's chord O2-B: l21 - sum_p cO2_p q_i q_j in the second-order variant."""
    ell = P[0][GEO_L21]
    rate = 0.0
    if S[0] > 1.5:
        cO2 = S[2]
        n2 = P[1]
        p = 0
        for i in range(n2):
            qi = q[N_RIGID + i]
            qdi = qd[N_RIGID + i]
            for j in range(i, n2):
                qj = q[N_RIGID + j]
                ell -= cO2[p] * qi * qj
                rate -= cO2[p] * (qdi * qj + qi * qd[N_RIGID + j])
                p += 1
    return ell, rate


@kernel
def model_vectors(q, qd, pb, pl, wb, wl):
    """:func:`vectors` of the model variant in the flat buffers (for Python: rigsim.model)."""
    fill_model_vectors(q, qd, params_views(pb, pl), second_views(pb, pl), work_views(wb, wl))


@kernel
def model_vectors_along(Q, pb, pl, wb, wl, zero, out):
    """out[r] = the vector values (K, 2) of the model variant at Q[r] (zero velocity)."""
    P = params_views(pb, pl)
    S = second_views(pb, pl)
    W = work_views(wb, wl)
    val = W[0]
    for r in range(Q.shape[0]):
        fill_model_vectors(Q[r], zero, P, S, W)
        for k in range(val.shape[0]):
            out[r, k, 0] = val[k, 0]
            out[r, k, 1] = val[k, 1]


@kernel
def model_mass_and_forces(q, qd, pb, pl, wb, wl):
    """:func:`mass_and_forces` of the model variant in the flat buffers."""
    model_mass_and_forces_views(q, qd, params_views(pb, pl), second_views(pb, pl), work_views(wb, wl))


@kernel
def model_constraint(pb, pl, wb, wl):
    """:func:`constraint` of the model variant from vectors filled by :func:`model_vectors`."""
    model_constraint_views(params_views(pb, pl), second_views(pb, pl), work_views(wb, wl))


# --- flat-buffer views (see rigsim.numerics.flat): fixed row order of the parameter and work buffers ---
PARAM_NAMES = ("geo", "phi2t", "psi2t", "psi3t", "G1", "G2", "G3", "rot", "Ke", "De",
               "order", "cM2", "cO2", "Gx2", "Gx3", "F2", "F3")
WORK_NAMES = ("val", "jac", "conv", "g3", "Y", "M", "F", "c", "C", "cdd", "L", "x0", "YC", "lam",
              "kq", "kv", "tq", "tv", "acc", "r", "J", "w", "pa", "pd", "pq", "pD")


@kernel
def params_views(pb, pl):
    """(geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De) from a flat parameter buffer."""
    n2 = pl[1, 2]
    n3 = pl[3, 2]
    return (v1(pb, pl, 0), n2, n3, v1(pb, pl, 1), v1(pb, pl, 2), v1(pb, pl, 3), v2(pb, pl, 4),
            v2(pb, pl, 5), v2(pb, pl, 6), v1(pb, pl, 7), v2(pb, pl, 8), v2(pb, pl, 9))


@kernel
def work_views(wb, wl):
    """Views of the flat work buffer in :data:`WORK_NAMES` order."""
    return (v2(wb, wl, 0), v3(wb, wl, 1), v2(wb, wl, 2), v1(wb, wl, 3), v2(wb, wl, 4), v2(wb, wl, 5),
            v1(wb, wl, 6), v1(wb, wl, 7), v2(wb, wl, 8), v1(wb, wl, 9), v2(wb, wl, 10), v1(wb, wl, 11),
            v2(wb, wl, 12), v1(wb, wl, 13), v2(wb, wl, 14), v2(wb, wl, 15), v1(wb, wl, 16), v1(wb, wl, 17),
            v1(wb, wl, 18), v1(wb, wl, 19), v2(wb, wl, 20), v1(wb, wl, 21), v1(wb, wl, 22), v2(wb, wl, 23),
            v1(wb, wl, 24), v2(wb, wl, 25))


@kernel
def second_views(pb, pl):
    """(order, cM2, cO2, Gx2, Gx3, F2, F3) from a flat parameter buffer (rows after :func:`params_views`')."""
    return (v1(pb, pl, 10)[0], v1(pb, pl, 11), v1(pb, pl, 12), v2(pb, pl, 13), v2(pb, pl, 14), v2(pb, pl, 15),
            v2(pb, pl, 16))


def work_shapes(n: int, n2: int, n3: int) -> list[tuple[str, tuple[int, ...]]]:
    """Shapes of the work buffer rows, in :data:`WORK_NAMES` order (room for the pair vectors of
    the second-order variant in both)."""
    p2, p3 = n2 * (n2 + 1) // 2, n3 * (n3 + 1) // 2
    k = 2 + (2 + n2) + (2 + n3) + p2 + p3
    nm, pm = max(n2, n3), max(p2, p3)  # the pair scratch of one link block (_pair_sums)
    shapes = {"val": (k, 2), "jac": (k, 2, n), "conv": (k, 2), "g3": (n,), "Y": (2, n), "M": (n, n), "F": (n,),
              "c": (2,), "C": (2, n), "cdd": (2,), "L": (n, n), "x0": (n,), "YC": (2, n), "lam": (2,),
              "kq": (4, n), "kv": (4, n), "tq": (n,), "tv": (n,), "acc": (n,), "r": (2,), "J": (2, n), "w": (2,),
              "pa": (2 + nm + pm,), "pd": (2 + nm + pm, nm), "pq": (pm,), "pD": (pm, nm)}
    return [(name, shapes[name]) for name in WORK_NAMES]
