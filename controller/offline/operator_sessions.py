"""Random operator sessions with wandering hands (issue 26, item 4): a seeded generator, a runner
that measures each session, and the figures per inversion.

**The generator** (:func:`generate_session`; session ``index`` of ``seed`` draws from
``numpy.random.default_rng([seed, index])``, so any subset is the same sessions as the whole set):

* 30 s in lockstep, preset ``table3``, from a start pose drawn as the weaves draw theirs
  (:mod:`controller.benchmarks.weaves`: a, b in +-8 cm, gamma in +-0.5 rad);
* the operator: a gamepad (the pipeline's 1.4 Hz filter smooths it as on the rig) whose stick
  is a chain of events from 0.5 s to 29 s, each a constant deflection (the scenario's
  ``samples``, held), the xy deflection at most 1 (the console clips its magnitude to v_max =
  0.1 m/s) and omega at most 1 (0.5 rad/s), :func:`reach.full_stick`:

  - ``burst``: 60-100 % of full stick in a random direction (1, 2 or 3 axes), 0.2-1.2 s;
  - ``steady``: 15-60 %, 1-4 s;
  - ``release``: stick at zero, 0.2-2 s;
  - ``reversal``: 50-100 % of the previous deflection, reversed, 0.3-1.5 s, directly after it;
  - ``push``: 60-100 % along the EE direction that moves one actuator alone towards one of its
    range ends at the start pose (a column of J_ef, rigid), 3-6 s: long enough to reach that
    end from the start. The runner counts the pushes that did (:func:`push_reached`): measured,
    36 (flexible) and 44 (rigid) of the 117 in the 50 sessions of seed 0; most of the others
    began with the robot already held at another end (eq. 1's factor there is 0.03-0.07);

  after a non-zero event: burst 25 %, steady 15 %, release 30 %, reversal 20 %, push 10 %; at
  the start and after a release: burst 40 %, steady 35 %, push 25 %. A chain without each of
  burst, release, reversal and push is drawn again (from the same generator: deterministic);
* 0-3 hands (uniform), radius 0, each: enters the camera's view at a point of its edge --
  the rectangle of link 3's control points at the start pose grown by 0.55 m (beyond the
  0.35 m zone of table3), its lower edge at y >= 0.02 m, entries on the left, right and upper
  edges (not through the rail) -- wanders through 1-3 points near the robot (each a point of
  link 3 at the start pose, uniform along it, moved by 0-0.20 m in a random direction, y >=
  0.05 m), and leaves through a point of the edge, along a cubic spline through those points
  (parametrised by chord length); its speed is drawn at each of those points in 0.05-0.2 m/s
  and varies linearly with arc length between them, so it stays within 0.05-0.2 m/s all the
  time it is in view; given as waypoints every 0.01 s (linear between them), in view from the
  entry (``appear_s``, drawn so that the hand has left before 29.5 s) to the exit (``leave_s``).

**The runner** (:func:`run_session`): the session with avoidance, and with hands once more
without it (the baseline of the collision periods). Per run: e-stops, limit-checker trips,
refused setpoints (:func:`controller.offline.lockstep.run_scenario`'s events), collisions
(:func:`collisions`), stuck time (:func:`stuck_intervals`, with avoidance) and the classes of
the collisions that remain with avoidance (:func:`classify_collision`); :func:`aggregate` sums
the sessions of one inversion.

**Collisions**: a collision period is a servo period (1 ms) in which the rig's true link 3 is
within the collision radius (``control_points.collision_radius_m``, 0.05 m) of a hand (the run
log's ``d_true``); an episode is a run of them, gaps shorter than 50 ms merged.

**Stuck time** (issue 26: operator commanding, a direction exists that the limits allow, EE
speed below 10 % of the command for more than 1 s), evaluated every 10 ms on a trailing 1 s
window. With velocities weighted by the full stick (W = diag(1 / full stick): a full-stick x, y
or omega is 1), at time t: U = the operator's commanded EE displacement over the window, W
times the integral of the stick after the 1.4 Hz gamepad filter (the pipeline's, the same
filter), E = W times the true EE's displacement over the window, the EE taken without link 3's
ringing (:func:`reach.without_ringing`: measured, under the rigid inversion the true EE rings
at ~1.25 Hz with ~1 cm rms in these sessions, which at an instant reads as up to 2.6 cm of
motion in 1 s of a robot held at 20-30 % of the command). Stuck at t if

1. the operator commands: |U| >= 0.1 (an average of 10 % of full stick over the window);
2. a direction exists that the limits allow: the EE velocity closest to the mean command U/T
   (W-weighted) that pushes no actuator further into a hard bound it is at (within 2 mm, or
   0.01 rad) nor c = a - b beyond the stretch limit (:func:`reach.closest_allowed`, at the
   measured actuators at t) keeps at least 10 % of the command (W-norm): else the limits alone
   forbid following, and that is not stuck;
3. the EE is slow: |E| < 0.1 |U| (its mean speed below 10 % of the command's, any direction:
   an avoidance that moves the robot sideways does not count as stuck).

The stuck intervals are the union of the windows [t - 1 s, t] of every stuck t; the stuck time
is their length. Eq. 1's braking factor is not a limit here: near a range end it slows every
command, also the one away from it, and that counts as stuck.

**Collision classes** (:func:`classify_collision`, at the episode's first period, on the rigid
kinematics at the measured actuators): the critical pair is the hand and control point of
least distance; n the unit vector from the hand to that point; the hand's approach speed v_h =
(hand velocity over the last 0.1 s) . n [m/s]; tau the time [s] the hand had been within the
zone radius rho of link 3's control points, without a break, before the onset. The robot's
best escape (:func:`reach.escape_speed`) is the largest speed of that point along n within the
feasibility stage's actuator speed limits, and no more than the acceleration limits reach from
rest in tau (actuator limits; for the flexible inversion also the EE limits): ``v_free`` with
every actuator free, ``v_bound`` with the actuators beyond eq. 1's h (its factor < 1/2) or at
a hard bound held from moving outwards, and c = a - b within 1 cm of the stretch limit held
from rising. The class:

* ``faster``: v_h > v_free -- the hand approaches faster than the robot's best escape;
* ``pinned``: v_free >= v_h > v_bound -- it could escape, but only through a bound: pinned
  between the hand and that bound;
* ``other``: v_h <= v_bound -- an escape within the limits existed and the controller did not take it.

Frame and units: the inertial frame (x along the rail, y into the workspace); positions [m],
angles [rad], times [s], velocities [m/s, m/s, rad/s]; a period is 1 ms.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import lfilter, ss2tf

from controller.control.avoidance import load_preset
from controller.control.filters import LowPass2
from controller.control.pipeline import FilterParams
from controller.offline.lockstep import run_scenario
from controller.offline.reach import (
    RigidLink3,
    StageLimits,
    active_bounds,
    closest_allowed,
    escape_speed,
    full_stick,
    stage_limits,
    without_ringing,
)
from controller.offline.run_log import RunLog
from controller.offline.scenario import ABSENT_M, Scenario, scenario_from_dict
from rigsim.config import RigConfig

SESSION_S = 30.0
STICK_FROM_S, STICK_TO_S = 0.5, 29.0
PRESET = "table3"
START_RANGE = np.array([0.08, 0.08, 0.5])  # [m, m, rad], as the weaves
# kind -> (magnitude range [share of full stick], duration range [s])
EVENTS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "burst": ((0.6, 1.0), (0.2, 1.2)),
    "steady": ((0.15, 0.6), (1.0, 4.0)),
    "release": ((0.0, 0.0), (0.2, 2.0)),
    "reversal": ((0.5, 1.0), (0.3, 1.5)),
    "push": ((0.6, 1.0), (3.0, 6.0)),
}
AFTER_MOTION = {"burst": 0.25, "steady": 0.15, "release": 0.30, "reversal": 0.20, "push": 0.10}
AFTER_REST = {"burst": 0.40, "steady": 0.35, "push": 0.25}
REQUIRED = ("burst", "release", "reversal", "push")
HAND_SPEED_M_PER_S = (0.05, 0.2)
VIEW_MARGIN_M = 0.55
VIEW_Y_MIN_M = 0.02
VISIT_OFFSET_M = 0.20
VISIT_Y_MIN_M = 0.05
HAND_STEP_S = 0.01  # the waypoints' spacing [s] (at 0.05 s a hairpin at a visited point read 0.03 m/s)
HAND_LEAVES_BY_S = 29.5
ENTRY_EDGES = ("left", "right", "top")
# the measurements
COLLISION_GAP_S = 0.05
STUCK_WINDOW_S = 1.0
STUCK_STEP_S = 0.01
COMMAND_MIN = 0.1  # |U| in full-stick seconds
SLOW_SHARE = 0.1
ALLOWED_SHARE = 0.1
HAND_VELOCITY_S = 0.1


@dataclass(frozen=True)
class StickEvent:
    """One constant stick deflection on [t0, t1) [s]: ``v`` the EE velocity [m/s, m/s, rad/s];
    for a push the actuator it drives (0 a, 1 b, 2 gamma) and the range end (+1 / -1)."""

    kind: str
    t0: float
    t1: float
    v: tuple[float, float, float]
    actuator: int = -1
    side: int = 0


@dataclass(frozen=True)
class HandPlan:
    """One wandering hand: where it enters and leaves (on the view's edge), the points it visits,
    its speed at each of those points [m/s], and its waypoints (k, 3) t [s], x [m], y [m]."""

    entry: tuple[float, float]
    entry_edge: str
    visits: tuple[tuple[float, float], ...]
    exit: tuple[float, float]
    exit_edge: str
    speeds: tuple[float, ...]  # at entry, each visit, exit
    appear_s: float
    leave_s: float
    waypoints: np.ndarray


@dataclass(frozen=True)
class Session:
    """A generated session and the scenario that runs it."""

    seed: int
    index: int
    start: tuple[float, float, float]
    events: tuple[StickEvent, ...]
    hands: tuple[HandPlan, ...]
    view: tuple[float, float, float, float]  # x_lo, x_hi, y_lo, y_hi [m]
    scenario: Scenario = field(repr=False)


def _stick_direction(rng: np.random.Generator, magnitude: float, full: np.ndarray) -> np.ndarray:
    """A random deflection on 1, 2 or 3 axes: xy magnitude or |omega| (the larger) = ``magnitude``."""
    k = int(rng.choice([1, 2, 3], p=[0.5, 0.3, 0.2]))
    axes = rng.choice(3, size=k, replace=False)
    s = np.zeros(3)
    s[axes] = rng.normal(size=k)
    return _scaled(s, magnitude) * full


def _scaled(s: np.ndarray, magnitude: float) -> np.ndarray:
    """Deflection ``s`` scaled so that max(|(sx, sy)|, |s_omega|) = magnitude."""
    big = max(math.hypot(s[0], s[1]), abs(s[2]))
    return s * (magnitude / big) if big > 0 else s


def _draw_events(rng: np.random.Generator, J: np.ndarray, full: np.ndarray) -> list[StickEvent]:
    """The stick's chain of events (module doc), drawn until it holds every REQUIRED kind."""
    while True:
        events: list[StickEvent] = []
        t, last = STICK_FROM_S, np.zeros(3)
        moving = False
        while t < STICK_TO_S:
            table = AFTER_MOTION if moving else AFTER_REST
            kinds = list(table)
            kind = str(rng.choice(kinds, p=[table[k] for k in kinds]))
            (m_lo, m_hi), (d_lo, d_hi) = EVENTS[kind]
            mag, dur = rng.uniform(m_lo, m_hi), rng.uniform(d_lo, d_hi)
            actuator, side = -1, 0
            if kind == "release":
                v = np.zeros(3)
            elif kind == "reversal":
                v = -mag * last
            elif kind == "push":
                actuator, side = int(rng.integers(3)), int(rng.choice([-1, 1]))
                v = _scaled(side * J[:, actuator] / full, mag) * full
            else:
                v = _stick_direction(rng, mag, full)
            t1 = min(t + dur, STICK_TO_S)
            events.append(
                StickEvent(kind, float(t), float(t1), (float(v[0]), float(v[1]), float(v[2])), actuator, side)
            )
            moving = kind != "release"
            if moving:
                last = v
            t = t1
        if all(any(e.kind == k for e in events) for k in REQUIRED):
            return events


def _view(kin: RigidLink3, start: np.ndarray) -> tuple[float, float, float, float]:
    pts = kin.points(start)
    lo, hi = pts.min(axis=0) - VIEW_MARGIN_M, pts.max(axis=0) + VIEW_MARGIN_M
    return float(lo[0]), float(hi[0]), max(float(lo[1]), VIEW_Y_MIN_M), float(hi[1])


def _edge_point(rng: np.random.Generator, view: tuple[float, float, float, float]) -> tuple[np.ndarray, str]:
    x_lo, x_hi, y_lo, y_hi = view
    edge = str(rng.choice(ENTRY_EDGES))
    if edge == "left":
        return np.array([x_lo, rng.uniform(y_lo + 0.05, y_hi)]), edge
    if edge == "right":
        return np.array([x_hi, rng.uniform(y_lo + 0.05, y_hi)]), edge
    return np.array([rng.uniform(x_lo, x_hi), y_hi]), edge


def _hand_path(key: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Waypoints (k, 3) [s from the entry, m, m] along a chord-length cubic spline through the
    ``key`` points (n, 2) with the speed [m/s] linear in arc length between their ``speeds``."""
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(key, axis=0), axis=1))])
    spline = CubicSpline(chord, key, bc_type="natural")
    u = np.linspace(0.0, chord[-1], max(200, int(chord[-1] / 1e-3)))
    pts = spline(u)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    s_key = np.interp(chord, u, arc)  # the key points' arc positions
    v = np.interp(arc, s_key, speeds)
    t = np.concatenate([[0.0], np.cumsum(np.diff(arc) * 0.5 * (1.0 / v[1:] + 1.0 / v[:-1]))])
    tw = np.arange(0.0, t[-1], HAND_STEP_S)
    if t[-1] - tw[-1] < 0.2 * HAND_STEP_S:
        tw[-1] = t[-1]  # no last leg much shorter than the others
    else:
        tw = np.append(tw, t[-1])
    return np.column_stack([tw, np.interp(tw, t, pts[:, 0]), np.interp(tw, t, pts[:, 1])])


def _draw_hand(rng: np.random.Generator, kin: RigidLink3, start: np.ndarray,
               view: tuple[float, float, float, float]) -> HandPlan:  # fmt: skip
    """One wandering hand (module doc), drawn again until it has left by HAND_LEAVES_BY_S."""
    while True:
        entry, entry_edge = _edge_point(rng, view)
        visits = []
        for _ in range(int(rng.integers(1, 4))):
            on_link = kin.points(start, np.array([rng.uniform(0.0, kin.l3)]))[0]
            ang, r = rng.uniform(0.0, 2 * np.pi), rng.uniform(0.0, VISIT_OFFSET_M)
            p = on_link + r * np.array([np.cos(ang), np.sin(ang)])
            visits.append(np.array([p[0], max(p[1], VISIT_Y_MIN_M)]))
        exit_, exit_edge = _edge_point(rng, view)
        key = np.vstack([entry, *visits, exit_])
        if np.min(np.linalg.norm(np.diff(key, axis=0), axis=1)) < 0.02:
            continue  # two key points (nearly) together: the chord parameter needs distinct points
        speeds = np.asarray(rng.uniform(HAND_SPEED_M_PER_S[0], HAND_SPEED_M_PER_S[1], size=key.shape[0]))
        wp = _hand_path(key, speeds)
        span = float(wp[-1, 0])
        if span > HAND_LEAVES_BY_S - 0.5:
            continue
        appear = float(rng.uniform(0.5, HAND_LEAVES_BY_S - span))
        wp[:, 0] += appear
        return HandPlan(
            (float(entry[0]), float(entry[1])),
            entry_edge,
            tuple((float(p[0]), float(p[1])) for p in visits),
            (float(exit_[0]), float(exit_[1])),
            exit_edge,
            tuple(float(s) for s in speeds),
            appear,
            appear + span,
            wp,
        )


def generate_session(cfg: RigConfig, seed: int, index: int) -> Session:
    """Session ``index`` of ``seed`` (module doc)."""
    rng = np.random.default_rng([seed, index])
    kin = RigidLink3(cfg)
    start = rng.uniform(-1.0, 1.0, 3) * START_RANGE
    full = full_stick()
    events = _draw_events(rng, kin.ee_jacobian(start), full)
    view = _view(kin, start)
    hands = tuple(_draw_hand(rng, kin, start, view) for _ in range(int(rng.integers(0, 4))))
    samples = [[e.t0, *e.v] for e in events] + [[events[-1].t1, 0.0, 0.0, 0.0]]
    sc = scenario_from_dict(
        {
            "name": f"session-{seed}-{index}",
            "description": "issue 26: a random operator session (controller.offline.operator_sessions)",
            "duration_s": SESSION_S,
            "preset": PRESET,
            "start": start.tolist(),
            "operator": {"source": "gamepad", "samples": samples},
            "hands": [
                {
                    "id": i + 1,
                    "radius_m": 0.0,
                    "appear_s": h.appear_s,
                    "leave_s": h.leave_s,
                    "waypoints": h.waypoints.tolist(),
                }
                for i, h in enumerate(hands)
            ],
        },
        rig=cfg,
    )
    return Session(seed, index, (float(start[0]), float(start[1]), float(start[2])), tuple(events), hands, view, sc)


def generate_sessions(cfg: RigConfig, seed: int = 0, count: int = 50) -> list[Session]:
    return [generate_session(cfg, seed, i) for i in range(count)]


# --- measurements -----------------------------------------------------------------------------


def collisions(run: RunLog, cfg: RigConfig) -> tuple[int, list[tuple[int, int]]]:
    """(collision periods, episodes as (first, last) period indices) of a run (module doc)."""
    hit = np.isfinite(run.d_true) & (run.d_true < cfg.control_points.collision_radius_m)
    k = np.flatnonzero(hit)
    if k.size == 0:
        return 0, []
    dt = float(run.t[1] - run.t[0])
    gap = int(round(COLLISION_GAP_S / dt))
    breaks = np.flatnonzero(np.diff(k) > gap)
    firsts = np.concatenate([[k[0]], k[breaks + 1]])
    lasts = np.concatenate([k[breaks], [k[-1]]])
    return int(k.size), [(int(a), int(b)) for a, b in zip(firsts, lasts, strict=True)]


def operator_command(sc: Scenario, t: np.ndarray, dt: float) -> np.ndarray:
    """(n, 3) the operator's EE velocity [m/s, m/s, rad/s] after the pipeline's 1.4 Hz gamepad
    filter (mouse and gamepad input; a script passes as given), at the period end times ``t``."""
    u = sc.operator_velocities(t)
    if sc.source == "script":
        return u
    lp = LowPass2(FilterParams().gamepad_cutoff_hz, dt)
    # the pipeline's output of period k is C x_k+1 = C Ad x_k + C Bd u_k
    C = np.array([[1.0, 0.0]])
    b, a = ss2tf(lp.Ad, lp.Bd[:, None], C @ lp.Ad, C @ lp.Bd[:, None])
    return lfilter(b[0], a, u, axis=0)


def stuck_intervals(run: RunLog, sc: Scenario, cfg: RigConfig, lim: StageLimits,
                    kin: RigidLink3 | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """The stuck intervals of a run (module doc): each with t0, t1 [s], what held the robot at
    its middle (bounds within 2 mm / 0.01 rad, eq. 1's product b_Pi), the share of it with a
    hand inside the zone (the controller's raw critical distance below rho) and the share with
    b_Pi below 10 % (where eq. 1 alone holds every command below the stuck threshold)."""
    kin = kin or RigidLink3(cfg)
    dt = float(run.t[1] - run.t[0])
    w_full = 1.0 / full_stick()
    win, step = int(round(STUCK_WINDOW_S / dt)), int(round(STUCK_STEP_S / dt))
    u = operator_command(sc, run.t, dt) * w_full
    cum = np.vstack([np.zeros(3), np.cumsum(u, axis=0) * dt])  # cum[k] = sum of u[:k] dt
    ks = np.arange(win, run.t.size, step)
    U = cum[ks + 1] - cum[ks + 1 - win]
    ee = without_ringing(run.ee_true, dt)
    E = (ee[ks] - ee[ks - win]) * w_full
    Un, En = np.linalg.norm(U, axis=1), np.linalg.norm(E, axis=1)
    candidate = (Un >= COMMAND_MIN) & (En < SLOW_SHARE * Un)
    stuck_ends = []
    for i in np.flatnonzero(candidate):
        k = int(ks[i])
        q = run.q_a_meas[k, :3]
        sides, c_at = active_bounds(q, lim)
        mean = U[i] / (STUCK_WINDOW_S * w_full)
        v = closest_allowed(mean, kin.ee_jacobian(q), sides, c_at, w_full)
        if np.linalg.norm(v * w_full) >= ALLOWED_SHARE * np.linalg.norm(mean * w_full):
            stuck_ends.append(k)
    out: list[dict[str, Any]] = []
    rho = load_preset(sc.preset).rho_m
    for k in stuck_ends:
        a, b = k - win + 1, k
        if out and a <= out[-1]["_k1"] + 1:
            out[-1]["_k1"] = b
        else:
            out.append({"_k0": a, "_k1": b})
    for iv in out:
        k0, k1 = iv.pop("_k0"), iv.pop("_k1")
        mid = (k0 + k1) // 2
        sides, c_at = active_bounds(run.q_a_meas[mid, :3], lim)
        at = [f"{n}{'+' if s > 0 else '-'}" for n, s in zip(("a", "b", "gamma"), sides, strict=True) if s != 0.0]
        zone = np.isfinite(run.d_crit[k0 : k1 + 1]) & (run.d_crit[k0 : k1 + 1] < rho)
        eq1 = run.b_pi[k0 : k1 + 1] < SLOW_SHARE
        iv.update({"t0_s": round(float(run.t[k0] - dt), 3), "t1_s": round(float(run.t[k1]), 3),
                   "at_bounds": at + (["c"] if c_at else []), "b_pi": round(float(run.b_pi[mid]), 4),
                   "hand_in_zone": round(float(np.mean(zone)), 3),
                   "eq1_below_10pct": round(float(np.mean(eq1)), 3)})  # fmt: skip
    return out


def _hand_velocity(hands: np.ndarray, j: int, k: int, dt: float) -> np.ndarray:
    """Hand j's mean velocity (2,) [m/s] over the last HAND_VELOCITY_S before period k (since it came into view)."""
    k_back = max(0, k - int(round(HAND_VELOCITY_S / dt)))
    while k_back < k and hands[k_back, j, 0] >= ABSENT_M:
        k_back += 1
    if k_back == k:
        return np.zeros(2)
    return (hands[k, j, :2] - hands[k_back, j, :2]) / ((k - k_back) * dt)


def classify_collision(run: RunLog, k0: int, cfg: RigConfig, lim: StageLimits, rho_m: float,
                       kin: RigidLink3 | None = None) -> dict[str, Any]:  # fmt: skip
    """The class of a collision that begins in period ``k0`` (module doc) and its numbers."""
    kin = kin or RigidLink3(cfg)
    dt = float(run.t[1] - run.t[0])
    q = run.q_a_meas[k0, :3]
    pts = kin.points(q)  # (cp, 2)
    hands = run.hands[k0]  # (m, 3)
    dist = np.linalg.norm(pts[:, None, :] - hands[None, :, :2], axis=2) - hands[None, :, 2]
    p, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    rel = pts[p] - hands[j, :2]
    n = rel / max(float(np.linalg.norm(rel)), 1e-9)
    v_h = float(_hand_velocity(run.hands, int(j), k0, dt) @ n)
    # how long the hand had been within rho of link 3 (rigid, every 10 ms back), without a break
    step = int(round(STUCK_STEP_S / dt))
    back = np.arange(k0, -1, -step)
    pts_b = kin.points(run.q_a_meas[back, :3])  # (b, cp, 2)
    d_b = np.min(np.linalg.norm(pts_b - run.hands[back, j, None, :2], axis=2), axis=1)
    outside = np.flatnonzero(d_b >= rho_m)
    tau = float((outside[0] if outside.size else back.size) * step * dt)
    Jp, Jef = kin.point_jacobians(q)[p], kin.ee_jacobian(q)
    v_free = escape_speed(n, Jp, Jef, lim, tau_s=tau)
    sides, c_at = active_bounds(q, lim, zone="braking")
    v_bound = escape_speed(n, Jp, Jef, lim, sides=sides, c_at=c_at, tau_s=tau)
    kind = "faster" if v_h > v_free else "pinned" if v_h > v_bound else "other"
    at = [f"{nm}{'+' if s > 0 else '-'}" for nm, s in zip(("a", "b", "gamma"), sides, strict=True) if s != 0.0]
    return {"class": kind, "t_s": round(float(run.t[k0]), 3), "hand": int(j) + 1, "control_point": int(p),
            "approach_m_per_s": round(v_h, 4), "escape_free_m_per_s": round(v_free, 4),
            "escape_bounded_m_per_s": round(v_bound, 4), "in_zone_s": round(tau, 3),
            "near_bounds": at + (["c"] if c_at else [])}  # fmt: skip


def push_reached(run: RunLog, events: tuple[StickEvent, ...], lim: StageLimits) -> tuple[int, int]:
    """(pushes that reached a range end, pushes): the pushed actuator entered its braking zone
    on the pushed side (side q >= eq. 1's h), or, for a push that raises c = a - b (a+, b-), c
    came within 1 cm of the stretch limit -- before the push ended or within 1 s after."""
    dt = float(run.t[1] - run.t[0])
    reached, total = 0, 0
    for e in events:
        if e.kind != "push":
            continue
        total += 1
        k0, k1 = int(e.t0 / dt), min(int((e.t1 + 1.0) / dt), run.t.size)
        q = run.q_a_meas[k0:k1, :3]
        end = bool(np.any(e.side * q[:, e.actuator] >= lim.brake_h[e.actuator]))
        if (e.actuator, e.side) in ((0, 1), (1, -1)):
            end = end or bool(np.any(q[:, 0] - q[:, 1] >= lim.c_max - 0.01))
        reached += int(end)
    return reached, total


def run_session(session: Session, cfg: RigConfig, inversion: str, *, baseline: bool = True,
                seed: int = 1, feasibility_mode: str = "closest") -> dict[str, Any]:  # fmt: skip
    """One session (module doc) with ``inversion`` and the feasibility stage's ``feasibility_mode``;
    with ``baseline`` and hands, once more without avoidance. A dict of plain numbers and lists (JSON)."""
    wall0 = time.perf_counter()
    sc = session.scenario
    kin = RigidLink3(cfg)
    lim = stage_limits(cfg, inversion, kin)
    run, m = run_scenario(sc, cfg, inversion=inversion, seed=seed, feasibility_mode=feasibility_mode)
    periods, episodes = collisions(run, cfg)
    rho = load_preset(sc.preset).rho_m
    stuck = stuck_intervals(run, sc, cfg, lim, kin)
    reached, pushes = push_reached(run, session.events, lim)
    out: dict[str, Any] = {
        "index": session.index,
        "hands": len(session.hands),
        "estop": m["estop"],
        "limit_checker": m["limit_checker"],
        "rig_refused": m["rig_refused"],
        "collision_periods": periods,
        "collisions": [
            classify_collision(run, k0, cfg, lim, rho, kin) | {"duration_s": round((k1 - k0 + 1) * 1e-3, 3)}
            for k0, k1 in episodes
        ],
        "min_true_clearance_m": m["min_true_clearance_m"],
        "stuck_s": round(sum(iv["t1_s"] - iv["t0_s"] for iv in stuck), 3),
        "stuck": stuck,
        "pushes": pushes,
        "pushes_reaching_braking_zone": reached,
        "status": m["status"],
    }
    if baseline and session.hands:
        run0, m0 = run_scenario(sc, cfg, inversion=inversion, seed=seed, avoid=False, feasibility_mode=feasibility_mode)
        periods0, episodes0 = collisions(run0, cfg)
        out.update({"collision_periods_no_avoidance": periods0, "collision_episodes_no_avoidance": len(episodes0),
                    "estop_no_avoidance": m0["estop"]})  # fmt: skip
    elif baseline:
        out.update({"collision_periods_no_avoidance": 0, "collision_episodes_no_avoidance": 0,
                    "estop_no_avoidance": None})  # fmt: skip
    out["wall_s"] = round(time.perf_counter() - wall0, 3)
    return out


def aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one inversion's sessions (:func:`run_session` dicts)."""
    with_hands = [r for r in results if r["hands"]]
    p_on = sum(r["collision_periods"] for r in results)
    p_off = sum(r.get("collision_periods_no_avoidance", 0) for r in results)
    classes = {"faster": 0, "pinned": 0, "other": 0}
    for r in results:
        for c in r["collisions"]:
            classes[c["class"]] += 1
    stuck_s = sum(r["stuck_s"] for r in results)
    stuck_zone = sum((iv["t1_s"] - iv["t0_s"]) * iv["hand_in_zone"] for r in results for iv in r["stuck"])
    stuck_bound = sum(iv["t1_s"] - iv["t0_s"] for r in results for iv in r["stuck"] if iv["at_bounds"])
    stuck_eq1 = sum((iv["t1_s"] - iv["t0_s"]) * iv["eq1_below_10pct"] for r in results for iv in r["stuck"])
    return {
        "sessions": len(results),
        "sessions_with_hands": len(with_hands),
        "hands": sum(r["hands"] for r in results),
        "estops": sum(r["estop"] is not None for r in results),
        "limit_trips": sum(r["limit_checker"] is not None for r in results),
        "refused_setpoints": sum(r["rig_refused"] is not None for r in results),
        "collision_periods": p_on,
        "collision_periods_no_avoidance": p_off,
        "collision_ratio_no_avoidance_to_avoidance": (p_off / p_on) if p_on else None,
        "collision_episodes": sum(len(r["collisions"]) for r in results),
        "collision_episodes_no_avoidance": sum(r.get("collision_episodes_no_avoidance", 0) for r in results),
        "sessions_colliding": sum(bool(r["collision_periods"]) for r in results),
        "sessions_colliding_no_avoidance": sum(bool(r.get("collision_periods_no_avoidance", 0)) for r in results),
        "collision_classes": classes,
        "stuck_s": round(stuck_s, 3),
        "stuck_s_hand_in_zone": round(stuck_zone, 3),
        "stuck_s_at_a_bound": round(stuck_bound, 3),
        "stuck_s_eq1_below_10pct": round(stuck_eq1, 3),
        "stuck_intervals": sum(len(r["stuck"]) for r in results),
        "sessions_stuck": sum(bool(r["stuck"]) for r in results),
        "pushes": sum(r["pushes"] for r in results),
        "pushes_reaching_braking_zone": sum(r["pushes_reaching_braking_zone"] for r in results),
        "estops_no_avoidance": sum(r.get("estop_no_avoidance") is not None for r in results),
    }
