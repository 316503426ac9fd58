"""Hands that appear inside the avoidance zone (enter the camera's view there) never e-stop.

Issue 12: the repulsion of a hand that appears 10-25 cm from link 3 used to start as a step and
the inversion asked slider a for 1.1-4.8 m/s within 1-50 ms. Now the distance filter brings it
in over ~30 ms and the feasibility stage shapes what the robot can follow. Two poses: the middle
pose (link 3 at 40 deg, where a push normal to it costs ~6x in slider a) and link 3 vertical.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.avoidance import load_preset
from controller.control.pipeline import Pipeline
from controller.control.weights import load_default_weights
from controller.offline.lockstep import run_scenario
from controller.offline.scenario import scenario_from_dict

VERTICAL = (-0.03, -0.03, 0.8620)  # the hand-along-link3 pose: link 3 at x = 0.884 m, y 0.26..0.74 m


def _link3_middle_and_normal(cfg, start) -> tuple[np.ndarray, np.ndarray]:
    pipe = Pipeline(cfg, load_preset("table3"), load_default_weights())
    pipe.reset(np.array(start))
    pipe.step_into(np.zeros(3), "gamepad", np.zeros((0, 3)))
    cp = pipe.control_points.copy()  # EE first, motor last
    along = (cp[0] - cp[-1]) / np.linalg.norm(cp[0] - cp[-1])
    return 0.5 * (cp[0] + cp[-1]), np.array([-along[1], along[0]])


@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), VERTICAL], ids=["middle", "vertical"])
def test_a_hand_appearing_near_link3_never_e_stops(rig_cfg, inversion, start):
    mid, normal = _link3_middle_and_normal(rig_cfg, start)
    for d in (0.10, 0.15, 0.20, 0.25):
        for side in (-1.0, 1.0):
            p = mid + side * d * normal
            sc = scenario_from_dict(
                {"name": f"appear-{d}-{side}", "duration_s": 5.0, "start": list(start),
                 "operator": {"source": "gamepad"},
                 "hands": [{"id": 1, "appear_s": 1.0, "leave_s": 3.5, "waypoints": [[0.0, *p.tolist()]]}]}
            )  # fmt: skip
            _, m = run_scenario(sc, rig_cfg, inversion=inversion, seed=1)
            where = f"{d} m on side {side:+.0f}"
            assert m["estop"] is None, (where, m["estop"])
            assert m["rig_refused"] is None, (where, m["rig_refused"])
            assert m["collisions"] == 0, where
            assert m["min_true_clearance_m"] > 0.9 * d, (where, m["min_true_clearance_m"])  # it gave way


def test_a_hand_out_of_view_is_absent():
    sc = scenario_from_dict(
        {"name": "window", "duration_s": 3.0,
         "hands": [{"id": 1, "appear_s": 1.0, "leave_s": 2.0, "waypoints": [[0.0, 1.0, 0.5]]}]}
    )  # fmt: skip
    t = np.array([0.5, 1.0, 1.5, 2.0, 2.5])
    h = sc.hands_along(t)
    assert np.array_equal(h[[1, 2], 0, :2], [[1.0, 0.5], [1.0, 0.5]])
    assert np.all(h[[0, 3, 4], 0, :2] >= 1e3)  # far beyond every zone
    assert np.array_equal(np.array([sc.hands_at(x) for x in t]), h)
