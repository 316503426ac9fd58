"""The stuck probe of issue 26 (item 5): a static hand beside link 3, and the operator drives in
each of six directions in turn; how much of each commanded path does the robot's EE move?

The scenario (:func:`probe_scenario`, lockstep, the default preset ``table3``): the robot rests at
``start`` (default the middle pose [0, 0, 0]); one static hand (radius 0) appears at
t = 0.5 s at ``distance_m`` from link 3's middle control point (arc position 0.238 m, the third
of five) along link 3's normal at the start pose (rigid kinematics,
:class:`controller.offline.reach.RigidLink3`), on the side ``away`` from the rail (the normal
with +y; at the middle pose 11 cm gives (1.0227, 0.4988) m, the issue's point) or the ``rail``'s
side (11 cm: (1.1659, 0.3318) m); gamepad segments of 2 s at 0.05 m/s or 0.25 rad/s in +x, -x,
+y, -y, +theta, -theta, the first from t = 4 s, 3 s apart (start to start); 22 s in all.
``assets/scenarios/stuck-probe-11cm.toml`` is the 11 cm ``away`` case as a file
(``flexteleop scenario stuck-probe-11cm``; a test keeps it equal to :func:`probe_scenario`).

The measure (:func:`measure`), per direction: the true EE's displacement along the commanded
direction (x, y [m] or theta [rad]) over the segment's window -- its start to the next
segment's start, 3 s: the 1.4 Hz gamepad filter's lag and the robot's settling fall inside --
over the commanded path (2 s x speed: 0.1 m or 0.5 rad): ``along``. Each end of the window is
the mean of the true EE over 0.8 s (before the start; before the window's end): about one
period of link 3's ringing under the rigid inversion (~1.25 Hz at the middle pose, ~1 cm; at
an instant it read +-4 % in a robot that did not move). Displacement rather than path length
because path length counts every motion that is not the operator's: measured, that ringing
gave 40-244 % "path" in directions where the EE moved at most 0.1 % along the command (11 cm,
rail side), and the avoidance's own push would count too. The path length of the true EE in
the window over the commanded path is kept beside it (``path``: xy length for the
translations, |theta| travel for the rotations) for comparison.

Without any hand (``side`` None) the same probe measures what the workspace itself allows from
the middle pose: measured, flexible +x 89 %, -x 83 %, +y 18 %, -y 59 %, +theta 2 %, -theta
25 % (rigid 89 / 88 / 19 / 59 / 1 / 32 %) in the scale mode: +y runs into the stretch limit of
c = a - b (a y displacement costs ~6x in slider a here) and +theta takes slider a to its lower
hard bound, so even a robot that ignores the hand meets item 5's goal in only 3 of 6 directions
(flexible). The closest mode passes the feasible part of those two: flexible 93 / 98 / 40 / 77 /
35 / 40 %, rigid 94 / 100 / 79 / 86 / 62 / 84 % (bench/results/stuck-probe-session14.json).
:func:`probe_table` keeps that baseline beside each run (``along_no_hand``).

"Away from the hand": of the four translations, the one whose unit vector has the largest
component along (middle control point - hand) at the start pose.

Item 5's goal (:meth:`ProbeResult.passes`): at least 4 of the 6 directions move >= 30 % of the
commanded path, and the direction away from the hand >= 50 %.

Frame and units: inertial frame (x along the rail, y into the workspace); positions [m], angles
[rad], times [s], speeds [m/s, rad/s]; fractions are plain ratios (1.0 = the whole path).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from controller.offline.lockstep import run_scenario
from controller.offline.reach import RigidLink3, active_bounds, stage_limits
from controller.offline.run_log import RunLog
from controller.offline.scenario import Scenario, scenario_from_dict
from rigsim.config import RigConfig

DIRECTIONS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("+x", (1.0, 0.0, 0.0)),
    ("-x", (-1.0, 0.0, 0.0)),
    ("+y", (0.0, 1.0, 0.0)),
    ("-y", (0.0, -1.0, 0.0)),
    ("+theta", (0.0, 0.0, 1.0)),
    ("-theta", (0.0, 0.0, -1.0)),
)
LINEAR_SPEED_M_PER_S = 0.05
ANGULAR_SPEED_RAD_PER_S = 0.25
FIRST_S, SEGMENT_S, SPACING_S = 4.0, 2.0, 3.0  # the first segment's start, each one's length, start to start
APPEAR_S = 0.5  # the hand comes into view [s]
DURATION_S = FIRST_S + SPACING_S * len(DIRECTIONS)  # the last window ends with the run
SIDES = ("away", "rail")
DISTANCES_M = (0.11, 0.15)
INVERSIONS = ("flexible", "rigid")
MOVED_FRACTION, MOVED_COUNT, AWAY_FRACTION = 0.30, 4, 0.50  # item 5's goal
END_MEAN_S = 0.8  # each end of a window: the mean over this long [s]


def middle_point_and_normal(cfg: RigConfig, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link 3's middle control point (2,) [m] at actuator positions ``start`` and the unit normal
    (2,) of link 3 there pointing away from the rail (+y side)."""
    kin = RigidLink3(cfg)
    pts = kin.points(np.asarray(start, dtype=float))
    mid = pts[len(kin.xs) // 2]
    along = (pts[0] - pts[-1]) / np.linalg.norm(pts[0] - pts[-1])
    normal = np.array([-along[1], along[0]])
    return mid, normal if normal[1] >= 0.0 else -normal


def hand_point(cfg: RigConfig, side: str, distance_m: float, start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Where the probe's hand stands (2,) [m]: ``distance_m`` from the middle control point along
    link 3's normal, on ``side`` "away" (from the rail) or "rail"."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    mid, normal = middle_point_and_normal(cfg, np.asarray(start, dtype=float))
    return mid + (1.0 if side == "away" else -1.0) * distance_m * normal


def segments() -> list[list[float]]:
    """The operator's segments [t0, t1, vx, vy, omega] [s, s, m/s, m/s, rad/s], one per direction."""
    out = []
    for i, (_, d) in enumerate(DIRECTIONS):
        t0 = FIRST_S + SPACING_S * i
        v = np.array(d) * np.array([LINEAR_SPEED_M_PER_S, LINEAR_SPEED_M_PER_S, ANGULAR_SPEED_RAD_PER_S])
        out.append([t0, t0 + SEGMENT_S, *v.tolist()])
    return out


def probe_scenario(cfg: RigConfig, side: str | None, distance_m: float = 0.0, start=(0.0, 0.0, 0.0)) -> Scenario:
    """The probe's scenario (module doc) for a hand on ``side`` at ``distance_m`` [m]; without
    a hand for ``side`` None."""
    hands = []
    name, what = "stuck-probe-no-hand", "no hand"
    if side is not None:
        p = hand_point(cfg, side, distance_m, start)
        hands = [{"id": 1, "radius_m": 0.0, "appear_s": APPEAR_S, "waypoints": [[0.0, float(p[0]), float(p[1])]]}]
        name, what = (
            f"stuck-probe-{side}-{round(100 * distance_m)}cm",
            f"a static hand {100 * distance_m:g} cm from link 3 ({side} side)",
        )
    return scenario_from_dict(
        {
            "name": name,
            "description": f"issue 26: {what}, six directions",
            "duration_s": DURATION_S,
            "start": [float(x) for x in start],
            "operator": {"source": "gamepad", "segments": segments()},
            "hands": hands,
        },
        rig=cfg,
    )


def away_direction(cfg: RigConfig, hand: np.ndarray, start=(0.0, 0.0, 0.0)) -> str:
    """The translation (+x, -x, +y, -y) most nearly along (middle control point - hand)."""
    mid, _ = middle_point_and_normal(cfg, np.asarray(start, dtype=float))
    away = mid - np.asarray(hand, dtype=float)
    names = [n for n, d in DIRECTIONS if d[2] == 0.0]
    return max(names, key=lambda n: float(np.dot(dict(DIRECTIONS)[n][:2], away)))


def _window(t: np.ndarray, i: int) -> tuple[int, int]:
    """Period indices of direction i's window: the period ending at its start, at the next's start."""
    dt = float(t[1] - t[0])
    t0 = FIRST_S + SPACING_S * i
    k0 = int(round(t0 / dt)) - 1
    k1 = min(int(round((t0 + SPACING_S) / dt)) - 1, t.size - 1)
    return k0, k1


def measure(run: RunLog) -> tuple[dict[str, float], dict[str, float]]:
    """(along, path): per direction the fractions of the commanded path (module doc) from the
    true EE of a probe run."""
    along, path = {}, {}
    ee = run.ee_true
    box = int(round(END_MEAN_S / float(run.t[1] - run.t[0])))
    for i, (name, d) in enumerate(DIRECTIONS):
        k0, k1 = _window(run.t, i)
        ax = int(np.argmax(np.abs(d)))
        commanded = SEGMENT_S * (ANGULAR_SPEED_RAD_PER_S if ax == 2 else LINEAR_SPEED_M_PER_S)
        moved = np.mean(ee[k1 - box + 1 : k1 + 1, ax]) - np.mean(ee[k0 - box + 1 : k0 + 1, ax])
        along[name] = float(d[ax] * moved / commanded)
        seg = ee[k0 : k1 + 1]
        if ax == 2:
            length = float(np.sum(np.abs(np.diff(seg[:, 2]))))
        else:
            length = float(np.sum(np.linalg.norm(np.diff(seg[:, :2], axis=0), axis=1)))
        path[name] = length / commanded
    return along, path


@dataclass
class ProbeResult:
    """One probe run: the fractions per direction and what held the robot."""

    side: str | None  # None: no hand
    distance_m: float
    inversion: str
    hand_m: list[float] | None  # (x, y) [m]
    away: str | None  # the direction away from the hand
    along: dict[str, float]  # per direction: displacement along the command / commanded path
    path: dict[str, float]  # per direction: true EE path length / commanded path
    estop: dict | None
    limit_checker: dict | None
    rig_refused: dict | None
    status: dict[str, float]  # the controller's status codes, fractions of the run
    # per direction, 1.5 s into its segment: measured actuators [m, m, rad], eq. 1's factors, and
    # the hard bounds the actuators are at ("a-", "b+", "gamma+"; "c": the stretch limit)
    held: dict[str, dict[str, Any]] = field(default_factory=dict)
    along_no_hand: dict[str, float] = field(default_factory=dict)  # the same probe without a hand

    def moved(self, fraction: float = MOVED_FRACTION) -> list[str]:
        """The directions whose EE moved at least ``fraction`` of the commanded path (``along``)."""
        return [n for n, f in self.along.items() if f >= fraction]

    def passes(self) -> bool:
        """Item 5's goal: >= 4 of the 6 directions at >= 30 %, the away direction at >= 50 %."""
        away_ok = self.away is None or self.along[self.away] >= AWAY_FRACTION
        return len(self.moved()) >= MOVED_COUNT and away_ok

    def summary(self) -> str:
        """One line: the inversion, the hand and the per-direction percentages."""
        cells = "  ".join(f"{n} {100 * f:5.1f}" for n, f in self.along.items())
        where = "no hand" if self.side is None else f"{self.side:4s} {100 * self.distance_m:4.0f} cm"
        return f"{self.inversion:8s} {where}  {cells}  (away {self.away}; {len(self.moved())}/6 >= 30 %)"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_probe(
    cfg: RigConfig,
    side: str | None,
    distance_m: float = 0.0,
    inversion: str = "flexible",
    seed: int = 1,
    start=(0.0, 0.0, 0.0),
    along_no_hand: dict[str, float] | None = None,
    *,
    feasibility_mode: str = "closest",
    braking: bool = True,
) -> ProbeResult:
    """Run the probe (module doc) in lockstep and measure it; ``side`` None: without a hand.
    ``along_no_hand``: the no-hand run's fractions, kept in the result for comparison;
    ``feasibility_mode``: the feasibility stage's step 1 ("scale" or "closest"); ``braking``
    False: without eq. 1's braking factors (a measurement, not an operating mode)."""
    sc = probe_scenario(cfg, side, distance_m, start)
    run, m = run_scenario(sc, cfg, inversion=inversion, seed=seed, braking=braking, feasibility_mode=feasibility_mode)
    along, path = measure(run)
    hand = sc.hands[0].waypoints[0, 1:] if sc.hands else None
    lim = stage_limits(cfg, inversion)
    dt = float(run.t[1] - run.t[0])
    held: dict[str, dict[str, Any]] = {}
    for i, (name, _) in enumerate(DIRECTIONS):
        k = _window(run.t, i)[0] + int(round(0.75 * SEGMENT_S / dt))
        q = run.q_a_meas[k, :3]
        sides, c_at = active_bounds(q, lim)
        at = [f"{nm}{'+' if sd > 0 else '-'}" for nm, sd in zip(("a", "b", "gamma"), sides, strict=True) if sd != 0.0]
        held[name] = {
            "q_a": [round(float(x), 5) for x in q],
            "eq1_factors": [round(float(x), 4) for x in run.braking[k]],
            "at_bounds": at + (["c"] if c_at else []),
        }
    return ProbeResult(
        side,
        distance_m,
        inversion,
        None if hand is None else [float(hand[0]), float(hand[1])],
        None if hand is None else away_direction(cfg, hand, start),
        along,
        path,
        m["estop"],
        m["limit_checker"],
        m["rig_refused"],
        m["status"],
        held,
        dict(along_no_hand or {}),
    )


def probe_table(
    cfg: RigConfig,
    sides=SIDES,
    distances=DISTANCES_M,
    inversions=INVERSIONS,
    *,
    feasibility_mode: str = "closest",
    braking: bool = True,
) -> list[ProbeResult]:
    """Per inversion the no-hand probe, then every combination of ``sides`` x ``distances`` [m]
    (each with the no-hand fractions beside it); ``feasibility_mode``, ``braking``: as
    :func:`run_probe`, for every run."""
    out = []
    kw: dict[str, Any] = {"feasibility_mode": feasibility_mode, "braking": braking}
    for inv in inversions:
        base = run_probe(cfg, None, inversion=inv, **kw)
        out.append(base)
        out += [run_probe(cfg, s, d, inv, along_no_hand=base.along, **kw) for s in sides for d in distances]
    return out
