"""A hand the avoidance cannot outrun: a controlled stop with its status, then the robot resumes.

The robot rests with link 3 vertical (the hand-along-link3 pose: x = 0.884 m, y 0.26..0.74 m); a
hand comes from the left at 1.5 m/s (the avoidance's v_max is 0.6 m/s) to 3 cm beside the link,
waits, and leaves. The avoidance cannot escape that: the controller must stop the command
(``stopped_for_obstacle``), never e-stop, and let go once the hand recedes.
"""

from __future__ import annotations

import numpy as np

from controller.control import _pipeline as KP
from controller.offline.lockstep import run_scenario
from controller.offline.scenario import scenario_from_dict


def test_a_fast_hand_brings_a_controlled_stop_that_clears(rig_cfg):
    sc = scenario_from_dict(
        {
            "name": "fast-hand",
            "duration_s": 6.0,
            "start": [-0.03, -0.03, 0.8620],
            "operator": {"source": "gamepad"},
            "hands": [
                {"id": 1, "radius_m": 0.0,
                 "waypoints": [[0.5, 0.40, 0.50], [0.8, 0.854, 0.50], [2.5, 0.854, 0.50], [3.5, 0.40, 0.50]]},
            ],
        }
    )  # fmt: skip
    _, m = run_scenario(sc, rig_cfg, seed=1)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert m["status"].get("stopped_for_obstacle", 0.0) > 0.0, m["status"]
    assert min(m["min_limit_margin"].values()) > 0


def test_the_stop_rule_holds_only_while_the_hand_wins():
    """The rule itself (controller.control.feasibility.obstacle_hold) on a clearance history."""
    from controller.control import feasibility as F

    obst = np.array([0.0, 0.08, 0.12, 0.02])
    assert not F.obstacle_hold(obst, 1, 0.20, -1.0)  # far: no stop however fast it comes
    assert not F.obstacle_hold(obst, 1, 0.07, -0.01)  # close but slow: the avoidance wins
    assert F.obstacle_hold(obst, 1, 0.07, -0.5)  # close and closing fast: stop
    assert F.obstacle_hold(obst, 1, 0.05, 0.0)  # held while the hand stays
    assert not F.obstacle_hold(obst, 1, 0.05, 0.05)  # the hand recedes: resume
    assert F.obstacle_hold(obst, 1, 0.07, -0.5)
    assert not F.obstacle_hold(obst, 0, 0.07, -0.5)  # the hand is gone: resume
    assert KP.OUT_OBSTACLE_STOP < KP.OUT_SIZE
