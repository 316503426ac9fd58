"""Scenario files (``assets/scenarios/*.toml``): operator input and hand motions over time.

The same two kinds of time series a recorded session holds -- the raw operator EE velocity with
its source, and the hands -- so a recording replays through the lockstep runner exactly like a
scripted scenario. A scenario file:

    name = "static-obstacles"
    description = "..."
    duration_s = 8.0
    preset = "table2"               # avoidance parameters (assets/presets)
    start = [0.0, 0.0, 0.0]         # actuator positions a [m], b [m], gamma [rad]
    rest_s = 1.0                    # the last rest_s seconds are 'at rest' for the oscillation metric

    [operator]
    source = "script"               # gamepad | mouse | script (gamepad and mouse input are low-passed at 1.4 Hz)
    segments = [[t0, t1, vx, vy, omega], ...]    # constant EE velocity [m/s, rad/s] on [t0, t1)
    samples = [[t, vx, vy, omega], ...]          # or: samples, held until the next one
    ellipse = {t0 = 1.0, a_m = 0.1, b_m = 0.05, period_s = 4.0, rounds = 3, axis_deg = 0.0}

    [[hands]]
    id = 1
    radius_m = 0.0
    waypoints = [[t, x, y], ...]    # held before the first and after the last
    profile = "min-jerk"            # between waypoints: "linear" (default) or "min-jerk"
    appear_s = 1.0                  # in view from then on [s] (default 0: from the start); a hand
    leave_s = 4.0                   # that enters the view inside a zone appears there at once

A min-jerk hand (:mod:`controller.wire.hand_path`) is at rest at every waypoint with continuous
velocity and acceleration, so that the repulsion it causes has no kinks (a kink in a hand's
velocity steps the desired EE acceleration, which the flexible inversion answers with a burst
of actuator velocity).

Units: times [s], positions [m], angles [rad] (``axis_deg`` [deg]), velocities [m/s, rad/s].
``description``, ``preset`` (default "table3"), ``start`` (default the middle pose), ``rest_s``
(default 1 s, or the whole run when it is shorter), ``[operator]`` (source default "script")
and ``[[hands]]`` (``id`` default its position from 1, ``radius_m`` default 0) are optional.

Everything is validated on load (:mod:`controller.offline.scenario_schema`): an unknown key, a
row of the wrong length, a value of the wrong type, a negative or decreasing time, a segment
with t1 <= t0, an input starting at or after ``duration_s``, ``rest_s`` longer than the run,
a preset that does not exist -- each is a :class:`~rigsim.errors.ConfigError` naming the file
and the dotted key (``operator.segments[1]``, ``hands[0].waypoints[2]``). Given the rig's
config, :func:`load_scenario` also checks that ``start`` lies inside the actuator ranges.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.offline.scenario_schema import check_against_rig, parse
from controller.wire.hand_path import Hand, hand_positions
from rigsim.config import ASSETS_DIR, RigConfig, read_named_toml

SCENARIO_DIR = ASSETS_DIR / "scenarios"

ABSENT_M = 1e3  # where a hand out of view stands [m]: beyond every zone (the 12 Hz distance filter clamps at 10 rho)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``file`` is where it came from (for messages), "" if built in code."""

    name: str
    description: str
    duration_s: float  # [s]
    preset: str
    start: np.ndarray  # (3,) actuator positions a [m], b [m], gamma [rad]
    rest_s: float  # [s]
    source: str  # gamepad | mouse | script
    segments: np.ndarray  # (k, 5) rows t0 [s], t1 [s], vx [m/s], vy [m/s], omega [rad/s]
    samples: np.ndarray  # (k, 4) rows t [s], vx [m/s], vy [m/s], omega [rad/s]
    ellipse: dict | None  # t0 [s], a_m [m], b_m [m], period_s [s], rounds [-], axis_deg [deg]
    hands: tuple[Hand, ...]
    file: str = ""

    def check_rig(self, cfg: RigConfig) -> None:
        """Raise a ConfigError naming the file and ``start`` if the start lies beyond the range
        the supervisor allows on rig ``cfg`` (or ``rest_s`` if it is shorter than a servo period)."""
        check_against_rig(self.start, self.rest_s, cfg, self.file or f"<scenario {self.name}>")

    def operator_velocity(self, t: float) -> np.ndarray:
        """The operator's EE velocity [m/s, m/s, rad/s] at time t."""
        v = np.zeros(3)
        for t0, t1, vx, vy, w in self.segments:
            if t0 <= t < t1:
                v += (vx, vy, w)
        if self.samples.size:
            i = int(np.searchsorted(self.samples[:, 0], t, side="right")) - 1
            if i >= 0:
                v += self.samples[i, 1:4]
        if self.ellipse is not None:
            e = self.ellipse
            tau = t - e["t0"]
            if 0.0 <= tau < e["rounds"] * e["period_s"]:
                om = 2 * np.pi / e["period_s"]
                # position (a (cos - 1), b sin): starts at rest position, velocity below
                vx, vy = -e["a_m"] * om * np.sin(om * tau), e["b_m"] * om * np.cos(om * tau)
                ca, sa = np.cos(np.radians(e["axis_deg"])), np.sin(np.radians(e["axis_deg"]))
                v += (ca * vx - sa * vy, sa * vx + ca * vy, 0.0)
        return v

    def operator_velocities(self, t: np.ndarray) -> np.ndarray:
        """:meth:`operator_velocity` at every time of ``t`` (N,): (N, 3), the same numbers."""
        t = np.asarray(t, dtype=float)
        v = np.zeros((t.size, 3))
        for t0, t1, vx, vy, w in self.segments:
            on = (t0 <= t) & (t < t1)
            v[on] += (vx, vy, w)
        if self.samples.size:
            i = np.searchsorted(self.samples[:, 0], t, side="right") - 1
            on = i >= 0
            v[on] += self.samples[i[on], 1:4]
        if self.ellipse is not None:
            e = self.ellipse
            tau = t - e["t0"]
            on = (0.0 <= tau) & (tau < e["rounds"] * e["period_s"])
            om = 2 * np.pi / e["period_s"]
            vx, vy = -e["a_m"] * om * np.sin(om * tau[on]), e["b_m"] * om * np.cos(om * tau[on])
            ca, sa = np.cos(np.radians(e["axis_deg"])), np.sin(np.radians(e["axis_deg"]))
            v[on, 0] += ca * vx - sa * vy
            v[on, 1] += sa * vx + ca * vy
            v[on, 2] += 0.0
        return v

    def hands_along(self, t: np.ndarray) -> np.ndarray:
        """:meth:`hands_at` at every time of ``t`` (N,): (N, m, 3), C-contiguous."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((t.size, len(self.hands), 3))
        for i, h in enumerate(self.hands):
            out[:, i, :2] = hand_positions(h.waypoints, h.profile, t)
            out[:, i, 2] = h.radius_m
            out[~h.in_view(t), i, :] = (ABSENT_M, ABSENT_M, 0.0)
        return out

    def hands_at(self, t: float) -> np.ndarray:
        """(m, 3) rows x, y, radius of every hand at time t."""
        if not self.hands:
            return np.zeros((0, 3))
        return np.array(
            [[*h.position(t), h.radius_m] if h.in_view(t) else [ABSENT_M, ABSENT_M, 0.0] for h in self.hands]
        )


def scenario_from_dict(data: dict, source: str = "<dict>", rig: RigConfig | None = None) -> Scenario:
    """A scenario from a parsed TOML table; errors name ``source`` and the key. With ``rig``,
    :meth:`Scenario.check_rig` too."""
    sc = Scenario(**parse(data, source))
    if rig is not None:
        sc.check_rig(rig)
    return sc


def load_scenario(name_or_path: str | Path, rig: RigConfig | None = None) -> Scenario:
    """A scenario by name (``assets/scenarios/NAME.toml``) or a path; with ``rig`` (the rig's
    config) its ``start`` is checked against the actuator ranges as well."""
    data, p = read_named_toml(name_or_path, SCENARIO_DIR, "scenario")
    return scenario_from_dict(data, p, rig)
