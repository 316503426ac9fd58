"""rig.toml: every docs/rig.md number present; bad files refused with the key, the value and the range."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from rigsim.config import DEFAULT_RIG_TOML, load_rig_config, rig_config_from_dict
from rigsim.errors import ConfigError


def _raw() -> dict:
    return tomllib.loads(DEFAULT_RIG_TOML.read_text())


def test_default_file_holds_rig_md_numbers():
    cfg = load_rig_config()
    g, m, a, b, c = cfg.geometry, cfg.masses, cfg.actuators.a, cfg.actuators.b, cfg.actuators.gamma
    assert (g.slider_b_offset_m, g.link1_length_m, g.link21_length_m, g.link22_length_m, g.link3_length_m) == (
        0.61,
        0.42,
        0.60,
        0.40,
        0.476,
    )
    assert (cfg.links.link21.thickness_m, cfg.links.link22.thickness_m, cfg.links.link3.thickness_m) == (
        0.002,
        0.006,
        0.001,
    )
    assert (cfg.links.link21.elements, cfg.links.link22.elements, cfg.links.link3.elements) == (60, 40, 100)
    assert (m.slider_carriage_kg, m.bearing_b_kg, m.bearing_o2_kg, m.motor_stator_kg) == (2.0, 0.1, 0.05, 0.8)
    assert (m.motor_rotor_kgm2, m.gripper_kg, m.gripper_kgm2) == (1e-4, 0.15, 2e-4)
    assert (a.range_m, a.braking_h_m, a.braking_r_per_m) == (0.20, 0.15, 80.0)
    assert (b.range_m, b.braking_h_m, b.braking_r_per_m) == (0.12, 0.085, 130.0)
    assert (c.range_rad, c.braking_h_rad, c.braking_r_per_rad) == (1.6, 1.3, 14.0)
    assert (a.motor_constant_n_per_a, c.motor_constant_nm_per_a, a.current_max_a) == (50.0, 0.5, 10.0)
    assert (a.coulomb_n, a.viscous_n_s_per_m, c.coulomb_nm, c.viscous_nm_s_per_rad) == (5.0, 20.0, 0.1, 0.05)
    s = cfg.sensors
    assert (s.camera_rate_hz, s.camera_delay_s, s.camera_ee_noise_m, s.camera_ee_noise_rad) == (
        360.0,
        0.003,
        2e-4,
        2e-3,
    )
    assert s.camera_hand_noise_m == 5e-4 and s.strain_noise == 1e-6
    assert c.encoder_counts_per_rev == 2**17 and a.encoder_resolution_m == 1e-6
    assert cfg.limits.strain_max == 2e-3 and cfg.modes.damping_ratio == 0.01
    assert cfg.control_points.link3_positions_m[0] == pytest.approx(g.link3_length_m)
    assert cfg.control_points.collision_radius_m == 0.05


@pytest.mark.parametrize(
    ("path", "value", "expect"),
    [
        (("actuators", "a", "range_m"), -0.2, "actuators.a.range_m: -0.2 is out of range"),
        (("actuators", "gamma", "kp_per_s"), "fast", "actuators.gamma.kp_per_s: expected a number"),
        (("links", "link3", "elements"), 10.5, "links.link3.elements: expected an integer"),
        (("material", "density_kg_m3"), math.nan, "material.density_kg_m3: expected a finite number"),
        (("sensors", "camera_rate_hz"), math.inf, "sensors.camera_rate_hz: expected a finite number"),
        (("actuators", "b", "braking_h_m"), 0.2, "actuators.b.braking_h_m: 0.2 must be below range_m"),
        (("masses", "gripper_kg"), True, "masses.gripper_kg: expected a number"),
        (("control_points", "link3_positions_m"), [0.5, 0.6], "control_points.link3_positions_m[0]"),
    ],
)
def test_invalid_values_name_the_key_and_range(path, value, expect):
    data = _raw()
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(ConfigError) as err:
        rig_config_from_dict(data)
    assert expect in str(err.value)
    assert err.value.key.startswith(".".join(path))


def test_missing_key_names_it_and_the_expected_range():
    data = _raw()
    del data["actuators"]["a"]["range_m"]
    with pytest.raises(ConfigError, match=r"actuators\.a\.range_m: missing \(expected number in \(0, 2\]\)"):
        rig_config_from_dict(data)


def test_unknown_key_is_refused():
    data = _raw()
    data["geometry"]["link4_length_m"] = 1.0
    with pytest.raises(ConfigError, match=r"geometry\.link4_length_m: unknown key"):
        rig_config_from_dict(data)


def test_unstable_friction_smoothing_is_refused():
    data = _raw()
    data["actuators"]["a"]["coulomb_smoothing_m_per_s"] = 1e-5  # slope 5e5 N s/m: RK4 at 1 ms blows up
    with pytest.raises(ConfigError, match="coulomb_smoothing_m_per_s"):
        rig_config_from_dict(data)


def test_unreadable_files(tmp_path: Path):
    with pytest.raises(ConfigError, match="no such file"):
        load_rig_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_rig_config(bad)


def test_cli_refuses_a_bad_rig_file_before_starting(tmp_path: Path):
    text = DEFAULT_RIG_TOML.read_text().replace("range_m = 0.20", "range_m = 7.0", 1)
    bad = tmp_path / "rig.toml"
    bad.write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "modes", "--rig", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "actuators.a.range_m: 7.0 is out of range" in proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("gamma", "coulomb_smoothing_rad_per_s", 1e-4),  # slope 1000 N m s/rad on the joint
        ("gamma", "drive_inertia_kgm2", 0.0),  # the hub alone (1e-4 kg m^2): ratio 10
        ("b", "coulomb_smoothing_m_per_s", 1e-5),
    ],
)
def test_every_actuator_friction_slope_is_checked(section: str, key: str, value: float):
    """Each actuator's friction sub-step ratio h_f (F_c / v_s + c) / J_min <= 2/3 (config.py),
    gamma's too (issue 14: only the sliders were checked); the error names the actuator's key."""
    data = _raw()
    data["actuators"][section][key] = value
    with pytest.raises(ConfigError, match=rf"actuators\.{section}\.coulomb_smoothing_.*friction integrator unstable"):
        rig_config_from_dict(data)


def test_friction_substeps_restore_a_stiff_friction():
    """The same stiff gamma friction passes with enough friction sub-steps (and fails with one)."""
    data = _raw()
    data["actuators"]["gamma"]["coulomb_smoothing_rad_per_s"] = 1e-3  # ratio 3.8 at 10 sub-steps
    with pytest.raises(ConfigError, match="simulation.friction_substeps"):
        rig_config_from_dict(data)
    data["simulation"]["friction_substeps"] = 60
    assert rig_config_from_dict(data).simulation.friction_substeps == 60
