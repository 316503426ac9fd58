"""The lockstep runner's compiled block of periods (private; see controller.offline.lockstep).

One call runs periods ``ctl[CTL_K]`` .. ``ctl[CTL_END] - 1`` of a scenario: per period the fused
pipeline step (:func:`controller.control._pipeline.step_flexible` or ``step_rigid``: one kernel each,
as a cached kernel cannot take the step from Python as an argument), the rig period
(:func:`rigsim.dynamics.rig_step_arena`, camera included) and the log rows -- the same calls,
in the same order, as one :meth:`Pipeline.step_into` and one :meth:`RigSim.advance` per period.
It returns early, with ``ctl[CTL_K]`` the period to go on with, where Python has work:

* BLOCK_NOISE: period k needs fresh camera noise (:meth:`RigSim.refill_camera_noise`);
  nothing of period k is done yet;
* BLOCK_PIPELINE: the pipeline failed in period k (its status in ``ctl[CTL_PIPE_STATUS]``); the
  rig part of period k is not done; Python e-stops (``ctl[CTL_ESTOP]`` = 1 and the hold setpoint
  in ``sp``) and calls again for period k;
* BLOCK_DIVERGED: the rig diverged in period k (:meth:`RigSim.raise_diverged`);
* BLOCK_RIG: period k - 1 is done and :func:`rigsim.dynamics.needs_python` (a refused
  setpoint, holding, a strain-noise block boundary: :meth:`RigSim.after_period`).

Buffers (``logs``): u (n, 3) operator velocities; hands (n, m, 3) x, y, radius [m]; perm (m,)
int64 the hands in the camera's order (sorted by id); out (n, OUT_SIZE) the pipeline's out rows;
rig (n, 7) encoders (a [m], b [m], gamma [rad], alpha [rad]) and the true EE pose [m, m, rad];
q (n, rig's n) the rig's coordinates; cam (>= frames, 4) t_capture [s] and the camera's EE pose;
sp (6,) the rig's setpoint [q_a (3), q_a' (3)]: the pipeline's each period until an e-stop,
then what Python left there. Nothing here allocates.
"""

from __future__ import annotations

from controller.control import _pipeline as KP
from rigsim import dynamics as D
from rigsim.numerics.flat import v1, v2
from rigsim.numerics.jit import helper, kernel

BLOCK_DONE, BLOCK_NOISE, BLOCK_PIPELINE, BLOCK_DIVERGED, BLOCK_RIG = 0, 1, 2, 3, 4
# ctl (int64): next period, end of the block, e-stopped, rig holding, camera frames logged, pipeline status
CTL_K, CTL_END, CTL_ESTOP, CTL_HOLDING, CTL_FRAMES, CTL_PIPE_STATUS = 0, 1, 2, 3, 4, 5
CTL_SIZE = 6
_PIPE_U = KP.PIPE_NAMES.index("u")
_PIPE_OUT = KP.PIPE_NAMES.index("out")


@helper
def _prologue(pb, pl, rig, logs, k):
    """Period k's operator velocity into the pipeline and hands into the camera; True if the rig
    needs fresh camera noise first."""
    buf, lay, counts = rig
    u_all, hands, perm = logs[0], logs[1], logs[2]
    u = v1(pb, pl, _PIPE_U)
    for d in range(3):
        u[d] = u_all[k, d]
    seen = v2(buf, D.arena_groups(lay, counts)[2], D.S_HANDS)
    for j in range(perm.shape[0]):
        seen[j, 0] = hands[k, perm[j], 0]
        seen[j, 1] = hands[k, perm[j], 1]
    return D.camera_noise_short(buf, lay, counts)


@helper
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
    if D.rig_step_arena(buf, lay, counts, sp) != D.RIG_OK:
        return BLOCK_DIVERGED  # (RIG_NEED_NOISE cannot be: the prologue checked it)
    _, _, sl, _, ol = D.arena_groups(lay, counts)
    enc, pose, q, frame = v1(buf, ol, D.O_ENC), v1(buf, ol, D.O_POSE), v1(buf, sl, 0), v1(buf, ol, D.O_FRAME)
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
    if D.needs_python(buf, lay, counts, ctl[CTL_HOLDING] != 0):
        return BLOCK_RIG
    return BLOCK_DONE


@helper
def _run(step, fixed, src, rig, logs, ctl):
    """The block loop around ``step`` (:func:`controller.control._pipeline.step_flexible` or ``step_rigid``,
    a compile-time constant of the kernels below)."""
    pb, pl, filters, av_args, dt, inv = fixed
    hands = logs[1]
    while ctl[CTL_K] < ctl[CTL_END]:
        k = ctl[CTL_K]
        if _prologue(pb, pl, rig, logs, k):
            return BLOCK_NOISE
        if ctl[CTL_ESTOP] == 0:
            status = step(pb, pl, filters, av_args, dt, inv, src, hands[k], hands.shape[1])
            if status != KP.PIPE_OK:
                ctl[CTL_PIPE_STATUS] = status
                return BLOCK_PIPELINE
        code = _epilogue(pb, pl, rig, logs, ctl, k)
        if code != BLOCK_DONE:
            return code
    return BLOCK_DONE


@kernel
def block_flexible(fixed, src, rig, logs, ctl):
    """Periods ctl[CTL_K] .. ctl[CTL_END] - 1 with the flexible inversion (module doc); ``fixed``:
    :attr:`controller.control.pipeline.Pipeline.fused_args`, ``rig``: :attr:`RigSim.kernel_arena`."""
    return _run(KP.step_flexible, fixed, src, rig, logs, ctl)


@kernel
def block_rigid(fixed, src, rig, logs, ctl):
    """:func:`block_flexible` with the rigid inversion."""
    return _run(KP.step_rigid, fixed, src, rig, logs, ctl)
