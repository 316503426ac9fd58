"""Claim metrics on hand-built run logs (no simulation), and the min-jerk hand profile."""

from __future__ import annotations

import numpy as np
import pytest

from controller.offline.run_log import RunLog
from controller.offline.scenario import scenario_from_dict
from controller.offline.scenario_metrics import (
    ee_excursion,
    final_ee_speed,
    round_deviations,
)

DT = 1e-3


def make_run(n: int, *, ee=None, q_a=None, y_user=None, hands=None) -> RunLog:
    t = np.arange(1, n + 1) * DT
    ee = np.zeros((n, 3)) if ee is None else ee
    q_a = np.zeros((n, 3)) if q_a is None else q_a
    y_user = ee.copy() if y_user is None else y_user
    hands = np.zeros((n, 0, 3)) if hands is None else hands
    cam_t = t[::3]
    cam_ee = ee[::3]
    z = np.zeros((n, 3))
    return RunLog(
        t, ee.copy(), y_user, ee, q_a, q_a.copy(), np.ones(n), np.ones((n, 3)), np.full(n, np.inf),
        np.full(n, np.inf), z, z, hands, cam_t, cam_ee, np.zeros(cam_t.size),
    )  # fmt: skip


def test_round_deviations_are_per_round_maxima():
    sc = scenario_from_dict(
        {
            "name": "e",
            "duration_s": 3.0,
            "operator": {"ellipse": {"t0": 0.0, "a_m": 0.1, "b_m": 0.1, "period_s": 1.0, "rounds": 3}},
        }
    )
    n = 3000
    ee = np.zeros((n, 3))
    ee[1200:1300, 0] = 0.07  # round 2 displaced by 7 cm
    ee[2500:, 1] = 0.004  # round 3 by 4 mm
    dev = round_deviations(make_run(n, ee=ee, y_user=np.zeros((n, 3))), sc)
    assert dev == pytest.approx([0.0, 0.07, 0.004])
    assert round_deviations(make_run(n), scenario_from_dict({"name": "x", "duration_s": 3.0})) is None


def test_excursion_ratio_splits_normal_and_along_the_obstacle_direction():
    n = 100
    hands = np.zeros((n, 1, 3))
    hands[:, 0, :2] = [1.0, 0.0]  # a hand on +x of the EE's start (origin): direction -x
    ee = np.zeros((n, 3))
    ee[:, 0] = np.linspace(0, -0.1, n)  # pushed away
    ee[:, 1] = np.linspace(0, 0.02, n)
    dist, ratio = ee_excursion(make_run(n, ee=ee, hands=hands))
    assert dist == pytest.approx(np.hypot(0.1, 0.02)) and ratio == pytest.approx(0.2)
    ee[:, [0, 1]] = ee[:, [1, 0]]  # moved to the side instead
    assert ee_excursion(make_run(n, ee=ee, hands=hands))[1] == pytest.approx(5.0)


def test_final_speed_ignores_a_vibration_but_not_a_drift():
    sc = scenario_from_dict({"name": "s", "duration_s": 2.0, "rest_s": 1.0})
    t = np.arange(1, 2001) * DT
    ee = np.zeros((2000, 3))
    ee[:, 0] = 1e-3 * np.sin(2 * np.pi * 10.0 * t)  # 10 Hz: a whole period per 0.1 s window
    assert final_ee_speed(make_run(2000, ee=ee), sc) < 1e-9
    ee[:, 0] += 2e-3 * t  # 2 mm/s drift
    assert final_ee_speed(make_run(2000, ee=ee), sc) == pytest.approx(2e-3, rel=1e-6)


def test_min_jerk_hand_rests_at_waypoints_and_is_smooth():
    sc = scenario_from_dict(
        {
            "name": "h",
            "duration_s": 3.0,
            "hands": [{"waypoints": [[0.5, 0.0, 0.0], [1.5, 1.0, 2.0], [2.5, 1.0, 2.0]], "profile": "min-jerk"}],
        }
    )
    hand = sc.hands[0]
    assert hand.position(0.0) == pytest.approx([0.0, 0.0])
    assert hand.position(1.0) == pytest.approx([0.5, 1.0])  # symmetric profile: half way at half time
    assert hand.position(1.5) == pytest.approx([1.0, 2.0])
    assert hand.position(9.0) == pytest.approx([1.0, 2.0])
    h = 1e-4
    for t in (0.5, 1.5):  # at rest at every waypoint (velocity continuous, unlike linear)
        v = (hand.position(t + h) - hand.position(t - h)) / (2 * h)
        assert np.linalg.norm(v) < 1e-6
    ts = np.linspace(0.5, 1.5, 2001)
    x = np.array([hand.position(t)[0] for t in ts])
    assert np.max(np.diff(x) / np.diff(ts)) == pytest.approx(1.875, rel=1e-3)  # 15/8 of the mean speed
