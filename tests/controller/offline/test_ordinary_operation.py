"""Ordinary operation never e-stops (issue 12): full stick in every direction, held against the
ranges, reversed, from the middle and from an off-centre pose, gamepad-filtered and raw.

Each run, flexible and rigid inversion: no e-stop (so no limit-checker trip and no inversion
failure), no setpoint the rig refused, every measured actuator inside range x (1 - margin), and
the status says what shaped the command (the feasibility stage acted where the stick asked the
impossible).
"""

from __future__ import annotations

import pytest

from controller.offline.lockstep import run_scenario
from controller.offline.scenario import load_scenario

ORDINARY = ("ordinary-stick-x", "ordinary-stick-y", "ordinary-stick-theta", "ordinary-diagonal", "ordinary-mouse")
@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
@pytest.mark.parametrize("name", ORDINARY)
def test_ordinary_operation_never_e_stops(rig_cfg, name, inversion):
    sc = load_scenario(name, rig=rig_cfg)
    _, m = run_scenario(sc, rig_cfg, inversion=inversion, seed=1)
    assert m["estop"] is None, m["estop"]
    assert m["rig_refused"] is None, m["rig_refused"]
    assert min(m["min_limit_margin"].values()) > 0
    shaped = {k for k in m["status"] if k in ("position_limited", "velocity_scaled", "accel_limited", "braking")}
    assert shaped, m["status"]  # every one of these asks more than the robot can: the stage said so


@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
def test_hands_that_push_the_ee_in_y_are_met_without_an_e_stop(rig_cfg, inversion):
    """ordinary-hand-y: a hand settles on the EE from above, then one from below, while the
    operator strokes along x. The avoidance's push is in y, where slider a pays ~6x: slider a
    reaches its hard bound, so the stage limits the position and holds the robot where the
    hand wins; nothing touches (the 5 cm collision radius) and nothing e-stops."""
    sc = load_scenario("ordinary-hand-y", rig=rig_cfg)
    _, m = run_scenario(sc, rig_cfg, inversion=inversion, seed=1)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert m["collisions"] == 0, m["min_true_clearance_m"]
    assert min(m["min_limit_margin"].values()) > 0
    assert m["status"].get("avoiding", 0.0) + m["status"].get("stopped_for_obstacle", 0.0) > 0.0, m["status"]
