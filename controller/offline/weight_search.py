"""The paper's brute-force search for output-redefinition weights (Sec. 4.3).

1. Grid over (w_p2, w_r2, w_p3, w_r3) in [0, w_max]; keep the sets whose zero dynamics are
   stable at the middle pose (exact reduced form, :mod:`controller.control.zero_dynamics`).
2. Of those, keep the sets that stay minimum phase, with a margin, at every pose of a grid
   spanning the actuator ranges (the zero dynamics depend on gamma strongly, on a, b hardly).
3. Rank the survivors closest to the end-effector (all weights 1) by a time simulation of the
   nonlinear inverse model: a short motion, then the output at rest. Two things are bad for the
   operator and are added, each made dimensionless:
   - *ringing*: the actuators keep oscillating with the zero dynamics while the output rests
     (peak-to-peak over the rest window / actuator range, worst actuator) -- on the real robot,
     with an inexact model, that oscillation excites the links;
   - *redefinition error*: how far the true end-effector strays from y_d (max position error /
     motion length) -- zero for the end-effector output, large for weights near 0.
   The score is their sum; the weights with the lowest score win.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.control.inversion import FlexibleInversion
from controller.control.weights import END_EFFECTOR, RedefinitionWeights
from controller.control.zero_dynamics import exact_zero_dynamics, pose_grid
from rigsim.config import RigConfig


@dataclass(frozen=True)
class Candidate:
    weights: RedefinitionWeights
    distance: float  # Euclidean distance of the weights from all-ones
    worst_real_part: float  # max zero-dynamics real part over the pose grid [1/s]
    ringing: float  # max over actuators of (peak-to-peak at rest) / range  [-]
    ee_error_m: float  # max |true EE position - y_d| during the simulation [m]

    @property
    def score(self) -> float:
        return self.ringing + self.ee_error_m / float(np.linalg.norm(RING_MOTION[:2]))

    def as_dict(self) -> dict:
        w = self.weights
        return {
            "weights": [float(w.wp2), float(w.wr2), float(w.wp3), float(w.wr3)],
            "distance_from_ee": self.distance,
            "worst_max_real_part": self.worst_real_part,
            "ringing": self.ringing,
            "ee_error_m": self.ee_error_m,
            "score": self.score,
        }


def quintic(t: float, duration: float) -> tuple[float, float, float]:
    """Rest-to-rest quintic s(t) in [0, 1] with its first two derivatives [1/s, 1/s^2]."""
    s = min(max(t / duration, 0.0), 1.0)
    if t >= duration:
        return 1.0, 0.0, 0.0
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    a = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    return p, v, a


# the test motion of the time simulation: 3 cm in x, 2 cm in y, 0.1 rad in 0.5 s from the
# middle pose (well inside the actuator ranges), then 2 s at rest; the rest window starts 0.1 s
# after the stop
RING_MOTION = np.array([0.03, 0.02, 0.1])
RING_MOVE_S = 0.5
RING_REST_S = 2.0
RING_SETTLE_S = 0.1


def time_simulation(inv: FlexibleInversion, weights: RedefinitionWeights, cfg: RigConfig) -> tuple[float, float]:
    """(ringing, max EE position error [m]) of the inverse model for :data:`RING_MOTION`.

    ringing = max over a, b, gamma of (peak-to-peak in the rest window) / (actuator range);
    both ``inf`` if the inversion fails.
    """
    inv.set_weights(weights)
    y0 = inv.reset(np.zeros(3))
    dt = inv.period_s
    n_move = int(round(RING_MOVE_S / dt))
    n_total = n_move + int(round(RING_REST_S / dt))
    n_skip = n_move + int(round(RING_SETTLE_S / dt))
    hist = np.empty((n_total - n_skip, 3))
    ee_err = 0.0
    try:
        for k in range(1, n_total + 1):
            p, v, a = quintic(k * dt, RING_MOVE_S)
            y_d = y0 + RING_MOTION * p
            out = inv.step(y_d, RING_MOTION * v, RING_MOTION * a)
            ee_err = max(ee_err, float(np.linalg.norm(inv.model.ee_pose(inv.q)[:2] - y_d[:2])))
            if k > n_skip:
                hist[k - n_skip - 1] = out.q_a
    except Exception:  # noqa: BLE001 - any failure of a candidate disqualifies it
        return float("inf"), float("inf")
    act = cfg.actuators
    rng = np.array(act.ranges)
    return float(np.max(np.ptp(hist, axis=0) / rng)), ee_err


def search(
    cfg: RigConfig,
    *,
    step: float = 0.1,
    w_max: float = 1.2,
    margin: float = 0.05,
    n_ring: int = 60,
    poses: list[tuple[float, float, float]] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> list[Candidate]:
    """Candidates minimum phase on the pose grid (max real part <= -margin), ranked by ringing.

    ``n_ring``: how many of the stable sets closest to all-ones get the time simulation.
    """
    inv = FlexibleInversion(cfg, END_EFFECTOR)
    values = np.round(np.arange(0.0, w_max + 1e-9, step), 6)
    grid = list(itertools.product(values, repeat=4))
    poses = pose_grid(cfg) if poses is None else poses
    # order poses so that the ones most likely to fail (gamma at the extremes) come first
    poses = sorted(poses, key=lambda p: -abs(p[2]))
    middle: list[tuple[float, tuple[float, ...]]] = []
    for i, w in enumerate(grid):
        inv.set_weights(RedefinitionWeights(*w))
        if exact_zero_dynamics(inv).max_real_part <= -margin:
            middle.append((float(np.linalg.norm(np.asarray(w) - 1.0)), w))
        if progress and i % 500 == 0:
            progress("middle pose", i / len(grid))
    middle.sort()
    stable: list[tuple[float, tuple[float, ...], float]] = []
    for j, (dist, w) in enumerate(middle):
        if len(stable) >= n_ring:
            break
        inv.set_weights(RedefinitionWeights(*w))
        worst = -np.inf
        for p in poses:
            worst = max(worst, exact_zero_dynamics(inv, p).max_real_part)
            if worst > -margin:
                break
        if worst <= -margin:
            stable.append((dist, w, worst))
        if progress and j % 20 == 0:
            progress("pose grid", len(stable) / n_ring)
    out = []
    for k, (dist, w, worst) in enumerate(stable):
        weights = RedefinitionWeights(*w)
        ring, ee = time_simulation(inv, weights, cfg)
        out.append(Candidate(weights, dist, worst, ring, ee))
        if progress:
            progress("time simulation", (k + 1) / len(stable))
    out.sort(key=lambda c: (c.score, c.distance))
    return out
