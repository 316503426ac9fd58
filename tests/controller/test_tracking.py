"""Flexible versus rigid inversion on the simulated rig: the paper's central claim."""

from __future__ import annotations

import numpy as np
import pytest

from controller.inversion import FlexibleInversion, RigidInversion
from controller.tracking import quintic_trajectory, track
from controller.weights import load_default_weights
from rigsim.simulator import RigSim, SimOptions

FAST_MOVE = np.array([-0.10, 0.0, 0.0])  # 10 cm in 0.5 s: peak acceleration 2.3 m/s^2, bends the links
FAST_MOVE_S = 0.5


@pytest.mark.slow
def test_rigid_inversion_errs_and_rings_at_least_five_times_more(rig_cfg):
    """Default simulator (2+2 modes, servos, friction; noise off so that the oscillation
    measure is not the camera's): the controller's 1+1-mode flexible inversion against the rigid
    one. Measured on this rig: max EE error ratio about 25, residual oscillation ratio about 80."""
    runs = {}
    for name, inv in (
        ("flexible", FlexibleInversion(rig_cfg, load_default_weights())),
        ("rigid", RigidInversion(rig_cfg)),
    ):
        rig = RigSim(rig_cfg, SimOptions(noise=False))
        runs[name] = track(inv, rig, lambda y0: quintic_trajectory(y0, FAST_MOVE, FAST_MOVE_S), FAST_MOVE_S + 2.0)
    flex, rigid = runs["flexible"], runs["rigid"]
    assert rigid.max_ee_error_m() >= 5 * flex.max_ee_error_m()
    assert rigid.residual_oscillation_m() >= 5 * flex.residual_oscillation_m()
    assert flex.max_ee_error_m() < 0.01  # and the flexible one really tracks: within 1 cm
