"""Where a scripted hand is at time t: waypoints [t, x, y] with a linear or minimum-jerk
profile between them, held before the first and after the last.

A min-jerk segment follows p_i + (10u^3 - 15u^4 + 6u^5)(p_i+1 - p_i), u = (t - t_i)/(t_i+1 - t_i):
the classic model of a reaching human hand (Flash and Hogan 1985), at rest at every waypoint
with continuous velocity and acceleration.

Pure numpy, like :mod:`controller.wire.protocol`: the lockstep runner's scenarios and the console's
live hand scripts use this one definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HAND_PROFILES = ("linear", "min-jerk")


def hand_positions(waypoints: np.ndarray, profile: str, t: np.ndarray) -> np.ndarray:
    """(N, 2) positions [m] at the times t (N,) [s] of a hand following ``waypoints`` (k, 3):
    t [s], x [m], y [m]."""
    w = waypoints
    t = np.asarray(t, dtype=float)
    if profile == "linear" or w.shape[0] == 1:
        return np.column_stack([np.interp(t, w[:, 0], w[:, 1]), np.interp(t, w[:, 0], w[:, 2])])
    i = np.clip(np.searchsorted(w[:, 0], t, side="right") - 1, 0, w.shape[0] - 2)
    span = w[i + 1, 0] - w[i, 0]  # > 0 where it is used: searchsorted skips equal times
    u = np.clip((t - w[i, 0]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
    return w[i, 1:] + s[:, None] * (w[i + 1, 1:] - w[i, 1:])


def hand_position(waypoints: np.ndarray, profile: str, t: float) -> np.ndarray:
    """(x, y) [m] at time t [s] (:func:`hand_positions` at one time)."""
    return hand_positions(waypoints, profile, np.array([t]))[0]


@dataclass(frozen=True)
class Hand:
    """A scripted hand: id, radius [m], waypoints (k, 3) rows t [s], x [m], y [m], profile; in
    view (of the camera, of the controller) from ``appear_s`` [s] until ``leave_s`` [s]: a hand
    that enters the view inside an avoidance zone appears there at once."""

    hand_id: int
    radius_m: float
    waypoints: np.ndarray
    profile: str = "linear"
    appear_s: float = 0.0
    leave_s: float = math.inf

    def in_view(self, t):
        """Whether the hand is in view at time(s) t [s] (a bool or a bool array like t)."""
        return (np.asarray(t) >= self.appear_s) & (np.asarray(t) < self.leave_s)

    def position(self, t: float) -> np.ndarray:
        """Position (x, y) [m] at time t [s]."""
        return hand_position(self.waypoints, self.profile, t)
