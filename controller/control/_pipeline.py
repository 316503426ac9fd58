"""The fused 1 kHz pipeline step (private; see controller.control.pipeline for the signal chain).

One compiled call per control period does what :meth:`controller.control.pipeline.Pipeline.step` does
block by block -- gamepad low-pass, avoidance, return high-pass, braking, 30 Hz low-pass with
its exact derivative, explicit Euler, inversion -- by calling the very kernels the blocks call
(:mod:`controller.control.filters`, :mod:`controller.control._avoid`, :mod:`controller.control.braking`,
:mod:`controller.control._inverse`, :mod:`controller.control._rigid`): the physics stays in one place and the
two paths agree bit for bit. Nothing here allocates.

Buffers: the pipeline buffer (see :data:`PIPE_NAMES`) holds the pipeline's own state (y_d, the
last y_d', the last desired actuators), its constants and every output of the period.
"""

from __future__ import annotations

import numpy as np

from controller.control import _avoid as KA
from controller.control import _inverse as KI
from controller.control import _rigid as KR
from controller.control import feasibility as FE
from controller.control import shaper as SH
from controller.control import windup as WU
from controller.control.braking import braking_product
from controller.control.filters import _lowpass2_step, return_step
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import kernel

SOURCE_CODES = {"gamepad": 0, "mouse": 1, "script": 2}
SOURCE_SCRIPT = 2  # the one source the operator filter leaves as given

# rows of the pipeline buffer
PIPE_NAMES = (
    "y_d",  # (3,) desired output [m, m, rad] (state: explicit Euler)
    "yd_prev",  # (3,) y_d' of the last period (state)
    "q_a",  # (3,) desired actuators of the last successful period (state)
    "u",  # (3,) operator velocity of this period (input)
    "flags",  # (2,) braking on, avoidance on
    "brake",  # (3, 3) rows h, r, delta of eq. (1)
    "ret",  # (3,) a_f, ad, bd of eq. (15)
    "scratch",  # (3,) b_Pi (y_i' + y_f) for the 30 Hz filter
    "out",  # (OUT_SIZE,) the period's outputs, see OUT_*
    "y_user",  # (3,) the operator's path without avoidance: Euler of b_Pi y_i', shaped (state)
    "feas_prm",  # (FE.PRM_SIZE,) the feasibility stage's limits (controller.control.feasibility)
    "feas_state",  # (FE.STATE_SIZE,) its last shaped command and rigid actuator estimate (state)
    "feas_ji",  # (3, 3) scratch: J_ef^-1
    "feas_j",  # (3, 3) scratch: J_ef at the stage's rigid actuator estimate
    "obst",  # (FE.OBST_SIZE,) the obstacle stop: state and clearances
    "feas_qp",  # (3,) scratch: the singularity probe's actuator point
    "feas_jp",  # (3, 3) scratch: J_ef there
    "shp_prm",  # (SH.SHP_SIZE,) the input shaper's impulses (controller.control.shaper)
    "shp_ring",  # (SH.RING, 3) the last commands it stored (state)
    "shp_state",  # (1,) the ring's next slot (state)
    "shp_pend",  # (3,) scratch: the travel it still holds
    "shp_user_ring",  # (SH.RING, 3) the same shaper on the operator's path y_user (state)
    "shp_user_state",  # (1,) its next slot (state)
    "shp_user",  # (3,) scratch: the operator's share of the applied command, shaped
    "shares",  # (3, 3) scratch: t_u, t_f (the stage's two parts) and a_f (controller.control.windup)
)
# out layout
OUT_Y_D, OUT_YD_D, OUT_YDD_D, OUT_YD_USER, OUT_UNBRAKED, OUT_Y_F = 0, 3, 6, 9, 12, 15
OUT_B_PI, OUT_BRAKING, OUT_Q_A, OUT_QD_A, OUT_Y_MODEL = 18, 19, 22, 25, 28
OUT_D_CRIT, OUT_D_FILT, OUT_CP, OUT_OBS, OUT_C_RES, OUT_S_RES = 31, 32, 33, 34, 35, 36
OUT_Y_USER = 37
OUT_FEAS = 40  # the feasibility stage's out (FE.OUT_SIZE): scale, rate, which actuator and why
OUT_AV_MAG = OUT_FEAS + FE.OUT_SIZE  # the avoidance's magnitude (eq. 14) [m/s]
OUT_OBSTACLE_STOP = OUT_AV_MAG + 1  # 1 while the obstacle stop holds the command at zero
OUT_SIZE = OUT_OBSTACLE_STOP + 1

# status: 0 ok; the avoidance could not build its rigid pose; else the inversion's code + offset
PIPE_OK, PIPE_AVOIDANCE_FAILED = 0, 1
PIPE_INVERSION = 16  # status = PIPE_INVERSION + the inversion kernel's own code


def pipe_shapes() -> list[tuple[str, tuple[int, ...]]]:
    shapes = {
        "y_d": (3,),
        "yd_prev": (3,),
        "q_a": (3,),
        "u": (3,),
        "flags": (2,),
        "brake": (3, 3),
        "ret": (3,),
        "scratch": (3,),
        "out": (OUT_SIZE,),
        "y_user": (3,),
        "feas_prm": (FE.PRM_SIZE,),
        "feas_state": (FE.STATE_SIZE,),
        "feas_ji": (3, 3),
        "feas_j": (3, 3),
        "obst": (FE.OBST_SIZE,),
        "feas_qp": (3,),
        "feas_jp": (3, 3),
        "shp_prm": (SH.SHP_SIZE,),
        "shp_ring": (SH.RING, 3),
        "shp_state": (1,),
        "shp_pend": (3,),
        "shp_user_ring": (SH.RING, 3),
        "shp_user_state": (1,),
        "shp_user": (3,),
        "shares": (3, 3),
    }
    return [(name, shapes[name]) for name in PIPE_NAMES]


@kernel
def _front(pb, pl, src, filters, obstacles, n_obs, q_ctrl, av_args, dt):
    """Steps 1-5 of the pipeline (controller.control.pipeline module doc) into the out row; False if the
    avoidance cannot build its rigid pose. filters: (Ad, Bd, x) of the gamepad and the 30 Hz
    low-pass, then the return high-pass state; av_args: the avoidance kernel's trailing buffers."""
    gp_ad, gp_bd, gp_x, ds_ad, ds_bd, ds_x, ret_x = filters
    y_d = v1(pb, pl, 0)
    yd_prev = v1(pb, pl, 1)
    q_a = v1(pb, pl, 2)
    u = v1(pb, pl, 3)
    flags = v1(pb, pl, 4)
    brake = v2(pb, pl, 5)
    ret = v1(pb, pl, 6)
    scratch = v1(pb, pl, 7)
    out = v1(pb, pl, 8)
    y_user = v1(pb, pl, 9)
    yd_user = out[OUT_YD_USER : OUT_YD_USER + 3]
    if src != SOURCE_SCRIPT:  # a person's input (gamepad, mouse): the 1.4 Hz operator low-pass
        _lowpass2_step(gp_ad, gp_bd, gp_x, u)
        for d in range(3):
            yd_user[d] = gp_x[0, d]
    else:
        for d in range(3):
            yd_user[d] = u[d]
    ee_k0, ee_grad, lp_ad, lp_bd, apb, apl, awb, awl, aab, aal = av_args
    if not KA.avoidance_step(q_ctrl, q_a, obstacles, n_obs, ee_k0, ee_grad, lp_ad, lp_bd, apb, apl, awb, awl, aab, aal):
        return False
    av_out = v1(aab, aal, 16)
    out[OUT_D_CRIT] = av_out[KA.OUT_DRAW]
    out[OUT_D_FILT] = av_out[KA.OUT_DFILT]
    out[OUT_CP] = av_out[KA.OUT_CP]
    out[OUT_OBS] = av_out[KA.OUT_OBS]
    out[OUT_AV_MAG] = av_out[KA.OUT_MAG]
    y_f = out[OUT_Y_F : OUT_Y_F + 3]
    if flags[1] > 0.0:
        return_step(ret[0], ret[1], ret[2], ret_x, av_out[KA.OUT_V : KA.OUT_V + 3], y_f)
    else:
        for d in range(3):
            y_f[d] = 0.0
    factors = out[OUT_BRAKING : OUT_BRAKING + 3]
    feas_prm, feas_state = v1(pb, pl, 10), v1(pb, pl, 11)
    if flags[0] > 0.0:
        # eq. (1) on the actuators; with the feasibility stage on, on its rigid estimate (last
        # period's): the flexible q_a swings with the internal dynamics, and braking on it closed
        # a loop around them that rang slider a to the speed limit near a range end (measured:
        # a gentle figure of eight, 3 / 2 cm/s, e-stopped after 3.9 s)
        q_brake = feas_state[FE.ST_Q : FE.ST_Q + 3] if feas_prm[FE.PRM_ON] != 0.0 else q_a
        b_pi = braking_product(q_brake, brake[0], brake[1], brake[2], factors)
    else:
        b_pi = 1.0
        for d in range(3):
            factors[d] = 1.0
    out[OUT_B_PI] = b_pi
    # the closest mode takes eq. (1) on the operator's part into the stage, by actuator and
    # direction; the avoidance's part keeps it whole (feasibility module doc)
    closest = feas_prm[FE.PRM_ON] != 0.0 and feas_prm[FE.PRM_MODE] == FE.MODE_CLOSEST
    b_cmd = 1.0 if closest else b_pi
    shares = v2(pb, pl, 24)  # rows t_u, t_f, a_f
    for d in range(3):
        out[OUT_UNBRAKED + d] = yd_user[d] + y_f[d]
        shares[0, d] = b_cmd * yd_user[d]
        shares[1, d] = b_pi * y_f[d]
        scratch[d] = shares[0, d] + shares[1, d] if closest else b_cmd * out[OUT_UNBRAKED + d]
    # the obstacle stop and the feasibility stage (controller.control.feasibility)
    # the stop is the avoidance's last resort and part of the stage: off with either (the paper's pipeline)
    # (the closest mode replaces it by the evasion and its hold, controller.control.feasibility)
    n_seen = n_obs if flags[1] > 0.0 and feas_prm[FE.PRM_ON] != 0.0 and not closest else 0
    held = FE.obstacle_hold(v1(pb, pl, 14), n_seen, av_out[KA.OUT_DFILT], v2(aab, aal, 15)[1, 0])
    out[OUT_OBSTACLE_STOP] = 1.0 if held else 0.0
    if held:
        for d in range(3):
            scratch[d] = 0.0
            shares[0, d] = 0.0
            shares[1, d] = 0.0
    feas_ji, feas_j = v2(pb, pl, 12), v2(pb, pl, 13)
    r_ahead = np.inf
    if feas_prm[FE.PRM_ON] != 0.0:
        if not KA.rigid_ee_jacobian(feas_state[FE.ST_Q : FE.ST_Q + 3], ee_k0, ee_grad, apb, apl, awb, awl, aab, aal,
                                    feas_j):  # fmt: skip
            return False
        qp, jp = v1(pb, pl, 15), v2(pb, pl, 16)
        if FE.probe_point(feas_j, scratch, feas_prm, feas_state, feas_ji, qp):
            ok = KA.rigid_ee_jacobian(qp, ee_k0, ee_grad, apb, apl, awb, awl, aab, aal, jp)
            r_ahead = FE.det3(jp) / feas_prm[FE.PRM_DET0] if ok else 0.0  # no closure ahead: towards
    shp_prm, ring, shp_state, pend = v1(pb, pl, 17), v2(pb, pl, 18), v1(pb, pl, 19), v1(pb, pl, 20)
    if feas_prm[FE.PRM_ON] != 0.0:  # (off, the stage returns the command unread)
        SH.shaper_pending(ring, shp_prm, shp_state, dt, pend)
    feas_out = out[OUT_FEAS : OUT_FEAS + FE.OUT_SIZE]
    part, grad = shares[1] if held else y_f, av_out[KA.OUT_GRAD : KA.OUT_GRAD + 3]  # (held: zeros)
    FE.feasible_command(feas_j, q_a, scratch, ds_x, feas_prm, feas_state, feas_ji, feas_out, r_ahead, pend, factors,
                        part, 0.0 if held else b_pi, grad)  # fmt: skip
    # y_user: the operator's share of what the stage let through (controller.control.windup),
    # the same Euler as y_d, through the same input shaper (else the shaper's delay would count
    # as the avoidance's displacement); eq. (15)'s state keeps only what the avoidance got
    user = v1(pb, pl, 23)
    if feas_prm[FE.PRM_ON] != 0.0:
        if closest:
            WU.applied_parts(feas_out[FE.OUT_PART : FE.OUT_PART + 3], scratch, feas_out[FE.OUT_PASSED], user, shares[2])
        else:
            WU.applied_shares(shares[0], shares[1], scratch, user, shares[2])
        if flags[1] > 0.0:
            WU.unwind_return(ret_x, y_f, shares[2], dt)
    else:  # the paper's pipeline: y_user is b_Pi y_i' as given
        for d in range(3):
            user[d] = shares[0, d]
    SH.shape_command(v2(pb, pl, 21), v1(pb, pl, 17), v1(pb, pl, 22), user, feas_prm[FE.PRM_ON] != 0.0)
    for d in range(3):
        y_user[d] = y_user[d] + dt * user[d]
        out[OUT_Y_USER + d] = y_user[d]
    SH.shape_command(ring, shp_prm, shp_state, scratch, feas_prm[FE.PRM_ON] != 0.0)  # part of the stage
    _lowpass2_step(ds_ad, ds_bd, ds_x, scratch)
    for d in range(3):
        out[OUT_YD_D + d] = ds_x[0, d]
        out[OUT_YDD_D + d] = ds_x[1, d]
        y_d[d] = y_d[d] + dt * yd_prev[d]  # explicit Euler (paper Fig. 4)
        yd_prev[d] = ds_x[0, d]
        out[OUT_Y_D + d] = y_d[d]
    return True


@kernel
def _back(pb, pl, inv_out, i_servo):
    """Desired actuators, velocities, model output and residuals from an inversion's out row
    (the same layout for both inversions: q_a (3), q'_a (3), y (3), loop residual; the servo
    residual at ``i_servo``)."""
    q_a = v1(pb, pl, 2)
    out = v1(pb, pl, 8)
    for d in range(3):
        q_a[d] = inv_out[d]
        out[OUT_Q_A + d] = inv_out[d]
        out[OUT_QD_A + d] = inv_out[3 + d]
        out[OUT_Y_MODEL + d] = inv_out[6 + d]
    out[OUT_C_RES] = inv_out[9]
    out[OUT_S_RES] = inv_out[i_servo]


@kernel
def step_flexible(pb, pl, filters, av_args, dt, inv, src, obstacles, n_obs):
    """One period with the flexible inversion; ``inv`` = the buffers and scalars of
    :func:`controller.control._inverse.flexible_step` around its (y_d, y_d', y_d'')."""
    rb, rl, ipb, ipl, iwb, iwl, iib, iil, inp, prev, y_ref, yd, h, c_tol, s_tol, in_tol = inv
    if not _front(pb, pl, src, filters, obstacles, n_obs, v1(rb, rl, 0), av_args, dt):
        return PIPE_AVOIDANCE_FAILED
    out = v1(pb, pl, 8)
    y_d, yd_d, ydd_d = out[OUT_Y_D : OUT_Y_D + 3], out[OUT_YD_D : OUT_YD_D + 3], out[OUT_YDD_D : OUT_YDD_D + 3]
    status = KI.flexible_step(
        rb, rl, ipb, ipl, iwb, iwl, iib, iil, inp, prev, y_ref, yd, y_d, yd_d, ydd_d, h, c_tol, s_tol, in_tol
    )
    if status != KI.OUT_OK:
        return PIPE_INVERSION + status
    _back(pb, pl, v1(rb, rl, 10), 10)
    return PIPE_OK


@kernel
def step_rigid(pb, pl, filters, av_args, dt, inv, src, obstacles, n_obs):
    """One period with the rigid inversion; ``inv`` = the buffers and scalars of
    :func:`controller.control._rigid.rigid_checked_step` around its (y_d, y_d', y_d'')."""
    rb, rl, ipb, ipl, iwb, iwl, yd, ydv, save, rng, ee_k0, tol, max_iter = inv
    if not _front(pb, pl, src, filters, obstacles, n_obs, v1(rb, rl, 0), av_args, dt):
        return PIPE_AVOIDANCE_FAILED
    out = v1(pb, pl, 8)
    y_d, yd_d, ydd_d = out[OUT_Y_D : OUT_Y_D + 3], out[OUT_YD_D : OUT_YD_D + 3], out[OUT_YDD_D : OUT_YDD_D + 3]
    status = KR.rigid_checked_step(
        rb, rl, ipb, ipl, iwb, iwl, yd, ydv, save, rng, y_d, yd_d, ydd_d, ee_k0, tol, max_iter
    )
    if status != KR.RIGID_OK:
        return PIPE_INVERSION + status
    _back(pb, pl, v1(rb, rl, 6), 9)
    return PIPE_OK
