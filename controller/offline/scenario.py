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

A min-jerk hand (:mod:`controller.wire.hand_path`) is at rest at every waypoint with continuous
velocity and acceleration, so that the repulsion it causes has no kinks (a kink in a hand's
velocity steps the desired EE acceleration, which the flexible inversion answers with a burst
of actuator velocity).

Everything is validated on load with the key that is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.wire.hand_path import HAND_PROFILES, Hand, hand_positions
from rigsim.config import ASSETS_DIR, read_named_toml
from rigsim.errors import ConfigError

SCENARIO_DIR = ASSETS_DIR / "scenarios"


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    preset: str
    start: np.ndarray
    rest_s: float
    source: str
    segments: np.ndarray  # (k, 5)
    samples: np.ndarray  # (k, 4)
    ellipse: dict | None
    hands: tuple[Hand, ...]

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
        return out

    def hands_at(self, t: float) -> np.ndarray:
        """(m, 3) rows x, y, radius of every hand at time t."""
        if not self.hands:
            return np.zeros((0, 3))
        return np.array([[*h.position(t), h.radius_m] for h in self.hands])


def _array(value, cols: int, key: str, source: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if value else np.zeros((0, cols))
    if arr.ndim != 2 or arr.shape[1] != cols or not np.all(np.isfinite(arr)):
        raise ConfigError(key, f"expected rows of {cols} finite numbers, got {value!r}", source)
    return arr


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    def need(key: str, kind: type | tuple[type, ...]):
        if key not in data:
            raise ConfigError(key, "missing", source)
        v = data[key]
        if not isinstance(v, kind) or isinstance(v, bool):
            raise ConfigError(key, f"expected {kind}, got {v!r}", source)
        return v

    name = need("name", str)
    duration = float(need("duration_s", (int, float)))
    if not 0 < duration <= 3600:
        raise ConfigError("duration_s", f"must be in (0, 3600] s, got {duration!r}", source)
    start = np.asarray(data.get("start", [0.0, 0.0, 0.0]), dtype=float)
    if start.shape != (3,) or not np.all(np.isfinite(start)):
        raise ConfigError("start", f"expected 3 actuator positions, got {data.get('start')!r}", source)
    op = data.get("operator", {})
    src = op.get("source", "script")
    if src not in ("gamepad", "mouse", "script"):
        raise ConfigError("operator.source", f"must be gamepad, mouse or script, got {src!r}", source)
    segments = _array(op.get("segments", []), 5, "operator.segments", source)
    samples = _array(op.get("samples", []), 4, "operator.samples", source)
    if samples.size and np.any(np.diff(samples[:, 0]) < 0):
        raise ConfigError("operator.samples", "times must not decrease", source)
    ellipse = op.get("ellipse")
    if ellipse is not None:
        need_e = {"t0", "a_m", "b_m", "period_s", "rounds"}
        missing = need_e - set(ellipse)
        if missing:
            raise ConfigError(f"operator.ellipse.{sorted(missing)[0]}", "missing", source)
        ellipse = {"axis_deg": 0.0, **{k: float(v) for k, v in ellipse.items()}}
        if ellipse["period_s"] <= 0 or ellipse["rounds"] <= 0:
            raise ConfigError("operator.ellipse.period_s", "period and rounds must be positive", source)
    hands = []
    for i, h in enumerate(data.get("hands", [])):
        wp = _array(h.get("waypoints", []), 3, f"hands[{i}].waypoints", source)
        if wp.shape[0] == 0:
            raise ConfigError(f"hands[{i}].waypoints", "needs at least one waypoint", source)
        if np.any(np.diff(wp[:, 0]) < 0):
            raise ConfigError(f"hands[{i}].waypoints", "times must not decrease", source)
        radius = float(h.get("radius_m", 0.0))
        if not 0 <= radius < 1:
            raise ConfigError(f"hands[{i}].radius_m", f"must be in [0, 1) m, got {radius!r}", source)
        profile = h.get("profile", "linear")
        if profile not in HAND_PROFILES:
            raise ConfigError(f"hands[{i}].profile", f"must be one of {HAND_PROFILES}, got {profile!r}", source)
        hands.append(Hand(int(h.get("id", i + 1)), radius, wp, profile))
    rest = float(data.get("rest_s", 1.0))
    return Scenario(
        name,
        str(data.get("description", "")),
        duration,
        str(data.get("preset", "table3")),
        start,
        rest,
        src,
        segments,
        samples,
        ellipse,
        tuple(hands),
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``assets/scenarios/NAME.toml``) or a path."""
    data, p = read_named_toml(name_or_path, SCENARIO_DIR, "scenario")
    return scenario_from_dict(data, p)
