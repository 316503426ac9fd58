"""The lockstep runner's compiled block of periods (private; see controller.offline.lockstep).

One call runs periods ``ctl[CTL_K]`` .. ``ctl[CTL_END] - 1`` of a scenario: per period the fused
pipeline step (:func:`controller.control._pipeline.step_flexible` or ``step_rigid``: one kernel each,
as a cached kernel cannot take the step from Python as an argument), the rig period
(:func:`rigsim.rig_period.rig_step_arena`, camera included) and the log rows -- the same calls,
in the same order, as one :meth:`Pipeline.step_into` and one :meth:`RigSim.advance` per period.
It returns early, with ``ctl[CTL_K]`` the period to go on with, where Python has work:

* BLOCK_NOISE: period k needs fresh camera noise (:meth:`RigSim.refill_camera_noise`);
  nothing of period k is done yet;
* BLOCK_PIPELINE: the pipeline failed in period k (its status in ``ctl[CTL_PIPE_STATUS]``); the
  rig part of period k is not done; Python e-stops (``ctl[CTL_ESTOP]`` = 1 and the hold setpoint
  in ``sp``) and calls again for period k;
* BLOCK_DIVERGED: the rig diverged in period k (:meth:`RigSim.raise_diverged`);
* BLOCK_RIG: period k - 1 is done and :func:`rigsim.rig_period.needs_python` (a refused
  setpoint, holding, a strain-noise block boundary: :meth:`RigSim.after_period`);
* BLOCK_LIMIT: the limit checker trips in period k, as the live controller's supervisor would
  (:class:`controller.runtime.supervisor.Limits`, in ``lim``): ``ctl[CTL_LIMIT]`` = LIMIT_MEASURED
  (the measurement of period k - 1 beyond range; nothing of period k is done) or LIMIT_DESIRED
  (period k's pipeline output beyond range or speed; its rig part is not done). Python latches
  the supervisor and calls again for period k, e-stopped.

``lim`` (float64, LIM_SIZE): range x (1 - margin) of a, b, gamma [m, m, rad], speed_max of a, b,
gamma [m/s, m/s, rad/s], strain_max [-] (:func:`limit_row`). The measured strains are checked
without the strain-gauge noise the rig adds in Python (:meth:`RigSim.after_period`); its std is
orders of magnitude below strain_max.

Buffers (``logs``): u (n, 3) operator velocities; hands (n, m, 3) x, y, radius [m]; perm (m,)
int64 the hands in the camera's order (sorted by id); out (n, OUT_SIZE) the pipeline's out rows;
rig (n, 7) encoders (a [m], b [m], gamma [rad], alpha [rad]) and the true EE pose [m, m, rad];
q (n, rig's n) the rig's coordinates; cam (>= frames, 4) t_capture [s] and the camera's EE pose;
sp (6,) the rig's setpoint [q_a (3), q_a' (3)]: the pipeline's each period until an e-stop,
then what Python left there. Nothing here allocates.
"""

from __future__ import annotations

import numpy as np

from controller.control import _pipeline as KP
from rigsim import rig_period as RP
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import helper, kernel

BLOCK_DONE, BLOCK_NOISE, BLOCK_PIPELINE, BLOCK_DIVERGED, BLOCK_RIG, BLOCK_LIMIT = 0, 1, 2, 3, 4, 5
# ctl (int64): next period, end of the block, e-stopped, rig holding, camera frames logged,
# pipeline status, which limit check tripped
CTL_K, CTL_END, CTL_ESTOP, CTL_HOLDING, CTL_FRAMES, CTL_PIPE_STATUS, CTL_LIMIT = 0, 1, 2, 3, 4, 5, 6
CTL_SIZE = 7
LIMIT_NONE, LIMIT_MEASURED, LIMIT_DESIRED = 0, 1, 2
LIM_RANGE, LIM_SPEED, LIM_STRAIN, LIM_SIZE = 0, 3, 6, 7
_O_STRAIN = 1  # the strains' row in the rig's out rows (enc, strain, current, pose, ...)
_PIPE_U = KP.PIPE_NAMES.index("u")
_PIPE_OUT = KP.PIPE_NAMES.index("out")


def limit_row(limits) -> np.ndarray:
    """``lim`` from a :class:`controller.runtime.supervisor.Limits` (the live supervisor's numbers)."""
    return np.array([*limits.range, *limits.speed_max, limits.strain_max], dtype=float)


@helper
def _beyond(x, i0, lim, j0, n):
    """True if some |x[i0 + j]| is not <= lim[j0 + j] for j < n (NaN trips, as in Limits)."""
    for j in range(n):
        if not abs(x[i0 + j]) <= lim[j0 + j]:
            return True
    return False


@helper
def _measured_trip(rig, lim):
    """The supervisor's check of the newest measurement: encoders a, b, gamma and the strains."""
    buf, lay, counts = rig
    ol = RP.arena_groups(lay, counts)[4]
    enc, strain = v1(buf, ol, RP.O_ENC), v1(buf, ol, _O_STRAIN)
    if _beyond(enc, 0, lim, LIM_RANGE, 3):
        return True
    return _beyond(strain, 0, lim, LIM_STRAIN, 1) or _beyond(strain, 1, lim, LIM_STRAIN, 1)


@helper
def _desired_trip(pb, pl, lim):
    """The supervisor's check of the pipeline's setpoint: q_a beyond range, q_a' beyond speed."""
    out = v1(pb, pl, _PIPE_OUT)
    return _beyond(out, KP.OUT_Q_A, lim, LIM_RANGE, 3) or _beyond(out, KP.OUT_Q_A + 3, lim, LIM_SPEED, 3)


@kernel
def _prologue(pb, pl, rig, logs, k):
    """Period k's operator velocity into the pipeline and hands into the camera; True if the rig
    needs fresh camera noise first."""
    buf, lay, counts = rig
    u_all, hands, perm = logs[0], logs[1], logs[2]
    u = v1(pb, pl, _PIPE_U)
    for d in range(3):
        u[d] = u_all[k, d]
    seen = v2(buf, RP.arena_groups(lay, counts)[2], RP.S_HANDS)
    for j in range(perm.shape[0]):
        seen[j, 0] = hands[k, perm[j], 0]
        seen[j, 1] = hands[k, perm[j], 1]
    return RP.camera_noise_short(buf, lay, counts)


@kernel
def _epilogue(pb, pl, rig, logs, ctl, k):
    """Period k after the pipeline: its out row logged and its setpoint taken (unless e-stopped),
    the rig period, the rig's log rows and frame; the block's code for what follows."""
    buf, lay, counts = rig
    out_log, rig_log, q_log, cam_log, sp = logs[3], logs[4], logs[5], logs[6], logs[7]
    if ctl[CTL_ESTOP] == 0:
        out = v1(pb, pl, _PIPE_OUT)
        for i in range(out.shape[0]):
            out_log[k, i] = out[i]
        for i in range(6):
            sp[i] = out[KP.OUT_Q_A + i]  # q_a and q_a' are adjacent
    if RP.rig_step_arena(buf, lay, counts, sp) != RP.RIG_OK:
        return BLOCK_DIVERGED  # (RIG_NEED_NOISE cannot be: the prologue checked it)
    _, _, sl, _, ol = RP.arena_groups(lay, counts)
    enc, pose, q, frame = v1(buf, ol, RP.O_ENC), v1(buf, ol, RP.O_POSE), v1(buf, sl, 0), v1(buf, ol, RP.O_FRAME)
    for i in range(4):
        rig_log[k, i] = enc[i]
    for i in range(3):
        rig_log[k, 4 + i] = pose[i]
    for i in range(q.shape[0]):
        q_log[k, i] = q[i]
    if frame[0] > 0.0:
        f = ctl[CTL_FRAMES]
        for i in range(4):
            cam_log[f, i] = frame[1 + i]
        ctl[CTL_FRAMES] = f + 1
    ctl[CTL_K] = k + 1
    if RP.needs_python(buf, lay, counts, ctl[CTL_HOLDING] != 0):
        return BLOCK_RIG
    return BLOCK_DONE


@kernel
def _run(step, fixed, src, rig, logs, lim, ctl):
    """The block loop around ``step`` (:func:`controller.control._pipeline.step_flexible` or ``step_rigid``,
    a compile-time constant of the kernels below)."""
    pb, pl, filters, av_args, dt, inv = fixed
    hands = logs[1]
    while ctl[CTL_K] < ctl[CTL_END]:
        k = ctl[CTL_K]
        if ctl[CTL_ESTOP] == 0 and _measured_trip(rig, lim):
            ctl[CTL_LIMIT] = LIMIT_MEASURED
            return BLOCK_LIMIT
        if _prologue(pb, pl, rig, logs, k):
            return BLOCK_NOISE
        if ctl[CTL_ESTOP] == 0:
            status = step(pb, pl, filters, av_args, dt, inv, src, hands[k], hands.shape[1])
            if status != KP.PIPE_OK:
                ctl[CTL_PIPE_STATUS] = status
                return BLOCK_PIPELINE
            if _desired_trip(pb, pl, lim):
                ctl[CTL_LIMIT] = LIMIT_DESIRED
                return BLOCK_LIMIT
        code = _epilogue(pb, pl, rig, logs, ctl, k)
        if code != BLOCK_DONE:
            return code
    return BLOCK_DONE


@kernel
def block_flexible(fixed, src, rig, logs, lim, ctl):
    """Periods ctl[CTL_K] .. ctl[CTL_END] - 1 with the flexible inversion (module doc); ``fixed``:
    :attr:`controller.control.pipeline.Pipeline.fused_args`, ``rig``: :attr:`RigSim.kernel_arena`."""
    return _run(KP.step_flexible, fixed, src, rig, logs, lim, ctl)


@kernel
def block_rigid(fixed, src, rig, logs, lim, ctl):
    """:func:`block_flexible` with the rigid inversion."""
    return _run(KP.step_rigid, fixed, src, rig, logs, lim, ctl)
