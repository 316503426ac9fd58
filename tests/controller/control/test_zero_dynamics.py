"""Zero dynamics: the paper's finite-difference check against the exact reduced form; the verdicts
for the end-effector output, Table 1 and the default weights (docs/rig.md's independent check)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from controller.control.inversion import FlexibleInversion
from controller.control.weights import END_EFFECTOR, TABLE_1, load_default_weights
from controller.control.zero_dynamics import exact_zero_dynamics, finite_difference_zero_dynamics, pose_grid


@pytest.fixture(scope="module")
def inv(rig_cfg) -> FlexibleInversion:
    return FlexibleInversion(rig_cfg, END_EFFECTOR)


def test_end_effector_output_is_non_minimum_phase(inv):
    inv.set_weights(END_EFFECTOR)
    zd = finite_difference_zero_dynamics(inv)
    assert not zd.minimum_phase
    real_positive = [z for z in zd.eigenvalues if z.real > 0]
    assert any(abs(z.imag) < 1e-6 for z in real_positive)  # a real, positive zero (paper, docs/rig.md)


def test_table_1_is_not_minimum_phase_on_our_rig(inv):
    inv.set_weights(TABLE_1)
    zd = finite_difference_zero_dynamics(inv)
    assert not zd.minimum_phase
    unstable = [z for z in zd.eigenvalues if z.real > 0]
    assert unstable and all(abs(z.imag) > 1.0 for z in unstable)  # a complex pair (docs/rig.md)


def test_default_weights_are_minimum_phase_on_the_whole_pose_grid(inv, rig_cfg):
    inv.set_weights(load_default_weights())
    for pose in pose_grid(rig_cfg):
        zd = exact_zero_dynamics(inv, pose)
        assert zd.minimum_phase, (pose, zd.eigenvalues)
    # and with the paper's own procedure at the middle pose and the gamma extremes
    for pose in [(0.0, 0.0, 0.0), (0.0, 0.0, -1.44), (0.0, 0.0, 1.44)]:
        assert finite_difference_zero_dynamics(inv, pose).minimum_phase


@pytest.mark.parametrize("weights", [END_EFFECTOR, TABLE_1])
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.1, -0.05, 0.8)])
def test_finite_differences_agree_with_the_exact_reduced_form(inv, weights, pose):
    """Both linearise the same ODE; the FD Jacobian is accurate to ~1e-10 relative (eps = 1e-6),
    so the eigenvalues (well separated, |lambda| ~ 10..100 1/s) agree to ~1e-7 relative; the
    dropped eigenvalues are zero to FD noise."""
    inv.set_weights(weights)
    fd = finite_difference_zero_dynamics(inv, pose)
    ex = exact_zero_dynamics(inv, pose)
    np.testing.assert_allclose(fd.eigenvalues, ex.eigenvalues, rtol=1e-6, atol=1e-6)
    assert np.max(np.abs(fd.dropped)) < 1e-6


def test_cli_prints_the_verdict_as_json():
    out = subprocess.run(
        [sys.executable, "-m", "controller.cli", "zero-dynamics", "--weights", "1", "1", "1", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    data = json.loads(out)
    assert data["minimum_phase"] is False
    assert data["max_real_part"] > 0
    assert all(len(pair) == 2 for pair in data["eigenvalues"])
