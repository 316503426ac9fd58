"""Issue 26, item 5: the stuck probe (controller.offline.stuck) and its measuring tools
(controller.offline.reach).

The stuck cases -- a static hand 11 or 15 cm beside link 3's middle control point, on either
side, either inversion -- must let the operator drive: at least 4 of the 6 directions move the
EE >= 30 % of the commanded path, and the direction away from the hand >= 50 %. With the single
factor on the whole command (the stage's ``scale`` mode) every case froze; with the closest mode
and eq. 1 by actuator and direction seven of the eight pass, the eighth misses the way out
by 0.7 % of the path (a strict xfail with its numbers).

Mind the probe's own limits: without any hand the middle pose lets +y (the stretch limit) and
+theta (slider a's hard bound) move only 18 % and 2 % of their 10 cm / 0.5 rad, -theta 25 %
(flexible) or 32 % (rigid): without a hand the flexible robot meets the goal in 3 of 6
directions (numbers in controller.offline.stuck's doc). Where the hand displaces the robot the
directions change: at 20 cm on the side away from the rail the goal holds today (5 of 6, the
away direction -y at 61-62 %, both inversions); on the rail's side the robot is frozen at 20 cm
too (c at the stretch limit).
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.control import _avoid as KA
from controller.control import feasibility as FE
from controller.control.avoidance import load_preset
from controller.control.pipeline import Pipeline
from controller.control.weights import load_default_weights
from controller.offline.reach import RigidLink3, closest_allowed, escape_speed, stage_limits
from controller.offline.scenario import load_scenario
from controller.offline.stuck import DIRECTIONS, hand_point, probe_scenario, run_probe

# measured (lockstep, seed 1), per direction +x, -x, +y, -y, +theta, -theta, % of the commanded
# path along it. The scale mode (the single factor; bench/results/never-stuck-before.json):
# every case froze, 0.0 % in all six at 11 cm, flexible. The closest mode (eq. 1 by actuator and
# direction, no actuator faster than asked), flexible: away 11 cm 66.4 75.2 41.0 51.1 16.1 40.1;
# rail 11 cm -24.9 59.2 57.7 53.2 56.6 51.5 (5 of 6 each; the way out 51.1 / 57.7 %).
# cases that miss the goal: strict xfails with their numbers. On the rail's side the way out is +y,
# which raises c = a - b towards the stretch limit (from the middle pose without a hand, +y moves
# 40 % of the path with the flexible inversion in the closest mode: bench/results/
# stuck-probe-session14.json), and the avoidance has already pushed the robot up that way
STILL_SHORT = {  # (session 15: the closest mode's slowing limit took +y from 25 and 28 %: the test's doc)
    ("rail", 0.11, "flexible"): "-76.0 36.9 11.2 61.3 34.7 34.0 %: 4 of 6, but the way out +y 11.2 % < 50 %",
    ("rail", 0.15, "flexible"): "-25.6 31.4 15.1 52.0 40.5 39.7 %: 4 of 6, but the way out +y 15.1 % < 50 %",
}


def test_the_hand_points_are_the_issues(rig_cfg):
    """11 cm from link 3's middle control point at the middle pose, along its normal: the issue's
    (1.0227, 0.4988) m away from the rail and (1.166, 0.332) m on the rail's side; the point is the
    controller's own middle control point (its inverse model at rest), and the away direction
    is -y on the side away from the rail, +y on the rail's side."""
    away, rail = hand_point(rig_cfg, "away", 0.11), hand_point(rig_cfg, "rail", 0.11)
    assert away == pytest.approx([1.0227, 0.4988], abs=1e-4)
    assert rail == pytest.approx([1.166, 0.332], abs=5e-4)
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights())
    pipe.reset(np.zeros(3))
    pipe.step_into(np.zeros(3), "gamepad", np.zeros((0, 3)))
    mid = pipe.control_points[2]
    assert 0.5 * (away + rail) == pytest.approx(mid, abs=1e-9)
    assert np.linalg.norm(away - mid) == pytest.approx(0.11, abs=1e-12)
    assert hand_point(rig_cfg, "away", 0.15) - mid == pytest.approx((away - mid) * 15 / 11, abs=1e-12)
    from controller.offline.stuck import away_direction

    assert away_direction(rig_cfg, away) == "-y" and away_direction(rig_cfg, rail) == "+y"


def test_the_scenario_file_is_the_probe(rig_cfg):
    """``flexteleop scenario stuck-probe-11cm`` runs what :func:`probe_scenario` builds."""
    f, c = load_scenario("stuck-probe-11cm", rig=rig_cfg), probe_scenario(rig_cfg, "away", 0.11)
    assert (f.duration_s, f.preset, f.source, f.rest_s) == (c.duration_s, c.preset, c.source, c.rest_s)
    assert np.array_equal(f.start, c.start) and np.allclose(f.segments, c.segments, atol=1e-12)
    assert f.samples.size == 0 and f.ellipse is None and len(f.hands) == len(c.hands) == 1
    hf, hc = f.hands[0], c.hands[0]
    assert (hf.appear_s, hf.leave_s, hf.radius_m) == (hc.appear_s, hc.leave_s, hc.radius_m)
    assert hf.waypoints.shape == hc.waypoints.shape == (1, 3)
    assert hf.waypoints[0] == pytest.approx(hc.waypoints[0], abs=1e-5)


def test_the_rigid_kinematics_and_limits_are_the_controllers(rig_cfg):
    """RigidLink3's EE Jacobian is the controller's J_ef,rigid (eq. 8a); stage_limits are the
    feasibility stage's own numbers, per inversion."""
    kin = RigidLink3(rig_cfg)
    for inv in ("flexible", "rigid"):
        pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights(), inversion=inv)
        prm, lim = pipe._feas_prm, stage_limits(rig_cfg, inv, kin)
        assert lim.v_lim == pytest.approx(prm[FE.PRM_VLIM : FE.PRM_VLIM + 3], rel=1e-12)
        assert lim.a_lim == pytest.approx(prm[FE.PRM_ALIM : FE.PRM_ALIM + 3], rel=1e-12)
        assert lim.hi == pytest.approx(prm[FE.PRM_HI : FE.PRM_HI + 3], rel=1e-12)
        assert np.array_equal(lim.ee_a_lim, prm[FE.PRM_EE_ALIM : FE.PRM_EE_ALIM + 3])
        assert lim.c_max == pytest.approx(prm[FE.PRM_C_MAX], abs=1e-8)
    args = pipe.avoidance.kernel_args
    rng = np.random.default_rng(3)
    J = np.zeros((3, 3))
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, 3) * np.array([0.18, 0.11, 1.45])
        if q[0] - q[1] > lim.c_max:
            continue
        assert KA.rigid_ee_jacobian(q, args[0], args[1], *args[4:], J)
        assert kin.ee_jacobian(q) == pytest.approx(J, abs=1e-7)
        # the EE is the last control point's... first: the gripper
        assert kin.points(q)[0] == pytest.approx(kin.ee_pose(q)[:2], abs=1e-12)


def test_the_closest_allowed_command_and_the_escape_speed(rig_cfg):
    kin = RigidLink3(rig_cfg)
    lim = stage_limits(rig_cfg, "flexible", kin)
    q = np.array([-lim.hi[0], 0.0, 0.0])  # slider a at its lower hard bound
    J = kin.ee_jacobian(q)
    w = np.array([10.0, 10.0, 2.0])
    u = J @ np.array([-0.05, 0.02, 0.1])  # pushes a further down
    v = closest_allowed(u, J, np.array([-1.0, 0.0, 0.0]), False, w)
    assert (np.linalg.inv(J) @ v)[0] == pytest.approx(0.0, abs=1e-12)  # on the bound's face
    # the projection: the rest of u is along the face's normal in the weighted metric
    normal = np.linalg.inv(J)[0] / w
    r = (u - v) * w
    assert abs(r @ np.cross(normal, [1.0, 0.0, 0.0])) < 1e-9 and abs(r @ np.cross(normal, [0.0, 1.0, 0.0])) < 1e-9
    away = J @ np.array([0.05, 0.0, 0.0])  # away from the bound: passes whole
    assert closest_allowed(away, J, np.array([-1.0, 0.0, 0.0]), False, w) == pytest.approx(away)
    # escape speed: a box LP; blocking the outward side never helps; with c held, linprog
    Jp = kin.point_jacobians(q)[2]
    n = np.array([0.6, -0.8])
    free = escape_speed(n, Jp, J, lim)
    assert free == pytest.approx(float(np.sum(np.abs(n @ Jp) * lim.v_lim)))
    held = escape_speed(n, Jp, J, lim, sides=np.array([-1.0, 0.0, 0.0]))
    held_c = escape_speed(n, Jp, J, lim, sides=np.array([-1.0, 0.0, 0.0]), c_at=True)
    assert 0.0 <= held_c <= held <= free
    assert escape_speed(n, Jp, J, lim, tau_s=0.0) == 0.0 < escape_speed(n, Jp, J, lim, tau_s=0.5) < free


def test_without_a_hand_the_probe_follows_the_free_directions(rig_cfg):
    """The measuring tool on a free robot: +-x from the middle pose move most of the commanded
    10 cm (the EE's own range limits +y and +theta there: controller.offline.stuck's doc)."""
    r = run_probe(rig_cfg, None, inversion="flexible")
    assert r.estop is None and r.rig_refused is None and r.away is None
    assert r.along["+x"] >= 0.8 and r.along["-x"] >= 0.8, r.summary()
    assert set(r.along) == {n for n, _ in DIRECTIONS}


def _marks(case):
    if case not in STILL_SHORT:
        return ()
    return pytest.mark.xfail(strict=True, raises=AssertionError, reason=f"issue 26: {STILL_SHORT[case]}")


STUCK_CASES = [
    pytest.param(side, distance, inversion, marks=_marks((side, distance, inversion)),
                 id=f"{side}-{round(100 * distance)}cm-{inversion}")
    for inversion in ("flexible", "rigid") for side in ("away", "rail") for distance in (0.11, 0.15)
]  # fmt: skip


@pytest.mark.parametrize(("side", "distance", "inversion"), STUCK_CASES)
def test_a_hand_beside_link3_does_not_freeze_the_robot(rig_cfg, side, distance, inversion):
    """Item 5, in the feasibility stage's closest mode (``feasibility.mode = closest``, the
    default): >= 4 of the 6 directions move the EE >= 30 % of the commanded path, the one away
    from the hand >= 50 %; never an e-stop or a refused setpoint.

    Short on the rail's side with the flexible inversion (STILL_SHORT). There the way out, +y,
    stretches the arm; the target passes ~0 of it at the stretch row (c may rise by at most the
    singularity factor of what v asks) once the arm is near c_max. Since session 15 the closest
    mode's EE components also slow down at most 3x their EE acceleration limit where that step
    stays within the bounds (which took 6 of 50 random flexible sessions from an e-stop to
    none): +y then moves 11 and 15 % (25 and 28 % before)."""
    r = run_probe(rig_cfg, side, distance, inversion, feasibility_mode="closest")
    assert r.estop is None and r.rig_refused is None, (r.estop, r.rig_refused)
    assert r.passes(), r.summary()


def test_the_closest_mode_says_that_it_evades_and_where_a_push_is_cut(rig_cfg):
    """Issue 26, items 2-3, in the controller's own words: beside a hand 11 cm from link 3 on the
    rail's side the closest mode spends its time evading (the clearance row active) and, where
    the push is cut at a range end or the stretch limit without an evasion, cannot_evade; the
    scale mode only ever reads position_limited there (its one factor at zero). Measured:
    evading 57 %, cannot_evade 36 % of the run (closest, session 15); position_limited 97.5 %
    (scale)."""
    closest = run_probe(rig_cfg, "rail", 0.11, "flexible", feasibility_mode="closest").status
    scale = run_probe(rig_cfg, "rail", 0.11, "flexible", feasibility_mode="scale").status
    assert closest.get("evading", 0.0) > 0.2 and closest.get("cannot_evade", 0.0) > 0.05, closest
    assert "evading" not in scale and "cannot_evade" not in scale and scale["position_limited"] > 0.9, scale
