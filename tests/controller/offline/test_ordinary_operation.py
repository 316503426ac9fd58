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
