"""Issue 26, item 4: random operator sessions with wandering hands
(controller.offline.operator_sessions): the generator is seeded and makes what it claims, the
measurements measure, and a small subset of the benchmark's sessions runs clean today."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.control import _pipeline as KP
from controller.control.avoidance import load_preset
from controller.control.pipeline import Pipeline
from controller.control.weights import load_default_weights
from controller.offline import operator_sessions as OS
from controller.offline.lockstep import run_scenario
from controller.offline.reach import RigidLink3, full_stick, stage_limits
from controller.offline.scenario import ABSENT_M, scenario_from_dict
from controller.offline.stuck import probe_scenario

CHECKED = 50  # the benchmark's sessions: generating them takes ~1 s


@pytest.fixture(scope="module")
def sessions(rig_cfg):
    return OS.generate_sessions(rig_cfg, 0, CHECKED)


def _same(a: OS.Session, b: OS.Session) -> bool:
    return (
        a.start == b.start
        and a.events == b.events
        and len(a.hands) == len(b.hands)
        and all(
            np.array_equal(x.waypoints, y.waypoints) and x.appear_s == y.appear_s
            for x, y in zip(a.hands, b.hands, strict=True)
        )
        and np.array_equal(a.scenario.samples, b.scenario.samples)
    )


def test_the_generator_is_deterministic_per_seed(rig_cfg, sessions):
    again = OS.generate_session(rig_cfg, 0, 7)
    assert _same(again, sessions[7])  # any subset is the same sessions as the whole set
    assert not _same(OS.generate_session(rig_cfg, 1, 7), sessions[7])
    assert not _same(sessions[6], sessions[7])


def test_the_sticks_have_bursts_releases_reversals_and_range_end_pushes(rig_cfg, sessions):
    full = full_stick()
    kin = RigidLink3(rig_cfg)
    for s in sessions:
        kinds = [e.kind for e in s.events]
        assert set(OS.REQUIRED) <= set(kinds), (s.index, kinds)
        assert s.events[0].t0 == OS.STICK_FROM_S and s.events[-1].t1 == OS.STICK_TO_S
        assert s.scenario.duration_s == OS.SESSION_S and s.scenario.source == "gamepad"
        J = kin.ee_jacobian(np.array(s.start))
        for prev, e in zip((None, *s.events[:-1]), s.events, strict=True):
            v = np.array(e.v)
            if prev is not None:
                assert e.t0 == prev.t1  # a chain
                assert not (prev.kind == "release" and e.kind in ("release", "reversal"))
            assert math.hypot(v[0], v[1]) <= full[0] * (1 + 1e-12) and abs(v[2]) <= full[2] * (1 + 1e-12)
            (m_lo, m_hi), (d_lo, d_hi) = OS.EVENTS[e.kind]
            assert e.t1 - e.t0 <= d_hi + 1e-12 and (e.t1 - e.t0 >= d_lo - 1e-12 or e.t1 == OS.STICK_TO_S)
            mag = max(math.hypot(v[0] / full[0], v[1] / full[1]), abs(v[2] / full[2]))
            if e.kind == "release":
                assert mag == 0.0
            elif e.kind == "reversal":
                assert prev is not None and prev.kind != "release"
                k = -(v @ np.array(prev.v)) / (np.array(prev.v) @ np.array(prev.v))
                assert np.allclose(v, -k * np.array(prev.v), atol=1e-12) and m_lo - 1e-9 <= k <= m_hi + 1e-9
            else:
                assert m_lo - 1e-9 <= mag <= m_hi + 1e-9, (e.kind, mag)
            if e.kind == "push":  # one actuator alone, towards the chosen range end (at the start pose)
                w = np.linalg.solve(J, v)
                others = np.delete(w, e.actuator)
                assert e.side * w[e.actuator] > 0 and np.all(np.abs(others) < 1e-9 * abs(w[e.actuator]))
        # the scenario holds the same stick
        t = np.array([(e.t0 + e.t1) / 2 for e in s.events])
        assert np.allclose(s.scenario.operator_velocities(t), [e.v for e in s.events], atol=1e-15)
        assert np.all(s.scenario.operator_velocities(np.array([0.2, 29.5])) == 0.0)


def test_the_hands_enter_from_the_edge_wander_near_the_robot_and_leave(rig_cfg, sessions):
    kin = RigidLink3(rig_cfg)
    rho = load_preset(OS.PRESET).rho_m
    counts = {n: 0 for n in range(4)}
    lo, hi = OS.HAND_SPEED_M_PER_S
    for s in sessions:
        counts[len(s.hands)] += 1
        x_lo, x_hi, y_lo, y_hi = s.view
        link = kin.points(np.array(s.start), np.linspace(0.0, kin.l3, 200))
        for i, h in enumerate(s.hands):
            wp = h.waypoints
            on_edge = {"left": abs(h.entry[0] - x_lo), "right": abs(h.entry[0] - x_hi), "top": abs(h.entry[1] - y_hi)}
            assert on_edge[h.entry_edge] < 1e-12 and y_lo <= h.entry[1] <= y_hi and x_lo <= h.entry[0] <= x_hi
            assert {"left": abs(h.exit[0] - x_lo), "right": abs(h.exit[0] - x_hi),
                    "top": abs(h.exit[1] - y_hi)}[h.exit_edge] < 1e-12  # fmt: skip
            assert wp[0, 1:] == pytest.approx(h.entry, abs=1e-9) and wp[-1, 1:] == pytest.approx(h.exit, abs=1e-9)
            assert (h.appear_s, h.leave_s) == (wp[0, 0], wp[-1, 0]) and 0.5 <= h.appear_s and h.leave_s <= 29.5
            # it enters outside the avoidance zone of link 3 (at the start pose)
            assert np.min(np.linalg.norm(link - np.array(h.entry), axis=1)) > rho
            # 0.05-0.2 m/s all the time it is in view (each 10 ms leg's chord over its time)
            dt = np.diff(wp[:, 0])
            speed = np.linalg.norm(np.diff(wp[:, 1:], axis=0), axis=1) / dt
            assert np.all(dt >= 0.2 * OS.HAND_STEP_S - 1e-12), dt.min()
            assert np.all(speed <= hi * 1.001) and np.all(speed >= lo * 0.98), (speed.min(), speed.max())
            # through 1-3 points near the robot: each within 0.2 m of link 3, the path through it
            assert 1 <= len(h.visits) <= 3
            for p in h.visits:
                assert np.min(np.linalg.norm(link - np.array(p), axis=1)) <= OS.VISIT_OFFSET_M + 2e-3
                assert np.min(np.linalg.norm(wp[:, 1:] - np.array(p), axis=1)) <= hi * OS.HAND_STEP_S
            # the scenario: in view from the entry to the exit, absent before and after
            seen = s.scenario.hands_along(np.array([h.appear_s - 0.01, h.appear_s + 0.01, h.leave_s + 0.01]))[:, i]
            assert seen[0, 0] == ABSENT_M and seen[2, 0] == ABSENT_M
            assert np.linalg.norm(seen[1, :2] - h.entry) < 0.2 * 0.01 + 1e-9
    assert all(c > 0 for c in counts.values()), counts


def test_the_operator_command_is_the_pipelines(rig_cfg, sessions):
    """operator_command (the stuck time's command) is the pipeline's own filtered stick, y_i'."""
    sc = sessions[0].scenario
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights(), inversion="rigid")
    pipe.reset(sc.start)
    t = np.arange(1, 4001) * 1e-3
    u, mine = sc.operator_velocities(t), OS.operator_command(sc, t, 1e-3)
    none = np.zeros((0, 3))
    for k in range(t.size):
        pipe.step_into(u[k], "gamepad", none)
        assert pipe.out[KP.OUT_YD_USER : KP.OUT_YD_USER + 3] == pytest.approx(mine[k], abs=1e-12)


def test_stuck_time_and_collision_classes_measure_what_they_say(rig_cfg):
    """The tools on runs whose answer is known: the stuck probe (11 cm, flexible) in the scale
    mode, which freezes it (issue 26's report), is stuck in every segment; the same probe without
    a hand is not stuck while it drives +-x; a hand at 1.5 m/s onto link 3 (the avoidance's v_max
    is 0.6 m/s) comes in faster than any escape."""
    lim = stage_limits(rig_cfg, "flexible")
    sc = probe_scenario(rig_cfg, "away", 0.11)
    run, _ = run_scenario(sc, rig_cfg, seed=1, feasibility_mode="scale")
    stuck = OS.stuck_intervals(run, sc, rig_cfg, lim)
    for t0 in (4.0, 7.0, 10.0, 13.0, 16.0, 19.0):  # each segment: stuck for at least 1.5 s of it
        inside = sum(max(0.0, min(iv["t1_s"], t0 + 2.5) - max(iv["t0_s"], t0)) for iv in stuck)
        assert inside >= 1.5, (t0, stuck)
    assert all(iv["at_bounds"] == ["a-"] and iv["hand_in_zone"] == 1.0 for iv in stuck), stuck
    free = probe_scenario(rig_cfg, None)
    run, _ = run_scenario(free, rig_cfg, seed=1)
    for iv in OS.stuck_intervals(run, free, rig_cfg, lim):
        assert iv["t1_s"] <= 4.3 or iv["t0_s"] >= 9.0, iv  # never while +x or -x drives (4-9 s)
    fast = scenario_from_dict(
        {"name": "fast-hand", "duration_s": 3.0, "start": [-0.03, -0.03, 0.8620], "operator": {"source": "gamepad"},
         "hands": [{"id": 1, "waypoints": [[0.5, 0.40, 0.50], [0.8, 0.874, 0.50], [2.5, 0.874, 0.50]]}]}
    )  # fmt: skip
    run, _ = run_scenario(fast, rig_cfg, seed=1)
    _, episodes = OS.collisions(run, rig_cfg)
    assert episodes, "the hand comes to 1 cm of link 3"
    c = OS.classify_collision(run, episodes[0][0], rig_cfg, lim, load_preset("table3").rho_m)
    assert c["class"] == "faster" and c["approach_m_per_s"] > 1.0, c


def test_a_small_subset_of_the_sessions_runs_clean_today(rig_cfg, sessions):
    """Sessions 0-2 of the benchmark, 30 s each, both inversions, with avoidance: no e-stop, no
    limit-checker trip, no refused setpoint; every collision classified, every stuck interval
    longer than 1 s."""
    for inv in ("flexible", "rigid"):
        results = [OS.run_session(s, rig_cfg, inv, baseline=False) for s in sessions[:3]]
        for r in results:
            assert r["estop"] is None and r["limit_checker"] is None and r["rig_refused"] is None, (inv, r["index"])
            assert all(c["class"] in ("faster", "pinned", "other") for c in r["collisions"])
            assert r["collision_periods"] >= len(r["collisions"])
            for iv in r["stuck"]:
                assert iv["t1_s"] - iv["t0_s"] >= OS.STUCK_WINDOW_S - 1e-9 and 0.0 <= iv["t0_s"] < iv["t1_s"] <= 30.0
        agg = OS.aggregate(results)
        assert (agg["estops"], agg["limit_trips"], agg["refused_setpoints"]) == (0, 0, 0)
        assert agg["sessions"] == 3 and sum(agg["collision_classes"].values()) == agg["collision_episodes"]
