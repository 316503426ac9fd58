"""Compiled constrained forward dynamics of the rig (private; see :mod:`rigsim.simulator`).

Index-1 form of eq. (16): with F = f(q, q') + B u + Q_friction(q'),

    M q'' = F + C^T lambda,   C q'' = -c''
    =>  lambda = (C M^-1 C^T)^-1 (-c'' - C M^-1 F),   q'' = M^-1 (F + C^T lambda)

integrated with classical RK4 (inputs held over the step). Constraint drift is removed after
every step by *coordinate projection*: the dependent angles alpha, beta are re-solved in closed
form from a, b (the loop closure does not depend on the elastic coordinates), and alpha', beta'
from C q' = 0. The drift left is round-off.
"""

from __future__ import annotations

import numpy as np

from rigsim import kernels as K
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import kernel
from rigsim.numerics.linalg import lu_solve_inplace
from rigsim.servo import servo_update

# friction layout per actuator row: coulomb, viscous, smoothing velocity
FRIC_COULOMB, FRIC_VISCOUS, FRIC_SMOOTH = 0, 1, 2
ACT_IDX = (0, 1, 4)  # a, b, gamma in q
FREE_IDX_BASE = (2, 3)  # alpha, beta; the elastic coordinates follow from index 5


@kernel
def _friction_force(qd, fric, k):
    """Smoothed Coulomb + viscous friction force on actuator k (a, b, gamma) [N or N m]."""
    v = qd[ACT_IDX[k]]
    return -(fric[k, FRIC_COULOMB] * np.tanh(v / fric[k, FRIC_SMOOTH]) + fric[k, FRIC_VISCOUS] * v)


@kernel
def accelerations(q, qd, u, fric, P, W, qdd):
    """q'' (into qdd) and the Lagrange multipliers (into W's ``lam``) for inputs u [N, N, N m].

    P, W: parameter and work views (:func:`rigsim.kernels.params_views` / ``work_views``).
    """
    geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De = P
    val, jac, conv, g3, Yg, M, F, c, C, cdd, L, x0, Y, lam = W[:14]
    K.mass_and_forces(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De, val, jac, conv, g3, Yg, M, F)
    K.constraint(geo, val, jac, conv, c, C, cdd)
    for k in range(3):
        F[ACT_IDX[k]] += u[k] + _friction_force(qd, fric, k)
    if not K.cholesky_factor(M, L):
        return False
    # with M = L L^T: x0 = L^-1 F and Y = (L^-1 C^T)^T, so C M^-1 C^T = Y Y^T, C M^-1 F = Y x0
    K.forward_substitute(L, F, C, x0, Y)
    n = q.shape[0]
    s00 = 0.0
    s01 = 0.0
    s11 = 0.0
    r0 = -cdd[0]
    r1 = -cdd[1]
    for i in range(n):
        s00 += Y[0, i] * Y[0, i]
        s01 += Y[0, i] * Y[1, i]
        s11 += Y[1, i] * Y[1, i]
        r0 -= Y[0, i] * x0[i]
        r1 -= Y[1, i] * x0[i]
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return False
    lam[0] = (s11 * r0 - s01 * r1) / det
    lam[1] = (s00 * r1 - s01 * r0) / det
    # q'' = L^-T L^-1 (F + C^T lambda)
    for i in range(n):
        x0[i] += Y[0, i] * lam[0] + Y[1, i] * lam[1]
    K.backward_substitute(L, x0, qdd)
    return True


@kernel
def accelerations_prescribed(q, qd, qdd_a, P, W, qdd):
    """q'' (into qdd) with the actuated coordinates' accelerations prescribed (ideal servos).

    Unknowns: the free coordinates f (alpha, beta, q_e) and lambda; the actuator rows of (16)
    only determine u. Solves [M_ff, -C_f^T; C_f, 0] [q''_f; lambda] = [f_f - M_fa q''_a;
    -c'' - C_a q''_a] by LU (in the work buffer's L and x0). False if singular.
    """
    geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De = P
    val, jac, conv, g3, Yg, M, F, c, C, cdd, L, x0 = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7], W[8], W[9], \
        W[10], W[11]
    K.mass_and_forces(q, qd, geo, n2, n3, phi2t, psi2t, psi3t, G1, G2, G3, rot, Ke, De, val, jac, conv, g3, Yg, M, F)
    K.constraint(geo, val, jac, conv, c, C, cdd)
    n = q.shape[0]
    nf = n - 3
    m = nf + 2
    A = L[:m, :m]
    b = x0[:m]
    # free coordinate j -> q index: 2, 3, 5, 6, ...
    for r in range(nf):
        ir = FREE_IDX_BASE[r] if r < 2 else r + 3
        s = F[ir]
        for k in range(3):
            s -= M[ir, ACT_IDX[k]] * qdd_a[k]
        b[r] = s
        for cc in range(nf):
            ic = FREE_IDX_BASE[cc] if cc < 2 else cc + 3
            A[r, cc] = M[ir, ic]
        A[r, nf] = -C[0, ir]
        A[r, nf + 1] = -C[1, ir]
    for d in range(2):
        s = -cdd[d]
        for k in range(3):
            s -= C[d, ACT_IDX[k]] * qdd_a[k]
        b[nf + d] = s
        for cc in range(nf):
            ic = FREE_IDX_BASE[cc] if cc < 2 else cc + 3
            A[nf + d, cc] = C[d, ic]
        A[nf + d, nf] = 0.0
        A[nf + d, nf + 1] = 0.0
    if not lu_solve_inplace(A, b):
        return False
    for k in range(3):
        qdd[ACT_IDX[k]] = qdd_a[k]
    for r in range(nf):
        qdd[FREE_IDX_BASE[r] if r < 2 else r + 3] = b[r]
    return True


@kernel
def rk4_step_prescribed(q, qd, pres, h, P, W):
    """RK4 over h with a, b, gamma on the cubic Hermite from (q0, v0) to (q1, v1) (pres rows);
    RK4 integrates a cubic exactly, so the actuators land on (q1, v1)."""
    k_q, k_v, tmp_q, tmp_v, acc = W[14], W[15], W[16], W[17], W[18]
    qdd_a = W[12][0, :3]  # YC row 0 as scratch for the prescribed accelerations
    n = q.shape[0]
    for s in range(4):
        frac = 0.0 if s == 0 else (0.5 if s < 3 else 1.0)
        for i in range(n):
            if s == 0:
                tmp_q[i] = q[i]
                tmp_v[i] = qd[i]
            else:
                tmp_q[i] = q[i] + frac * h * k_q[s - 1, i]
                tmp_v[i] = qd[i] + frac * h * k_v[s - 1, i]
        for k in range(3):
            q0, v0, q1, v1 = pres[k], pres[3 + k], pres[6 + k], pres[9 + k]
            qdd_a[k] = ((12 * frac - 6) * (q0 - q1) / h + (6 * frac - 4) * v0 + (6 * frac - 2) * v1) / h
        if not accelerations_prescribed(tmp_q, tmp_v, qdd_a, P, W, acc):
            return False
        for i in range(n):
            k_q[s, i] = tmp_v[i]
            k_v[s, i] = acc[i]
    for i in range(n):
        q[i] += h / 6.0 * (k_q[0, i] + 2.0 * k_q[1, i] + 2.0 * k_q[2, i] + k_q[3, i])
        qd[i] += h / 6.0 * (k_v[0, i] + 2.0 * k_v[1, i] + 2.0 * k_v[2, i] + k_v[3, i])
    return True


@kernel
def project(q, qd, geo, o2_side):
    """Coordinate projection onto c(q) = 0 and C q' = 0 (module doc). False if no closure."""
    o = geo[K.GEO_O]
    l1 = geo[K.GEO_L1]
    l21 = geo[K.GEO_L21]
    d = o + q[1] - q[0]
    if not (abs(l1 - l21) < d < l1 + l21):
        return False
    x_rel = (d * d + l1 * l1 - l21 * l21) / (2.0 * d)
    y = o2_side * np.sqrt(l1 * l1 - x_rel * x_rel)
    q[2] = np.arctan2(y, x_rel)
    q[3] = np.arctan2(-y, d - x_rel)
    # c = A + l1 e1 - B + l21 e2: dc/da = (1, 0), dc/db = (-1, 0), dc/dalpha = l1 n1, dc/dbeta = l21 n2,
    # so [-l1 sin(alpha), -l21 sin(beta); l1 cos(alpha), l21 cos(beta)] [alpha', beta'] = [b' - a', 0]
    m00 = -l1 * np.sin(q[2])
    m01 = -l21 * np.sin(q[3])
    m10 = l1 * np.cos(q[2])
    m11 = l21 * np.cos(q[3])
    det = m00 * m11 - m01 * m10
    if det == 0.0:
        return False
    rx = qd[1] - qd[0]
    qd[2] = rx * m11 / det
    qd[3] = -m10 * rx / det
    return True


@kernel
def rk4_step(q, qd, u, fric, h, P, W):
    """One classical RK4 step of length h [s] on (q, q') in place, inputs held; False on failure."""
    k_q, k_v, tmp_q, tmp_v, acc = W[14], W[15], W[16], W[17], W[18]
    n = q.shape[0]
    for i in range(n):
        tmp_q[i] = q[i]
        tmp_v[i] = qd[i]
    for s in range(4):
        if s > 0:
            c = 0.5 * h if s < 3 else h
            for i in range(n):
                tmp_q[i] = q[i] + c * k_q[s - 1, i]
                tmp_v[i] = qd[i] + c * k_v[s - 1, i]
        if not accelerations(tmp_q, tmp_v, u, fric, P, W, acc):
            return False
        for i in range(n):
            k_q[s, i] = tmp_v[i]
            k_v[s, i] = acc[i]
    for i in range(n):
        q[i] += h / 6.0 * (k_q[0, i] + 2.0 * k_q[1, i] + 2.0 * k_q[2, i] + k_q[3, i])
        qd[i] += h / 6.0 * (k_v[0, i] + 2.0 * k_v[1, i] + 2.0 * k_v[2, i] + k_v[3, i])
    return True


@kernel
def _integrate(q, qd, u, fric, h, steps, P, W, o2_side):
    for _ in range(steps):
        if not rk4_step(q, qd, u, fric, h, P, W):
            return False
        if not project(q, qd, P[0], o2_side):
            return False
        for i in range(q.shape[0]):
            if not (np.isfinite(q[i]) and np.isfinite(qd[i])):
                return False
    return True


@kernel
def quantize(x, resolution):
    """Encoder reading of x with the given resolution (round to the nearest count)."""
    return np.round(x / resolution) * resolution


# state rows: q, qd, integ, enc_prev, current, u, last_sp, vfilt, pres (prescribed q0, v0, q1, v1),
#   then the camera's: hist (HISTORY, 3), cam (5, CAM_*), noise (NOISE_BLOCK,), hands (MAX_HANDS, 2)
# const rows: gains, fric, enc_res, range, speed_max, jump_max, scal, strain, ee_coef, ee_grad, camera (CAMC_*)
# scal: period, substeps, o2_side, alpha_res, servo_on, ee_k0, ideal_servos
C_SCAL, SCAL_PERIOD = 6, 0  # the scal row, and the period's place in it
# out rows: enc (4), strain (2), current (3), pose (3), status (2: code, actuator),
#   frame (5: delivered 0/1, t_capture [s], EE pose [m, m, rad]), frame_hands (MAX_HANDS, 2) [m]
STATE_NAMES = ("q", "qd", "integ", "enc_prev", "current", "u", "last_sp", "vfilt", "pres")
S_HIST, S_CAM, S_NOISE, S_HANDS = 9, 10, 11, 12  # camera state rows (after STATE_NAMES)
C_CAMERA = 10
O_ENC, O_POSE, O_STATUS, O_FRAME, O_FRAME_HANDS = 0, 3, 4, 5, 6
HISTORY = 64  # true EE poses kept for the camera (>= delay / period + 2)
NOISE_BLOCK = 4096  # normal samples per camera-noise refill (and periods per strain-noise block)
MAX_HANDS = 32  # hands the camera sees at most (the bus's Hands message allows 32)
# cam: step index, number of the next frame, its delivery time [s], next unused noise sample,
# hands seen (the first rows of ``hands``, sorted by id)
CAM_STEP, CAM_NEXT_FRAME, CAM_NEXT_DUE, CAM_NOISE_POS, CAM_HANDS = 0, 1, 2, 3, 4
# camera: rate [Hz], delay [s], EE noise std (x [m], y [m], theta [rad]), hand noise std [m], noise on
CAMC_RATE, CAMC_DELAY, CAMC_EE_NOISE, CAMC_HAND_NOISE, CAMC_NOISE_ON = 0, 1, 2, 5, 6
RIG_OK, RIG_DIVERGED, RIG_NEED_NOISE = 0, 1, 2  # rig_step_arena's results
STATUS_OK, STATUS_NON_FINITE, STATUS_OUT_OF_RANGE, STATUS_TOO_FAST, STATUS_JUMP, STATUS_DIVERGED = 0, 1, 2, 3, 4, 5
STATUS_NAMES = ("ok", "non_finite", "out_of_range", "too_fast", "jump", "diverged")


@kernel
def check_setpoint(sp, last_sp, rng, speed_max, jump_max):
    """(status code, actuator index) of setpoint sp = [q_d (3), v_d (3)] against the rig's limits."""
    for k in range(6):
        if not np.isfinite(sp[k]):
            return STATUS_NON_FINITE, k % 3
    for k in range(3):
        if abs(sp[k]) > rng[k]:
            return STATUS_OUT_OF_RANGE, k
    for k in range(3):
        if abs(sp[3 + k]) > speed_max[k]:
            return STATUS_TOO_FAST, k
    for k in range(3):
        if abs(sp[k] - last_sp[k]) > jump_max[k]:
            return STATUS_JUMP, k
    return STATUS_OK, 0


@kernel
def rig_step(sb, sl, pb, pl, wb, wl, cb, cl, sp, ob, ol):
    """One servo period of the simulated rig; everything in flat buffers (module doc, simulator).

    Checks the setpoint (a refused one is replaced by holding the last accepted position with
    zero velocity), reads the encoders, runs the servo, integrates ``substeps`` RK4 steps and
    writes encoders, strains, currents, the true EE pose and the status into the out buffer.
    """
    q = v1(sb, sl, 0)
    qd = v1(sb, sl, 1)
    integ = v1(sb, sl, 2)
    enc_prev = v1(sb, sl, 3)
    current = v1(sb, sl, 4)
    u = v1(sb, sl, 5)
    last_sp = v1(sb, sl, 6)
    vfilt = v1(sb, sl, 7)
    gains = v2(cb, cl, 0)
    fric = v2(cb, cl, 1)
    enc_res = v1(cb, cl, 2)
    scal = v1(cb, cl, 6)
    period = scal[0]
    substeps = int(scal[1])
    o2_side = scal[2]
    status = v1(ob, ol, 4)
    code, which = check_setpoint(sp, last_sp, v1(cb, cl, 3), v1(cb, cl, 4), v1(cb, cl, 5))
    status[0] = code
    status[1] = which
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    q_d = W[16][:3]
    v_d = W[17][:3]
    q_m = W[16][3:6]
    v_m = W[17][3:6]
    for k in range(3):
        q_d[k] = sp[k] if code == STATUS_OK else last_sp[k]
        v_d[k] = sp[3 + k] if code == STATUS_OK else 0.0
        last_sp[k] = q_d[k]
        q_m[k] = quantize(q[ACT_IDX[k]], enc_res[k])
        vfilt[k] += gains[k, 5] * ((q_m[k] - enc_prev[k]) / period - vfilt[k])
        v_m[k] = vfilt[k]
        enc_prev[k] = q_m[k]
    out_current = v1(ob, ol, 2)
    if scal[6] > 0.0:  # ideal servos: the actuators follow the setpoints exactly
        pres = v1(sb, sl, 8)
        for k in range(3):
            pres[k] = q[ACT_IDX[k]]
            pres[3 + k] = qd[ACT_IDX[k]]
            pres[6 + k] = q_d[k]
            pres[9 + k] = v_d[k]
            current[k] = 0.0
            out_current[k] = 0.0
        ok = rk4_step_prescribed(q, qd, pres, period, P, W) and project(q, qd, P[0], o2_side)
        if not ok:
            status[0] = STATUS_DIVERGED
            return False
    else:
        if scal[4] > 0.0:
            servo_update(q_m, v_m, q_d, v_d, gains, integ, period, current)
        else:
            for k in range(3):
                current[k] = 0.0
        for k in range(3):
            u[k] = gains[k, 4] * current[k]
            out_current[k] = current[k]
        if not _integrate(q, qd, u, fric, period / substeps, substeps, P, W, o2_side):
            status[0] = STATUS_DIVERGED
            return False
    _sense(q, qd, P, W, cb, cl, ob, ol, enc_res, scal)
    return True


@kernel
def _sense(q, qd, P, W, cb, cl, ob, ol, enc_res, scal):
    enc = v1(ob, ol, 0)
    strain = v1(ob, ol, 1)
    pose = v1(ob, ol, 3)
    for k in range(3):
        enc[k] = quantize(q[ACT_IDX[k]], enc_res[k])
    enc[3] = quantize(q[2], scal[3])
    S = v2(cb, cl, 7)
    n = q.shape[0]
    for g in range(2):
        acc = 0.0
        for i in range(n):
            acc += S[g, i] * q[i]
        strain[g] = acc
    val, jac, conv = W[0], W[1], W[2]
    K.vectors(q, qd, P[0], P[1], P[2], P[3], P[4], val, jac, conv)
    K.point_combination(v1(cb, cl, 8), int(scal[5]), val, jac, conv, W[19], W[20], W[21])
    grad = v1(cb, cl, 9)
    th = 0.0
    for i in range(n):
        th += grad[i] * q[i]
    pose[0] = W[19][0]
    pose[1] = W[19][1]
    pose[2] = th


@kernel
def _frame_due(step, cam, period):
    """Whether the end of the period with step index ``step`` (float; rig time step x period
    [s]) delivers a frame (the camera state ``cam`` holds the next delivery time)."""
    return step * period + 1e-12 >= cam[CAM_NEXT_DUE]


@kernel
def _camera(sb, sl, cb, cl, ob, ol, period):
    """After a period: record the true EE pose (rig time = step index x period) in the history
    ring and, if a frame is due, write it into the out rows ``frame``/``frame_hands``.

    The frame delivered is the newest one due (at most one per period at 360 Hz and 1 kHz; the
    ones skipped are lost), captured at ``frame number / rate`` and due ``delay`` later; its pose
    is the true pose at capture time (linear interpolation in the history) plus noise, each hand
    its true position plus noise, from the noise buffer (3 + 2 x hands samples a frame, which
    :func:`camera_noise_short` made sure are there; zeros with the noise off).
    """
    cam = v1(sb, sl, S_CAM)
    hist = v2(sb, sl, S_HIST)
    frame = v1(ob, ol, O_FRAME)
    pose = v1(ob, ol, O_POSE)
    step = int(cam[CAM_STEP])
    h = hist.shape[0]
    for d in range(3):
        hist[step % h, d] = pose[d]
    if not _frame_due(cam[CAM_STEP], cam, period):
        frame[0] = 0.0
        return
    cc = v1(cb, cl, C_CAMERA)
    rate = cc[CAMC_RATE]
    delay = cc[CAMC_DELAY]
    t_now = cam[CAM_STEP] * period
    nf = cam[CAM_NEXT_FRAME]
    while (nf + 1.0) / rate + delay <= t_now + 1e-12:
        nf += 1.0
    t_capture = nf / rate
    cam[CAM_NEXT_FRAME] = nf + 1.0
    cam[CAM_NEXT_DUE] = (nf + 1.0) / rate + delay
    x = t_capture / period
    i0 = min(int(np.floor(x)), step - 1) if step > 0 else 0
    frac = x - i0
    i1 = (i0 + 1) % h if step > 0 else i0 % h
    i0 = i0 % h
    noise = v1(sb, sl, S_NOISE)
    pos = int(cam[CAM_NOISE_POS])
    on = cc[CAMC_NOISE_ON] > 0.0
    frame[0] = 1.0
    frame[1] = t_capture
    for d in range(3):
        nv = noise[pos + d] if on else 0.0
        frame[2 + d] = hist[i0, d] + frac * (hist[i1, d] - hist[i0, d]) + nv * cc[CAMC_EE_NOISE + d]
    hands = v2(sb, sl, S_HANDS)
    fh = v2(ob, ol, O_FRAME_HANDS)
    nh = int(cam[CAM_HANDS])
    for i in range(nh):
        for d in range(2):
            nv = noise[pos + 3 + 2 * i + d] if on else 0.0
            fh[i, d] = hands[i, d] + nv * cc[CAMC_HAND_NOISE]
    cam[CAM_NOISE_POS] = pos + 3 + 2 * nh


@kernel
def arena_groups(lay, counts):
    """The layout rows of the arena groups p, w, s, c, o (counts = rows per group)."""
    w0 = counts[0]
    s0 = w0 + counts[1]
    c0 = s0 + counts[2]
    o0 = c0 + counts[3]
    return lay[:w0], lay[w0:s0], lay[s0:c0], lay[c0:o0], lay[o0 : o0 + counts[4]]


@kernel
def camera_noise_short(buf, lay, counts):
    """Whether the next period delivers a frame and the noise buffer lacks its samples: then
    the caller refills the buffer (all of it, from position 0) before running that period."""
    _, _, sl, cl, _ = arena_groups(lay, counts)
    cam = v1(buf, sl, S_CAM)
    due = _frame_due(cam[CAM_STEP] + 1.0, cam, v1(buf, cl, C_SCAL)[SCAL_PERIOD])
    return due and cam[CAM_NOISE_POS] + 3.0 + 2.0 * cam[CAM_HANDS] > v1(buf, sl, S_NOISE).shape[0]


@kernel
def rig_step_arena(buf, lay, counts, sp):
    """:func:`rig_step` and the camera (:func:`_camera`) with all buffers in one arena.

    Returns RIG_OK; RIG_DIVERGED (the state is not usable, the step index not advanced); or
    RIG_NEED_NOISE with nothing done (:func:`camera_noise_short`: refill, then call again).
    """
    pl, wl, sl, cl, ol = arena_groups(lay, counts)
    if camera_noise_short(buf, lay, counts):
        return RIG_NEED_NOISE
    if not rig_step(buf, sl, buf, pl, buf, wl, buf, cl, sp, buf, ol):
        return RIG_DIVERGED
    cam = v1(buf, sl, S_CAM)
    cam[CAM_STEP] += 1.0
    _camera(buf, sl, buf, cl, buf, ol, v1(buf, cl, C_SCAL)[SCAL_PERIOD])
    return RIG_OK


@kernel
def needs_python(buf, lay, counts, holding):
    """Whether :meth:`rigsim.simulator.RigSim.after_period` has work after this period: a
    refused setpoint, the end of holding (``holding``: the status says so), or the end of a
    strain-noise block (step index a multiple of NOISE_BLOCK). Block runners stop there."""
    _, _, sl, _, ol = arena_groups(lay, counts)
    step = int(v1(buf, sl, S_CAM)[CAM_STEP])
    return v1(buf, ol, O_STATUS)[0] != STATUS_OK or holding or step % NOISE_BLOCK == 0


@kernel
def sense(sb, sl, pb, pl, wb, wl, cb, cl, ob, ol):
    """Sensors and true EE pose of the current state into the out buffer (no integration)."""
    _sense(v1(sb, sl, 0), v1(sb, sl, 1), K.params_views(pb, pl), K.work_views(wb, wl), cb, cl, ob, ol,
           v1(cb, cl, 2), v1(cb, cl, 6))
