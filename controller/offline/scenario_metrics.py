"""Claim metrics of a lockstep run, computed from its :class:`~controller.offline.run_log.RunLog` only.

These complement the basic metrics of :func:`controller.offline.lockstep.metrics` with what the paper's
scenarios claim (bench/README.md, "Scenarios"):

- ``round_deviation_m``: per round of an ellipse scenario, the largest distance [m] of the
  camera's EE from the operator's path at the same time (``y_user``: the operator's share of
  the command the feasibility stage let through, :mod:`controller.control.windup`; braked and
  shaped as y_d) -- how far the avoidance displaced the robot from where the operator steered it.
- ``max_ee_displacement_m``, ``ee_motion_normal_to_along_ratio``: the largest excursion of the
  EE from its start, and that excursion's component normal to the obstacle direction over its
  component along it (obstacle direction: from the hand's closest approach to the EE's start
  towards the EE's start). Pivot action: > 1 (sideways); purely repulsive: < 1 (pushed away).
- ``final_ee_speed_m_per_s``: the largest EE speed in the last ``rest_s`` seconds, each speed a
  displacement over a 0.1 s window of the rig's true EE (the camera's 0.2 mm noise would dominate
  1 mm/s over shorter windows), so a decaying vibration does not count as motion.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from controller.offline.run_log import RunLog
    from controller.offline.scenario import Scenario
    from rigsim.config import RigConfig

SPEED_WINDOW_S = 0.1


def user_deviation(run: RunLog) -> np.ndarray:
    """|camera EE - y_user| (xy) [m] at each camera frame (times ``run.cam_t``)."""
    user = np.column_stack([np.interp(run.cam_t, run.t, run.y_user[:, k]) for k in range(2)])
    return np.linalg.norm(run.cam_ee[:, :2] - user, axis=1)


def round_deviations(run: RunLog, sc: Scenario) -> list[float] | None:
    """Per ellipse round, max |camera EE - y_user| [m] over the round's frames; None without an ellipse."""
    e = sc.ellipse
    if e is None or run.cam_t.size == 0:
        return None
    dev = user_deviation(run)
    out = []
    for k in range(int(round(e["rounds"]))):
        t0 = e["t0"] + k * e["period_s"]
        sel = (run.cam_t >= t0) & (run.cam_t < t0 + e["period_s"])
        out.append(float(np.max(dev[sel])) if np.any(sel) else float("nan"))
    return out


def ee_excursion(run: RunLog) -> tuple[float, float | None]:
    """(largest |EE - EE(0)| [m], its normal/along ratio w.r.t. the obstacle direction or None)."""
    ee = run.ee_true[:, :2]
    disp = ee - ee[0]
    norms = np.linalg.norm(disp, axis=1)
    k = int(np.argmax(norms))
    if run.hands.shape[1] == 0:
        return float(norms[k]), None
    gaps = np.linalg.norm(run.hands[:, :, :2] - ee[0], axis=2)  # (N, m): each hand to the EE's start
    i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    u = ee[0] - run.hands[i, j, :2]
    u_norm = float(np.linalg.norm(u))
    if u_norm < 1e-9:
        return float(norms[k]), None
    u = u / u_norm
    along = float(abs(disp[k] @ u))
    normal = float(abs(disp[k, 0] * -u[1] + disp[k, 1] * u[0]))
    return float(norms[k]), normal / max(along, 1e-12)


def final_ee_speed(run: RunLog, sc: Scenario) -> float:
    """Largest EE speed [m/s] in the last rest_s, from 0.1 s displacements of the true EE."""
    dt = float(run.t[1] - run.t[0])
    w = max(1, int(round(SPEED_WINDOW_S / dt)))
    tail = run.ee_true[-max(int(round(sc.rest_s / dt)), w + 1) :, :2]
    if tail.shape[0] <= w:
        return 0.0
    return float(np.max(np.linalg.norm(tail[w:] - tail[:-w], axis=1)) / (w * dt))


def claim_metrics(run: RunLog, sc: Scenario, cfg: RigConfig) -> dict:
    """The metrics above as one dict (keys of ``flexteleop scenario --json``)."""
    excursion, ratio = ee_excursion(run)
    return {
        "round_deviation_m": round_deviations(run, sc),
        "max_ee_displacement_m": excursion,
        "ee_motion_normal_to_along_ratio": ratio,
        "final_ee_speed_m_per_s": final_ee_speed(run, sc),
    }
