"""Open-loop trajectory tracking through an inversion into a plant (no avoidance, no braking).

The paper's comparison of flexible and rigid inversion (Sec. 5.1): a desired end-effector
trajectory, the inversion's desired actuator states sent to the rig's servos, the measured
end-effector compared with the desired one. The inverse model's output is never corrected by
measurements (the paper feeds back no end-effector measurement either).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.control.inversion import Inversion
from rigsim.plant import Setpoint, SimulatedPlant

Trajectory = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]  # t -> (y, y', y'')


@dataclass(frozen=True)
class TrackingRun:
    """Time series of one run, sampled every control period (rows)."""

    t_s: np.ndarray  # (N,)
    y_d: np.ndarray  # (N, 3) desired output [m, m, rad]
    y_model: np.ndarray  # (N, 3) the inverted model's output (redefined / rigid EE)
    ee_true: np.ndarray  # (N, 3) the simulated rig's true end-effector pose
    y_r_true: np.ndarray  # (N, 3) the redefined output evaluated on the rig's own state (if asked)
    q_a_d: np.ndarray  # (N, 3) desired actuator positions sent

    def max_ee_error_m(self) -> float:
        return float(np.max(np.linalg.norm(self.ee_true[:, :2] - self.y_d[:, :2], axis=1)))

    def residual_oscillation_m(self, last_s: float = 1.0) -> float:
        """End-effector position peak-to-peak (max of x, y) over the last ``last_s`` seconds."""
        dt = self.t_s[1] - self.t_s[0]
        tail = self.ee_true[-int(round(last_s / dt)) :, :2]
        return float(np.max(np.ptp(tail, axis=0)))


def quintic_trajectory(y0: np.ndarray, move: np.ndarray, duration_s: float) -> Trajectory:
    """Rest-to-rest quintic from y0 by ``move`` [m, m, rad] in ``duration_s``."""

    def traj(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = min(max(t / duration_s, 0.0), 1.0)
        if t >= duration_s:
            return y0 + move, np.zeros(3), np.zeros(3)
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        v = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
        a = (60 * s - 180 * s**2 + 120 * s**3) / duration_s**2
        return y0 + move * p, move * v, move * a

    return traj


def track(
    inversion: Inversion,
    rig: SimulatedPlant,
    make_trajectory: Callable[[np.ndarray], Trajectory],
    seconds: float,
    redefined_output: Callable[[np.ndarray], np.ndarray] | None = None,
) -> TrackingRun:
    """Run ``seconds`` of the trajectory built from the start output y0 (both at the middle pose).

    ``rig``: any simulated plant (:class:`rigsim.plant.SimulatedPlant`: reset, step, the true
    end-effector and coordinates), e.g. :class:`rigsim.simulator.RigSim`.

    ``redefined_output``: optional y_r(q_rig) evaluated on the rig's state each period (for the
    closed-loop check that the rig's redefined output follows y_d).
    """
    rig.reset()
    y0 = inversion.reset(np.zeros(3))
    traj = make_trajectory(y0)
    dt = rig.period_s
    n = int(round(seconds / dt))
    rows = {k: np.empty((n, 3)) for k in ("y_d", "y_model", "ee", "yr", "qa")}
    t = np.arange(1, n + 1) * dt
    for k in range(n):
        y_d, yd_d, ydd_d = traj(t[k])
        out = inversion.step(y_d, yd_d, ydd_d)
        rig.step(Setpoint(out.q_a, out.qd_a))
        rows["y_d"][k] = y_d
        rows["y_model"][k] = out.y_model
        rows["ee"][k] = rig.true_ee_pose()
        rows["yr"][k] = redefined_output(rig.q) if redefined_output is not None else np.nan
        rows["qa"][k] = out.q_a
    return TrackingRun(t, rows["y_d"], rows["y_model"], rows["ee"], rows["yr"], rows["qa"])
