"""The lockstep periods in Python, for a plant without a compiled period (the exact-beam plant).

:func:`run_periods` does per period what the compiled block of :mod:`controller.offline._lockstep`
does (its ``_run``, ``_prologue`` and ``_epilogue``), in the same order and with the live
supervisor's rules: the limit check of the newest measurement, the fused pipeline step
(:meth:`Pipeline.step_into`), the limit check of its setpoint, the plant's period
(:meth:`SimulatedPlant.step`), the log rows. Where the compiled block returns to Python (an
inversion error, a limit trip), this loop latches the same e-stop: the last setpoint that passed
holds at zero velocity for the rest of the run. On :class:`rigsim.simulator.RigSim` it gives the
compiled block's run bit for bit (test), so on another plant the difference is the plant's.

The true clearance (``d_true``) is measured on the plant's own link 3 (``link3_points``: the
exact plant's material points at the control points' arc positions), like the compiled path's
modal points on RigSim. Units SI, inertial frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.control import _pipeline as KP
from controller.control.inversion import InversionError
from controller.control.pipeline import Pipeline
from controller.runtime.supervisor import Supervisor
from rigsim.plant import Setpoint, SimulatedPlant


@dataclass
class Periods:
    """What the periods produced (the arrays the compiled path fills, and its events)."""

    out_log: np.ndarray  # (n, OUT_SIZE) the pipeline's out rows
    rig_log: np.ndarray  # (n, 7) encoders (4) and the true EE pose (3)
    cam: np.ndarray  # (frames, 4) t_capture [s] and the camera's EE pose
    d_true: np.ndarray  # (n,) true clearance of link 3's control points to the hands [m]
    estop: dict | None = None
    limit_trip: dict | None = None
    rig_refusal: dict | None = None


def run_periods(
    plant: SimulatedPlant,
    pipe: Pipeline,
    sup: Supervisor,
    t: np.ndarray,
    u_all: np.ndarray,
    source: str,
    hands_log: np.ndarray,
    column: dict[int, int],
    link3_points: Callable[[], np.ndarray],
    progress: Callable[[float], None] | None = None,
) -> Periods:
    """Periods k = 0 .. n - 1 at times ``t`` (the end of each) [s] on ``plant`` (already reset at
    the scenario's start, as ``pipe``); ``u_all`` (n, 3) operator velocities, ``hands_log`` (n, m, 3)
    hands (x, y, radius) [m], ``column``: hand id -> its column (the camera sees one hand per id);
    ``link3_points()``: (points, 2) the plant's link-3 control points now [m]."""
    n, m = t.size, hands_log.shape[1]
    res = Periods(np.empty((n, pipe.out.size)), np.empty((n, 7)), np.empty((0, 4)), np.full(n, np.inf))
    cam: list[list[float]] = []
    limits = sup.limits
    sp = np.zeros(6)  # the setpoint [q_a, q_a']: the pipeline's each period until an e-stop
    meas = plant.receive()
    enc = np.asarray(meas.encoders if meas is not None else np.zeros(4), dtype=float)
    strains = np.asarray(meas.strains if meas is not None else np.zeros(2), dtype=float)
    estopped = False

    def latch(k: int, reason: str, detail: str) -> None:
        nonlocal estopped
        sup.latch(f"{reason}: {detail}")
        res.estop = {"t_s": float(t[k]), "reason": reason, "detail": detail}
        if k == 0:
            raise RuntimeError(f"the first period e-stopped: {reason}: {detail}")
        res.out_log[k:] = res.out_log[k - 1]  # the last good period stays in effect
        sp[:3] = res.out_log[k - 1, KP.OUT_Q_A : KP.OUT_Q_A + 3]
        sp[3:] = 0.0
        estopped = True

    step = max(1, n // 100)
    for k in range(n):
        plant.set_hands({hid: hands_log[k, i, :2] for hid, i in column.items()})
        if not estopped:
            why = limits.position_trip("measured actuator", enc[:3]) or limits.strain_trip(strains)
            if why is not None:
                res.limit_trip = {"t_s": float(t[k]), "reason": why.removeprefix("limit: ")}
                latch(k, "limit", why.removeprefix("limit: "))
        if not estopped:
            try:
                pipe.step_into(u_all[k], source, hands_log[k])
            except InversionError as exc:
                latch(k, exc.reason, exc.detail)
        if not estopped:
            qa = pipe.out[KP.OUT_Q_A : KP.OUT_Q_A + 6]
            why = limits.position_trip("desired actuator", qa[:3]) or limits.speed_trip(qa[3:])
            if why is not None:
                res.limit_trip = {"t_s": float(t[k]), "reason": why.removeprefix("limit: ")}
                latch(k, "limit", why.removeprefix("limit: "))
            else:
                res.out_log[k] = pipe.out
                sp[:] = qa
        meas = plant.step(Setpoint(sp[:3].copy(), sp[3:].copy()))
        enc, strains = np.asarray(meas.encoders, dtype=float), np.asarray(meas.strains, dtype=float)
        res.rig_log[k, :4] = enc
        res.rig_log[k, 4:] = plant.true_ee_pose()
        if m:
            diff = link3_points()[:, None, :] - hands_log[k, None, :, :2]
            res.d_true[k] = float(np.min(np.linalg.norm(diff, axis=2) - hands_log[k, None, :, 2]))
        if meas.camera is not None:
            cam.append([meas.camera.t_capture_s, *meas.camera.ee_pose])
        if res.rig_refusal is None and meas.status.holding:
            res.rig_refusal = {"t_s": float(t[k]), "reason": meas.status.reason}
        if progress is not None and (k + 1) % step == 0:
            progress((k + 1) / n)
    res.cam = np.array(cam, dtype=float).reshape(-1, 4)
    return res
