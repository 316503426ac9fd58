"""Validation of scenario files (:mod:`controller.offline.scenario`): every mistake is a
:class:`~rigsim.errors.ConfigError` naming the file and the dotted key (``operator.segmnets``,
``hands[1].waypoints[2]``) and saying what was expected, with numbers printed as plain numbers.

Times are in s, positions in m, angles in rad (``axis_deg`` in degrees), velocities in m/s and
rad/s, as in the scenario format.
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
from pathlib import Path
from typing import Any

import numpy as np

from controller.wire.hand_path import HAND_PROFILES, Hand
from rigsim.config import ASSETS_DIR, RigConfig
from rigsim.errors import ConfigError

PRESETS_DIR = ASSETS_DIR / "presets"
MAX_DURATION_S = 3600.0
DEFAULT_REST_S = 1.0  # or the whole run when it is shorter
SOURCES = ("gamepad", "mouse", "script")
ROOT_KEYS = ("name", "description", "duration_s", "preset", "start", "rest_s", "operator", "hands")
OPERATOR_KEYS = ("source", "segments", "samples", "ellipse")
ELLIPSE_KEYS = ("t0", "a_m", "b_m", "period_s", "rounds", "axis_deg")
HAND_KEYS = ("id", "radius_m", "waypoints", "profile", "appear_s", "leave_s")
# the columns of each kind of row, with their units
SEGMENT_ROW = (("t0", "s"), ("t1", "s"), ("vx", "m/s"), ("vy", "m/s"), ("omega", "rad/s"))
SAMPLE_ROW = (("t", "s"), ("vx", "m/s"), ("vy", "m/s"), ("omega", "rad/s"))
WAYPOINT_ROW = (("t", "s"), ("x", "m"), ("y", "m"))
START_ROW = (("a", "m"), ("b", "m"), ("gamma", "rad"))


def num(x: float | numbers.Real) -> str:
    """A number as plain text: ``0.1``, ``3``, ``1e-07``, ``inf`` (never ``np.float64(...)``)."""
    if isinstance(x, numbers.Integral) and not isinstance(x, bool):
        return str(int(x))
    return repr(float(x))


def show(value: Any, limit: int = 100) -> str:
    """A value as TOML-like text for messages, numbers plain, cut to about ``limit`` characters."""
    text = _show(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _show(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, numbers.Real):
        return num(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, np.ndarray):
        return _show(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_show(x)}" for k, x in v.items()) + "}"
    return repr(v)


def _got(v: Any) -> str:
    """'got ...' with the kind of value where its text alone does not say it."""
    if isinstance(v, dict):
        return f"got a table {show(v)}"
    if isinstance(v, str):
        return f"got a string {show(v)}"
    if isinstance(v, (bool, np.bool_)):
        return f"got a boolean {show(v)}"
    return f"got {show(v)}"


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


class Checker:
    """The checks of one file (``source``, used in every message)."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> ConfigError:
        return ConfigError(key, reason, self.source)

    def table(self, value: Any, key: str, allowed: tuple[str, ...], what: str) -> dict:
        """``value`` as a table whose keys are all ``allowed``; ``what`` names it (``[operator]``)."""
        if not isinstance(value, dict):
            raise self.fail(key or "<root>", f"expected a table {what}, {_got(value)}")
        where = f"in {what}" if key else "at the top level"
        for extra in sorted(set(value) - set(allowed), key=str):
            near = difflib.get_close_matches(str(extra), allowed, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            dotted = f"{key}.{extra}" if key else str(extra)
            raise self.fail(dotted, f"unknown key ({hint}allowed {where}: {', '.join(allowed)})")
        return value

    def number(self, value: Any, key: str, unit: str, lo: float = -math.inf, hi: float = math.inf,
               *, lo_open: bool = False, hi_open: bool = False) -> float:  # fmt: skip
        """A finite number [unit] in the range lo..hi (each end closed unless told open)."""
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        bounded = math.isfinite(lo) or math.isfinite(hi)
        span = f" in {left}{num(lo)}, {num(hi)}{right}" if bounded else ""
        expected = f"a finite number{span} [{unit}]" if unit else f"a finite number{span}"
        if not _is_number(value) or not math.isfinite(float(value)):
            raise self.fail(key, f"expected {expected}, {_got(value)}")
        x = float(value)
        if x < lo or x > hi or (lo_open and x == lo) or (hi_open and x == hi):
            raise self.fail(key, f"{num(x)} is out of range: expected {expected}")
        return x

    def integer(self, value: Any, key: str) -> int:
        if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
            raise self.fail(key, f"expected an integer, {_got(value)}")
        return int(value)

    def string(self, value: Any, key: str, choices: tuple[str, ...] = (), *, empty: bool = False) -> str:
        if not isinstance(value, str) or (not value and not empty):
            raise self.fail(key, f"expected a {'' if empty else 'non-empty '}string, {_got(value)}")
        if choices and value not in choices:
            raise self.fail(key, f"must be one of {', '.join(choices)}, got {show(value)}")
        return value

    def row(self, value: Any, key: str, columns: tuple[tuple[str, str], ...]) -> list[float]:
        """One array row: exactly len(columns) finite numbers."""
        names = ", ".join(c for c, _ in columns)
        units = ", ".join(u for _, u in columns)
        shape = f"a row [{names}] of {len(columns)} finite numbers [{units}]"
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)) or len(value) != len(columns):
            n = f" ({len(value)} numbers)" if isinstance(value, (list, tuple)) else ""
            raise self.fail(key, f"expected {shape}, {_got(value)}{n}")
        for j, (x, (name, unit)) in enumerate(zip(value, columns, strict=True)):
            if not _is_number(x) or not math.isfinite(float(x)):
                what = f"{name} [{unit}] (element {j}) must be a finite number"
                raise self.fail(key, f"{what}, {_got(x)}; expected {shape}")
        return [float(x) for x in value]

    def rows(self, value: Any, key: str, columns: tuple[tuple[str, str], ...]) -> np.ndarray:
        """A list of rows (:meth:`row`) as a (k, len(columns)) array; row i is named ``key[i]``."""
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            names = ", ".join(c for c, _ in columns)
            raise self.fail(key, f"expected a list of rows [{names}], {_got(value)}")
        out = [self.row(r, f"{key}[{i}]", columns) for i, r in enumerate(value)]
        return np.array(out, dtype=float).reshape(len(out), len(columns))

    def times_not_decreasing(self, t: np.ndarray, key: str) -> None:
        for i in range(1, t.size):
            if t[i] < t[i - 1]:
                why = f"time {num(t[i])} s is before the previous row's {num(t[i - 1])} s"
                raise self.fail(f"{key}[{i}]", f"{why} (times must not decrease)")


def parse(data: Any, source: str) -> dict[str, Any]:
    """The fields of a :class:`~controller.offline.scenario.Scenario` from a parsed TOML table."""
    ck = Checker(source)
    data = ck.table(data, "", ROOT_KEYS, "(the scenario file)")
    for key in ("name", "duration_s"):
        if key not in data:
            raise ck.fail(key, "missing")
    name = ck.string(data["name"], "name")
    description = ck.string(data.get("description", ""), "description", empty=True)
    duration = ck.number(data["duration_s"], "duration_s", "s", 0.0, MAX_DURATION_S, lo_open=True)
    preset = ck.string(data.get("preset", "table3"), "preset")
    if not Path(preset).suffix and not (PRESETS_DIR / f"{preset}.toml").exists():  # as read_named_toml
        known = ", ".join(sorted(p.stem for p in PRESETS_DIR.glob("*.toml")))
        raise ck.fail("preset", f"no preset {show(preset)} in assets/presets (known: {known})")
    start = np.array(ck.row(data.get("start", [0.0, 0.0, 0.0]), "start", START_ROW))
    rest = ck.number(data.get("rest_s", min(DEFAULT_REST_S, duration)), "rest_s", "s", 0.0, math.inf, lo_open=True)
    if rest > duration:
        raise ck.fail("rest_s", f"{num(rest)} s is longer than the run (duration_s = {num(duration)} s)")

    op = ck.table(data.get("operator", {}), "operator", OPERATOR_KEYS, "[operator]")
    src = ck.string(op.get("source", "script"), "operator.source", SOURCES)
    segments = ck.rows(op.get("segments", []), "operator.segments", SEGMENT_ROW)
    for i, (t0, t1, *_) in enumerate(segments):
        key = f"operator.segments[{i}]"
        if t0 < 0:
            raise ck.fail(key, f"t0 = {num(t0)} s is negative")
        if t1 <= t0:
            raise ck.fail(key, f"t1 = {num(t1)} s must be after t0 = {num(t0)} s")
        if t0 >= duration:
            raise ck.fail(key, f"t0 = {num(t0)} s is not before the end of the run (duration_s = {num(duration)} s)")
    samples = ck.rows(op.get("samples", []), "operator.samples", SAMPLE_ROW)
    for i, t in enumerate(samples[:, 0]):
        if not 0 <= t < duration:
            raise ck.fail(f"operator.samples[{i}]", f"t = {num(t)} s must lie in [0, duration_s = {num(duration)}) s")
    ck.times_not_decreasing(samples[:, 0], "operator.samples")
    ellipse = None
    if "ellipse" in op:
        e = ck.table(op["ellipse"], "operator.ellipse", ELLIPSE_KEYS, "operator.ellipse")
        for k in ELLIPSE_KEYS[:-1]:
            if k not in e:
                raise ck.fail(f"operator.ellipse.{k}", f"missing (needs {', '.join(ELLIPSE_KEYS[:-1])})")
        key = "operator.ellipse."
        ellipse = {
            "t0": ck.number(e["t0"], key + "t0", "s", 0.0, duration, hi_open=True),
            "a_m": ck.number(e["a_m"], key + "a_m", "m", 0.0),
            "b_m": ck.number(e["b_m"], key + "b_m", "m", 0.0),
            "period_s": ck.number(e["period_s"], key + "period_s", "s", 0.0, lo_open=True),
            "rounds": ck.number(e["rounds"], key + "rounds", "", 0.0, lo_open=True),
            "axis_deg": ck.number(e.get("axis_deg", 0.0), key + "axis_deg", "deg"),
        }

    hands_raw = data.get("hands", [])
    if not isinstance(hands_raw, (list, tuple)):
        raise ck.fail("hands", f"expected a list of tables ([[hands]]), {_got(hands_raw)}")
    hands: list[Hand] = []
    ids: dict[int, int] = {}
    for i, raw in enumerate(hands_raw):
        key = f"hands[{i}]"
        h = ck.table(raw, key, HAND_KEYS, "[[hands]]")
        hand_id = ck.integer(h.get("id", i + 1), key + ".id")
        if hand_id in ids:
            raise ck.fail(key + ".id", f"{hand_id} is already the id of hands[{ids[hand_id]}]")
        ids[hand_id] = i
        if "waypoints" not in h:
            raise ck.fail(key + ".waypoints", "missing (rows [t, x, y] [s, m, m])")
        wp = ck.rows(h["waypoints"], key + ".waypoints", WAYPOINT_ROW)
        if wp.shape[0] == 0:
            raise ck.fail(key + ".waypoints", "needs at least one waypoint [t, x, y] [s, m, m]")
        for j, t in enumerate(wp[:, 0]):
            if t < 0:
                raise ck.fail(f"{key}.waypoints[{j}]", f"t = {num(t)} s is negative")
        ck.times_not_decreasing(wp[:, 0], key + ".waypoints")
        radius = ck.number(h.get("radius_m", 0.0), key + ".radius_m", "m", 0.0, 1.0, hi_open=True)
        profile = ck.string(h.get("profile", "linear"), key + ".profile", HAND_PROFILES)
        appear = ck.number(h.get("appear_s", 0.0), key + ".appear_s", "s", 0.0, 3600.0)
        leave = h.get("leave_s")
        if leave is not None:
            leave = ck.number(leave, key + ".leave_s", "s", 0.0, 3600.0)
            if leave <= appear:
                raise ck.fail(key + ".leave_s", f"{num(leave)} s must be later than appear_s = {num(appear)} s")
        hands.append(Hand(hand_id, radius, wp, profile, appear, math.inf if leave is None else leave))
    return {
        "name": name,
        "description": description,
        "duration_s": duration,
        "preset": preset,
        "start": start,
        "rest_s": rest,
        "source": src,
        "segments": segments,
        "samples": samples,
        "ellipse": ellipse,
        "hands": tuple(hands),
        "file": source,
    }


def check_against_rig(start: np.ndarray, rest_s: float, cfg: RigConfig, source: str) -> None:
    """``start`` [m, m, rad] inside the range the supervisor allows (each actuator's range x
    (1 - limits.range_margin): beyond it the run would trip in its first period) and ``rest_s``
    [s] at least one servo period of rig ``cfg``."""
    margin = cfg.limits.range_margin
    for j, ((name, unit), full) in enumerate(zip(START_ROW, cfg.actuators.ranges, strict=True)):
        allowed = full * (1.0 - margin)
        if not abs(float(start[j])) <= allowed:
            raise ConfigError(
                "start",
                f"{name} = {num(start[j])} {unit} is beyond the rig's range +-{allowed:.6g} {unit}"
                f" (range +-{num(full)} {unit} x (1 - range_margin {num(margin)}))",
                source,
            )
    period = cfg.servo_period_s
    if rest_s < period:
        raise ConfigError("rest_s", f"{num(rest_s)} s is shorter than one servo period ({num(period)} s)", source)
