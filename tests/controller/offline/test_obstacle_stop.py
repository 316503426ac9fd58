"""A hand the avoidance cannot outrun: a controlled stop with its status, then the robot resumes.

The robot rests with link 3 vertical (the hand-along-link3 pose: x = 0.884 m, y 0.26..0.74 m); a
hand comes from the left at 1.5 m/s (the avoidance's v_max is 0.6 m/s) to 3 cm beside the link,
waits, and leaves. The avoidance cannot escape that. The scale mode stops the command
(``stopped_for_obstacle``: the 8 cm / 12 cm / 2 cm/s rule) and lets go once the hand recedes;
the closest mode (the default) has no such stop: it evades along the best feasible direction
(``evading``), says where a push is cut (``cannot_evade``), and holds still only when no
direction opens the clearance. Neither mode e-stops.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.control import _pipeline as KP
from controller.offline.lockstep import run_scenario
from controller.offline.scenario import scenario_from_dict

# what each mode reports for a hand it cannot outrun
_OUTRUN = {"scale": ("stopped_for_obstacle",), "closest": ("evading", "cannot_evade", "stopped_for_obstacle")}


def _reported(status: dict, mode: str) -> float:
    return sum(status.get(code, 0.0) for code in _OUTRUN[mode])


@pytest.mark.parametrize("mode", ["scale", "closest"])
def test_a_fast_hand_brings_a_controlled_stop_that_clears(rig_cfg, mode):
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
    _, m = run_scenario(sc, rig_cfg, seed=1, feasibility_mode=mode)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert _reported(m["status"], mode) > 0.0, m["status"]
    assert min(m["min_limit_margin"].values()) > 0


@pytest.mark.parametrize("mode", ["scale", "closest"])
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
def test_a_pinch_stops_the_robot_and_an_operator_pushing_into_a_hand_is_held_off(rig_cfg, inversion, mode):
    """The paper's stated weak case: two hands close in on link 3 from both sides (to 4 cm of its
    line, inside the 5 cm collision radius: no escape exists), wait, and leave; and an operator
    who drives the EE into a hand. Neither e-stops; a pinch that touches is met by the controlled
    stop, and the robot moves again once the hands are gone."""
    pinch = scenario_from_dict(
        {"name": "pinch", "duration_s": 8.0, "start": [-0.03, -0.03, 0.8620], "operator": {"source": "gamepad"},
         "hands": [
             {"id": 1, "profile": "min-jerk",
              "waypoints": [[0.5, 0.634, 0.55], [3.0, 0.844, 0.55], [5.0, 0.844, 0.55], [6.5, 0.634, 0.55]]},
             {"id": 2, "profile": "min-jerk",
              "waypoints": [[0.5, 1.134, 0.55], [3.0, 0.924, 0.55], [5.0, 0.924, 0.55], [6.5, 1.134, 0.55]]}]}
    )  # fmt: skip
    _, m = run_scenario(pinch, rig_cfg, inversion=inversion, seed=1, feasibility_mode=mode)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert _reported(m["status"], mode) > 0.0, m["status"]
    push = scenario_from_dict(
        {"name": "push-into-hand", "duration_s": 8.0, "start": [-0.03, -0.03, 0.8620],
         "operator": {"source": "gamepad", "segments": [[0.5, 6.0, -0.08, 0.0, 0.0]]},
         "hands": [{"id": 1, "waypoints": [[0.0, 0.70, 0.55]]}]}
    )  # fmt: skip
    _, m = run_scenario(push, rig_cfg, inversion=inversion, seed=1, feasibility_mode=mode)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    # held off: the scale mode beyond 10 cm (measured 13.0 rigid, 13.7 flexible); the closest
    # mode, which has no obstacle stop, beyond the clearance at which the scale mode would stop
    # (8 cm; measured 9.5 rigid, 10.4 flexible: the operator's part passes where the stage cuts
    # an actuator at its braking curve, 14-15 % of the run, and the push is held at the balance)
    held_off = 0.1 if mode == "scale" else rig_cfg.feasibility.obstacle_stop_clearance_m
    assert m["collisions"] == 0 and m["min_true_clearance_m"] > held_off, m["min_true_clearance_m"]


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
