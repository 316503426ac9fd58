"""The per-period record of one lockstep run (:class:`RunLog`): what
:mod:`controller.offline.lockstep` writes and :mod:`controller.offline.scenario_metrics` and
:mod:`controller.offline.plots` read. Units SI, inertial frame; actuators (a, b, gamma)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RunLog:
    """Per-period time series of one run (rows = periods)."""

    t: np.ndarray
    y_d: np.ndarray  # desired output fed to the inversion
    y_user: np.ndarray  # the operator's path: Euler of its share of the applied command (controller.control.windup)
    ee_true: np.ndarray
    q_a_d: np.ndarray
    q_a_meas: np.ndarray
    b_pi: np.ndarray
    braking: np.ndarray
    d_crit: np.ndarray
    d_true: np.ndarray  # min clearance of the rig's true control points to the hands
    yd_unbraked: np.ndarray
    yd_braked: np.ndarray
    hands: np.ndarray  # (N, m, 3)
    cam_t: np.ndarray  # camera frames: capture times
    cam_ee: np.ndarray  # camera EE poses
    cam_err: np.ndarray  # |camera EE - y_d(capture time)| (xy) [m]
