"""The paper's avoidance claims (issue 4) on the simulated rig, scenario by scenario.

Every avoidance run must also be a *valid* run: no inversion e-stop, no setpoint the rig refused
and nothing the real-time limit checker would have tripped on -- a run the rig held is not an
avoidance. Runs are shared per scenario through module-scoped fixtures.

Two claims do not hold on this reconstructed rig and are kept as strict xfails with the measured
values: at every pose, an EE translation in y at fixed orientation (eq. 11 appends omega = 0)
costs 3-6x its length in slider a, and the Table 2/4 zones ask for deflections of several cm.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import brentq

from controller.control._avoid import repulsion_magnitude
from controller.control.avoidance import load_preset
from controller.control.pipeline import FilterParams
from controller.offline.lockstep import run_scenario
from controller.offline.scenario import load_scenario
from controller.offline.scenario_metrics import user_deviation

pytestmark = pytest.mark.slow


def assert_valid(m: dict) -> None:
    assert m["estop"] is None, m["estop"]
    assert m["rig_refused"] is None, m["rig_refused"]
    assert m["limit_checker"] is None, m["limit_checker"]


def _runs(cfg, name: str, variants: dict[str, dict]) -> dict[str, tuple]:
    sc = load_scenario(name)
    out = {}
    for key, kw in variants.items():
        kw = dict(kw)
        s = dataclasses.replace(sc, preset=kw.pop("preset")) if "preset" in kw else sc
        out[key] = run_scenario(s, cfg, **kw)
    return out


# --- static-obstacles (Sec. 5.2.1) ----------------------------------------------------------------
@pytest.fixture(scope="module")
def static_runs(rig_cfg):
    return _runs(
        rig_cfg, "static-obstacles", {"flexible": {}, "rigid": {"inversion": "rigid"}, "off": {"avoid": False}}
    )


def test_static_obstacles_without_avoidance_collide(static_runs, rig_cfg):
    _, m = static_runs["off"]
    assert m["collisions"] > 0 and m["min_true_clearance_m"] < rig_cfg.control_points.collision_radius_m


# held since the feasibility stage (issue 12): the EE's flight in y is slowed at slider a's hard
# bound instead of driving a into the limit checker, so the run is valid
def test_static_obstacles_with_avoidance_do_not_collide(static_runs):
    _, m = static_runs["flexible"]
    assert_valid(m)
    assert m["collisions"] == 0


def test_static_obstacles_rigid_errs_at_least_five_times_more(static_runs):
    (_, flex), (_, rigid) = static_runs["flexible"], static_runs["rigid"]
    assert_valid(flex)
    assert_valid(rigid)
    assert rigid["max_tracking_error_m"] >= 5 * flex["max_tracking_error_m"]


# --- hand-along-link3 (Sec. 5.2.2) ----------------------------------------------------------------
@pytest.fixture(scope="module")
def link3_runs(rig_cfg):
    return _runs(rig_cfg, "hand-along-link3", {"on": {}, "off": {"avoid": False}})


def test_hand_along_link3_passes_within_3cm_of_link3_at_rest(rig_cfg, link3_runs):
    """The hand's path comes within 0.03 m of link 3's rest position; without avoidance it collides."""
    from rigsim.model import RobotModel

    sc = load_scenario("hand-along-link3")
    model = RobotModel(rig_cfg, 1, 1)
    link = model.link_polyline(3, model.assemble(*sc.start), num=200)
    path = np.array([sc.hands_at(t)[0, :2] for t in np.arange(0.0, sc.duration_s, 0.01)])
    gap = np.min(np.linalg.norm(path[:, None, :] - link[None, :, :], axis=2))
    assert gap <= 0.03 + 1e-4
    _, off = link3_runs["off"]
    assert off["collisions"] > 0


def test_hand_along_link3_is_avoided_at_a_paper_like_distance(link3_runs):
    """Paper: a minimal critical distance of about 0.12 m; here it must lie in [0.05, 0.2] m."""
    _, m = link3_runs["on"]
    assert_valid(m)
    assert m["collisions"] == 0
    assert 0.05 <= m["min_critical_distance_m"] <= 0.2


# --- ellipse-hand (Sec. 5.2.2) --------------------------------------------------------------------
@pytest.fixture(scope="module")
def ellipse_runs(rig_cfg):
    return _runs(rig_cfg, "ellipse-hand", {"flexible": {}, "rigid": {"inversion": "rigid"},
                                           "flexible-scale": {"feasibility_mode": "scale"}})  # fmt: skip


def test_ellipse_round_two_is_displaced_and_round_three_recovers(ellipse_runs, rig_cfg):
    """Round 1 undisturbed, round 2 displaced by more than 5 cm, and the displacement returns at
    eq. (15)'s rate |a_f|: from the hand's exit from the zone, every frame's deviation stays
    below r2 exp(a_f (t - t_exit - t_ramp)) + the floor. t_ramp: the return's velocity |a_f| r2
    builds up at the stage's EE acceleration limit; the floor: the run's own tracking error plus
    4 sigma of the camera's EE noise. Session 7 (before the return filter's anti-windup,
    controller.control.windup): 1.0 / 40.7 / 45.9 mm, the wound-up state drove the EE 4.5 cm
    past the operator's path and left it there. Measured now: 1.0 / 70.1 / 10.1 mm.

    The rate bound is eq. (15)'s where nothing cuts the return: the scale mode's run. In the
    closest mode (the default) the evasion carries the link farther from the hand (r2 88 mm,
    session 15) and the return passes slider a's braking curve, which passes 0.93-0.98 of it
    for ~0.4 s: it decays at ~0.97/s instead of 1.2/s and round 3 ends 16.9 mm off; it must
    still recover to a quarter of round 2 with no collision."""
    _, closest = ellipse_runs["flexible"]
    assert_valid(closest)
    assert closest["collisions"] == 0
    c1, c2, c3 = closest["round_deviation_m"]
    assert c1 < 0.01 and c2 > 0.05 and c3 < 0.25 * c2, (c1, c2, c3)
    run, m = ellipse_runs["flexible-scale"]
    assert_valid(m)
    assert m["collisions"] == 0
    r1, r2, _ = m["round_deviation_m"]
    assert r1 < 0.01  # undisturbed
    assert r2 > 0.05  # displaced
    sc = load_scenario("ellipse-hand")
    a_f = FilterParams().return_a_f_per_s
    t_exit = float(np.max(run.t[run.d_crit < load_preset(sc.preset).rho_m]))
    t_ramp = abs(a_f) * r2 / rig_cfg.feasibility.ee_accel_max_m_per_s2
    floor = m["max_tracking_error_m"] + 4.0 * rig_cfg.sensors.camera_ee_noise_m
    after = run.cam_t > t_exit + t_ramp
    bound = r2 * np.exp(a_f * (run.cam_t[after] - t_exit - t_ramp)) + floor
    dev = user_deviation(run)[after]
    worst = int(np.argmax(dev - bound))
    assert dev[worst] <= bound[worst], (run.cam_t[after][worst], dev[worst], bound[worst])


def test_ellipse_rigid_errs_at_least_five_times_more(ellipse_runs):
    (_, flex), (_, rigid) = ellipse_runs["flexible"], ellipse_runs["rigid"]
    assert_valid(flex)
    assert_valid(rigid)
    assert rigid["max_tracking_error_m"] >= 5 * flex["max_tracking_error_m"]


# --- blocking-hand (Sec. 5.2.2) -------------------------------------------------------------------
def steady_displacement_m(preset: str) -> float:
    """s with |a_f| s = v(s): the displacement at which the return filter balances the repulsion
    of a hand sitting on the desired EE position (no braking)."""
    p, a_f = load_preset(preset), abs(FilterParams().return_a_f_per_s)
    return brentq(lambda s: a_f * s - repulsion_magnitude(s, p.rho_m, p.sigma, p.v_max_m_per_s), 1e-6, 2.0)


def test_blocking_hand_reaches_a_bounded_steady_state(rig_cfg):
    """Measured 0.15 mm/s at the end (second-order plant, session 7, with the gamma friction
    integrated stably and the gamma drive's inertia, issue 14); with the RK4-integrated friction
    its 15.5 Hz hold ringing gave 0.88 mm/s (1.25 before this session's stage changes)."""
    sc = load_scenario("blocking-hand")
    _, m = run_scenario(sc, rig_cfg)
    assert_valid(m)
    assert m["collisions"] == 0
    assert m["final_ee_speed_m_per_s"] < 1e-3
    assert 0.05 < m["max_ee_displacement_m"] <= steady_displacement_m(sc.preset) + 1e-3


# --- pivot-vs-repulsive (Sec. 5.2.3) --------------------------------------------------------------
@pytest.fixture(scope="module")
def pivot_runs(rig_cfg):
    return _runs(rig_cfg, "pivot-vs-repulsive", {
        "pivot": {}, "repulsive": {"preset": "table4-repulsive"},
        "repulsive-scale": {"preset": "table4-repulsive", "feasibility_mode": "scale"}})  # fmt: skip


def test_repulsive_action_pushes_the_ee_along_the_obstacle_direction(pivot_runs):
    _, m = pivot_runs["repulsive"]
    assert_valid(m)
    assert m["max_ee_displacement_m"] > 0.05
    assert m["ee_motion_normal_to_along_ratio"] < 1.0


def _normal_excursion_m(m: dict) -> float:
    """The largest excursion's component normal to the obstacle direction [m]."""
    ratio = m["ee_motion_normal_to_along_ratio"]
    return m["max_ee_displacement_m"] * ratio / np.hypot(1.0, ratio)


def test_pivot_action_turns_the_ee_sideways(pivot_runs):
    """p = 1: the EE moves sideways (normal to the obstacle direction) by more than 1 cm, ten
    times the camera's and the tracking's millimetre, where the purely repulsive action, a pure
    x translation, moves it sideways by less than 1 mm; all runs valid.

    The repulsive action alone is the scale mode's run: in the closest mode (the default) the
    push is cut where c = a - b reaches the stretch limit and the stage's evasion opens the
    clearance sideways instead (session 15: 16.7 mm of 153 mm, ``evading`` 22 % of the run;
    the pivot run then moves 40.6 mm sideways, 18.2 mm in the scale mode)."""
    (_, pivot), (_, repulsive) = pivot_runs["pivot"], pivot_runs["repulsive"]
    _, alone = pivot_runs["repulsive-scale"]
    for m in (pivot, repulsive, alone):
        assert_valid(m)
    assert _normal_excursion_m(pivot) > 0.01
    assert _normal_excursion_m(alone) < 0.001
    assert repulsive["status"].get("evading", 0.0) > 0.0  # what moved it sideways ...
    assert repulsive["ee_motion_normal_to_along_ratio"] < 0.5 * pivot["ee_motion_normal_to_along_ratio"]  # ... less


@pytest.mark.xfail(
    strict=True,
    reason="measured (session 9): normal/along ratio 0.35 (1.8 cm sideways, 5.1 cm along). Sideways "
    "is +y here, ~6x its length in slider a: slider a rises to 0.155 m, c = a - b reaches the stretch "
    "limit c_max, and the stage's singularity scaling holds the EE (scale 0 for 0.8 s, "
    "controller.control.feasibility). Sessions 7-8's pass (ratio 5.2) was the return filter's "
    "windup: after the hand left, the wound-up state drove the EE 5.7 cm in -y.",
)
def test_pivot_action_moves_the_ee_more_to_the_side_than_along(pivot_runs):
    """The paper's claim (Sec. 5.2.3): with the pivot action the EE moves more sideways than along."""
    _, m = pivot_runs["pivot"]
    assert_valid(m)
    assert m["ee_motion_normal_to_along_ratio"] > 1.0


# --- limit-and-obstacle (Sec. 5.3) ----------------------------------------------------------------
@pytest.fixture(scope="module")
def limit_obstacle_runs(rig_cfg):
    # without braking: the paper's pipeline as it is (no feasibility stage), eq. 1's own effect
    return _runs(rig_cfg, "limit-and-obstacle", {"on": {}, "no_braking": {"braking": False, "feasibility": False}})


def test_limit_and_obstacle_braking_wins(limit_obstacle_runs):
    """The hand pushes the EE towards slider b's limit; no limit is reached (the hand may then
    touch the resting robot, as in the paper's frame 2). Without braking the same push does."""
    run, m = limit_obstacle_runs["on"]
    assert_valid(m)
    assert min(m["min_limit_margin"].values()) > 0
    assert m["min_braking_factor"] < 0.1
    assert np.min(run.q_a_meas[:, 1]) < -0.1  # pushed far into b's braking zone (h = 0.085 m)
    _, free = limit_obstacle_runs["no_braking"]
    # the same push trips the limit checker: the live controller (and the lockstep) latch there
    assert free["estop"] is not None and free["estop"]["reason"] == "limit", free["estop"]
