"""Scenario files, the lockstep runner and limit braking (the avoidance claims: test_scenario_claims.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from controller.offline.lockstep import run_scenario
from controller.offline.scenario import load_scenario, scenario_from_dict
from rigsim.errors import ConfigError


@pytest.fixture(scope="module")
def limit_runs(rig_cfg):
    sc = load_scenario("limit-braking")
    return {
        # without braking: the paper's pipeline as it is (no feasibility stage), eq. 1's own effect
        (inv, brake): run_scenario(sc, rig_cfg, inversion=inv, braking=brake, feasibility=brake)
        for inv, brake in (("flexible", True), ("flexible", False), ("rigid", True))
    }


@pytest.mark.slow
def test_limit_braking_keeps_every_actuator_inside_its_range(limit_runs):
    run, m = limit_runs[("flexible", True)]
    margins = m["min_limit_margin"]
    assert min(margins["a_m"], margins["b_m"], margins["gamma_rad"]) > 0
    assert m["min_braking_factor"] < 0.1  # braking really acted
    assert m["estop"] is None and m["rig_refused"] is None
    # without braking the same input drives an actuator to (or beyond) its limit
    _, m_free = limit_runs[("flexible", False)]
    free = m_free["min_limit_margin"]
    assert min(free["a_m"], free["b_m"], free["gamma_rad"]) <= 0 or m_free["estop"] is not None


@pytest.mark.slow
def test_braking_does_not_distort_the_direction(limit_runs):
    """b_Pi multiplies all three components: braked and unbraked desired velocities are parallel
    (angle < 1e-9 rad) at every step where they are not zero."""
    run, _ = limit_runs[("flexible", True)]
    u, b = run.yd_unbraked, run.yd_braked
    nu, nb = np.linalg.norm(u, axis=1), np.linalg.norm(b, axis=1)
    moving = (nu > 1e-9) & (nb > 1e-12)
    cos = np.sum(u[moving] * b[moving], axis=1) / (nu[moving] * nb[moving])
    assert np.all(np.arccos(np.clip(cos, -1.0, 1.0)) < 1e-9)


@pytest.mark.slow
def test_limit_braking_rigid_errs_at_least_five_times_more(limit_runs):
    flex = limit_runs[("flexible", True)][1]["max_tracking_error_m"]
    rigid = limit_runs[("rigid", True)][1]["max_tracking_error_m"]
    assert rigid >= 5 * flex


def test_scenario_files_are_validated():
    base = {"name": "x", "duration_s": 1.0}
    assert scenario_from_dict(base).duration_s == 1.0
    with pytest.raises(ConfigError, match="duration_s"):
        scenario_from_dict({**base, "duration_s": -1})
    with pytest.raises(ConfigError, match="operator.segments"):
        scenario_from_dict({**base, "operator": {"segments": [[0, 1, 0.1]]}})
    with pytest.raises(ConfigError, match="operator.source"):
        scenario_from_dict({**base, "operator": {"source": "joystick"}})
    with pytest.raises(ConfigError, match=r"hands\[0\].waypoints"):
        scenario_from_dict({**base, "hands": [{"waypoints": [[1.0, 0, 0], [0.5, 0, 0]]}]})
    with pytest.raises(ConfigError, match=r"hands\[0\].profile"):
        scenario_from_dict({**base, "hands": [{"waypoints": [[0.0, 0, 0]], "profile": "cubic"}]})
    with pytest.raises(ConfigError, match="no scenario"):
        load_scenario("no-such-scenario")


@pytest.mark.slow
def test_cli_prints_the_metrics_as_json():
    out = subprocess.run(
        [sys.executable, "-m", "controller.cli", "scenario", "limit-braking", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    ).stdout
    data = json.loads(out)
    for key in (
        "max_tracking_error_m",
        "rms_tracking_error_m",
        "min_critical_distance_m",
        "min_limit_margin",
        "min_braking_factor",
        "residual_oscillation_m",
        "collisions",
        "sim_time_s",
        "wall_time_s",
        "estop",
        "rig_refused",
        "limit_checker",
        "status",
        "round_deviation_m",
        "max_ee_displacement_m",
        "ee_motion_normal_to_along_ratio",
        "final_ee_speed_m_per_s",
    ):
        assert key in data


def test_plots_are_written(rig_cfg, tmp_path):
    from controller.offline.plots import write_plots

    sc = scenario_from_dict(
        {
            "name": "short",
            "duration_s": 0.6,
            "operator": {"source": "gamepad", "segments": [[0.1, 0.5, 0.05, 0.0, 0.0]]},
            "hands": [{"id": 1, "waypoints": [[0.0, 1.6, 0.9]]}],
        }
    )
    run, _ = run_scenario(sc, rig_cfg)
    paths = write_plots(run, rig_cfg, tmp_path, "short")
    assert {p.name for p in paths} == {
        "path.png",
        "tracking_error.png",
        "critical_distance.png",
        "actuators.png",
        "braking.png",
    }
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
