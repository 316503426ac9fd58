"""The rig description: ``assets/rig.toml`` loaded into frozen, validated dataclasses.

Every field declares its allowed range; :func:`load_rig_config` refuses a file with a missing,
unknown, mistyped, non-finite or out-of-range value and names the dotted key, the value and the
range (:class:`~rigsim.errors.ConfigError`). Units are SI and are spelled in the key names.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, get_type_hints

from rigsim.errors import ConfigError

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
DEFAULT_RIG_TOML = ASSETS_DIR / "rig.toml"

# The simulated rig integrates friction apart (rigsim.dynamics.friction_step): explicit Euler
# sub-steps of h_f = period / (substeps * friction_substeps). A smoothed Coulomb friction
# F_c tanh(v / v_s) + c v acts like a damper of slope F_c / v_s + c near v = 0; on a joint whose
# effective inertia is at least J_min, one actuator's sub-step ratio is h_f (F_c / v_s + c) / J_min.
# The three actuators' ratios sum to a bound of the coupled friction eigenvalue (the trace of
# h_f D^1/2 G D^1/2), which must stay within forward Euler's bound 2: each is held to <= 2/3.
_FRICTION_SUBSTEP_RATIO_MAX = 2.0 / 3.0


def _num(lo: float, hi: float, *, lo_open: bool = False, integer: bool = False) -> Any:
    """A required numeric field with its allowed closed range [lo, hi] (lo open if asked)."""
    return field(metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "integer": integer})


def _floats(lo: float, hi: float, min_len: int, max_len: int) -> Any:
    return field(metadata={"lo": lo, "hi": hi, "min_len": min_len, "max_len": max_len})


@dataclass(frozen=True)
class Geometry:
    slider_b_offset_m: float = _num(0.0, 5.0, lo_open=True)
    link1_length_m: float = _num(0.0, 5.0, lo_open=True)
    link21_length_m: float = _num(0.0, 5.0, lo_open=True)
    link22_length_m: float = _num(0.0, 5.0, lo_open=True)
    link3_length_m: float = _num(0.0, 5.0, lo_open=True)
    o2_side: int = _num(-1, 1, integer=True)


@dataclass(frozen=True)
class Material:
    density_kg_m3: float = _num(0.0, 30000.0, lo_open=True)
    poisson_ratio: float = _num(0.0, 0.5)
    sheet_height_m: float = _num(0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class LinkSection:
    thickness_m: float = _num(0.0, 0.1, lo_open=True)
    youngs_modulus_pa: float = _num(1e6, 1e13)
    elements: int = _num(1, 2000, integer=True)


@dataclass(frozen=True)
class Links:
    link1: LinkSection
    link21: LinkSection
    link22: LinkSection
    link3: LinkSection


@dataclass(frozen=True)
class Masses:
    slider_carriage_kg: float = _num(0.0, 100.0, lo_open=True)
    bearing_b_kg: float = _num(0.0, 10.0)
    bearing_o2_kg: float = _num(0.0, 10.0)
    motor_stator_kg: float = _num(0.0, 50.0)
    motor_rotor_kgm2: float = _num(0.0, 1.0)
    gripper_kg: float = _num(0.0, 10.0)
    gripper_kgm2: float = _num(0.0, 1.0)


@dataclass(frozen=True)
class Modes:
    damping_ratio: float = _num(0.0, 1.0)
    controller_link2: int = _num(1, 4, integer=True)
    controller_link3: int = _num(1, 4, integer=True)
    simulator_link2: int = _num(1, 4, integer=True)
    simulator_link3: int = _num(1, 4, integer=True)


@dataclass(frozen=True)
class SliderActuator:
    range_m: float = _num(0.0, 2.0, lo_open=True)
    braking_h_m: float = _num(0.0, 2.0, lo_open=True)
    braking_r_per_m: float = _num(0.0, 1e4, lo_open=True)
    motor_constant_n_per_a: float = _num(0.0, 1e4, lo_open=True)
    current_max_a: float = _num(0.0, 1e3, lo_open=True)
    kp_per_s: float = _num(0.0, 1e4, lo_open=True)
    kv_a_s_per_m: float = _num(0.0, 1e5, lo_open=True)
    ki_a_per_m: float = _num(0.0, 1e7)
    coulomb_n: float = _num(0.0, 1e3)
    viscous_n_s_per_m: float = _num(0.0, 1e4)
    coulomb_smoothing_m_per_s: float = _num(0.0, 1.0, lo_open=True)
    encoder_resolution_m: float = _num(0.0, 1e-2, lo_open=True)
    velocity_filter_hz: float = _num(1.0, 1e5)


@dataclass(frozen=True)
class RotaryActuator:
    range_rad: float = _num(0.0, 3.1, lo_open=True)
    braking_h_rad: float = _num(0.0, 3.1, lo_open=True)
    braking_r_per_rad: float = _num(0.0, 1e4, lo_open=True)
    motor_constant_nm_per_a: float = _num(0.0, 1e3, lo_open=True)
    current_max_a: float = _num(0.0, 1e3, lo_open=True)
    kp_per_s: float = _num(0.0, 1e4, lo_open=True)
    kv_a_s_per_rad: float = _num(0.0, 1e4, lo_open=True)
    ki_a_per_rad: float = _num(0.0, 1e6)
    coulomb_nm: float = _num(0.0, 1e2)
    viscous_nm_s_per_rad: float = _num(0.0, 1e2)
    coulomb_smoothing_rad_per_s: float = _num(0.0, 10.0, lo_open=True)
    drive_inertia_kgm2: float = _num(0.0, 1.0)
    encoder_counts_per_rev: int = _num(4, 2**32, integer=True)
    velocity_filter_hz: float = _num(1.0, 1e5)


@dataclass(frozen=True)
class Actuators:
    a: SliderActuator
    b: SliderActuator
    gamma: RotaryActuator

    @property
    def ranges(self) -> tuple[float, float, float]:
        """Each actuator's range +- from its middle position [m, m, rad], in the order (a, b, gamma)."""
        return (self.a.range_m, self.b.range_m, self.gamma.range_rad)


@dataclass(frozen=True)
class Sensors:
    alpha_encoder_counts_per_rev: int = _num(4, 2**32, integer=True)
    strain_gauge_link2_x_m: float = _num(-5.0, 5.0)
    strain_gauge_link3_x_m: float = _num(0.0, 5.0)
    strain_noise: float = _num(0.0, 1e-2)
    camera_rate_hz: float = _num(1.0, 1e4)
    camera_delay_s: float = _num(0.0, 1.0)
    camera_ee_noise_m: float = _num(0.0, 0.1)
    camera_ee_noise_rad: float = _num(0.0, 1.0)
    camera_hand_noise_m: float = _num(0.0, 0.1)


@dataclass(frozen=True)
class Limits:
    range_margin: float = _num(0.0, 0.5)
    strain_max: float = _num(0.0, 0.1, lo_open=True)
    slider_speed_max_m_per_s: float = _num(0.0, 100.0, lo_open=True)
    rotary_speed_max_rad_per_s: float = _num(0.0, 1000.0, lo_open=True)


@dataclass(frozen=True)
class Simulation:
    servo_rate_hz: float = _num(100.0, 100000.0)
    substeps: int = _num(1, 100, integer=True)
    friction_substeps: int = _num(1, 1000, integer=True)
    setpoint_speed_max_m_per_s: float = _num(0.0, 100.0, lo_open=True)
    setpoint_speed_max_rad_per_s: float = _num(0.0, 1000.0, lo_open=True)
    seed: int = _num(0, 2**63 - 1, integer=True)


@dataclass(frozen=True)
class Feasibility:
    """The controller's feasibility stage (controller/control/feasibility.py): its limits are
    ``speed_fraction`` of the limit checker's speeds and the acceleration limits below, each
    divided by ``flexible_allowance`` (the flexible inversion's measured peak actuator speed over
    the rigid mapping's); its hard position bound is range x (1 - margin - guard fraction). The
    obstacle stop holds the command at zero while a hand is closer than the stop clearance and
    still approaching faster than the approach speed; it resumes once the hand recedes or is
    beyond the resume clearance (controller/control/feasibility.py: obstacle_hold)."""

    speed_fraction: float = _num(0.05, 1.0)
    slider_accel_max_m_per_s2: float = _num(0.0, 1000.0, lo_open=True)
    rotary_accel_max_rad_per_s2: float = _num(0.0, 10000.0, lo_open=True)
    position_guard_fraction: float = _num(0.0, 0.5)
    flexible_allowance: float = _num(1.0, 10.0)
    ee_accel_max_m_per_s2: float = _num(0.0, 100.0, lo_open=True)
    ee_angular_accel_max_rad_per_s2: float = _num(0.0, 1000.0, lo_open=True)
    obstacle_stop_clearance_m: float = _num(0.0, 1.0)
    obstacle_resume_clearance_m: float = _num(0.0, 2.0)
    obstacle_approach_speed_m_per_s: float = _num(0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class ControlPoints:
    link3_positions_m: tuple[float, ...] = _floats(0.0, 5.0, 1, 64)
    collision_radius_m: float = _num(0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class RigConfig:
    """The whole rig description (docs/rig.md); see ``assets/rig.toml`` for every key's meaning."""

    name: str
    geometry: Geometry
    material: Material
    links: Links
    masses: Masses
    modes: Modes
    actuators: Actuators
    sensors: Sensors
    limits: Limits
    feasibility: Feasibility
    simulation: Simulation
    control_points: ControlPoints

    @property
    def servo_period_s(self) -> float:
        return 1.0 / self.simulation.servo_rate_hz


def _range_text(meta: Mapping[str, Any]) -> str:
    left = "(" if meta.get("lo_open") else "["
    kind = "integer" if meta.get("integer") else "number"
    return f"{kind} in {left}{meta['lo']:g}, {meta['hi']:g}]"


def _check_number(value: Any, meta: Mapping[str, Any], key: str, source: str) -> float | int:
    expected = _range_text(meta)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"expected a {expected}, got {value!r}", source)
    if meta.get("integer") and not isinstance(value, int):
        raise ConfigError(key, f"expected an {expected}, got {value!r}", source)
    if not math.isfinite(value):
        raise ConfigError(key, f"expected a finite {expected}, got {value!r}", source)
    lo, hi = meta["lo"], meta["hi"]
    if value < lo or value > hi or (meta.get("lo_open") and value == lo):
        raise ConfigError(key, f"{value!r} is out of range: expected a {expected}", source)
    return int(value) if meta.get("integer") else float(value)


def _build(cls: type, table: Any, prefix: str, source: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(prefix or "<root>", f"expected a table, got {table!r}", source)
    hints = get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for extra in sorted(set(table) - known):
        raise ConfigError(f"{prefix}{extra}", f"unknown key (known: {', '.join(sorted(known))})", source)
    values: dict[str, Any] = {}
    for f in fields(cls):
        key = f"{prefix}{f.name}"
        if f.name not in table:
            what = _range_text(f.metadata) if "lo" in f.metadata else f"a {hints[f.name]}"
            raise ConfigError(key, f"missing (expected {what})", source)
        raw = table[f.name]
        hint = hints[f.name]
        if isinstance(hint, type) and is_dataclass(hint):
            values[f.name] = _build(hint, raw, key + ".", source)
        elif hint is str:
            if not isinstance(raw, str) or not raw:
                raise ConfigError(key, f"expected a non-empty string, got {raw!r}", source)
            values[f.name] = raw
        elif "min_len" in f.metadata:
            meta = f.metadata
            if not isinstance(raw, list) or not meta["min_len"] <= len(raw) <= meta["max_len"]:
                raise ConfigError(
                    key, f"expected a list of {meta['min_len']}..{meta['max_len']} numbers, got {raw!r}", source
                )
            values[f.name] = tuple(float(_check_number(v, meta, f"{key}[{i}]", source)) for i, v in enumerate(raw))
        else:
            values[f.name] = _check_number(raw, f.metadata, key, source)
    return cls(**values)


def _cross_checks(cfg: RigConfig, source: str) -> None:
    """Rules that span several keys; each names the key to fix."""
    g = cfg.geometry
    if g.o2_side == 0:
        raise ConfigError("geometry.o2_side", "must be -1 or +1 (sign of O2's y)", source)
    for name in ("a", "b"):
        act: SliderActuator = getattr(cfg.actuators, name)
        if act.braking_h_m >= act.range_m:
            raise ConfigError(
                f"actuators.{name}.braking_h_m",
                f"{act.braking_h_m!r} must be below range_m = {act.range_m!r} (braking must start inside the range)",
                source,
            )
    rot = cfg.actuators.gamma
    if rot.braking_h_rad >= rot.range_rad:
        raise ConfigError(
            "actuators.gamma.braking_h_rad",
            f"{rot.braking_h_rad!r} must be below range_rad = {rot.range_rad!r}",
            source,
        )
    _check_friction_substeps(cfg, source)
    if not -g.link21_length_m <= cfg.sensors.strain_gauge_link2_x_m <= g.link22_length_m:
        raise ConfigError(
            "sensors.strain_gauge_link2_x_m",
            f"must lie on link 2, in [{-g.link21_length_m:g}, {g.link22_length_m:g}] m",
            source,
        )
    if cfg.sensors.strain_gauge_link3_x_m > g.link3_length_m:
        raise ConfigError(
            "sensors.strain_gauge_link3_x_m", f"must lie on link 3, in [0, {g.link3_length_m:g}] m", source
        )
    for i, x in enumerate(cfg.control_points.link3_positions_m):
        if x > g.link3_length_m + 1e-12:
            raise ConfigError(
                f"control_points.link3_positions_m[{i}]",
                f"{x!r} is beyond link 3's length {g.link3_length_m:g} m",
                source,
            )


def _check_friction_substeps(cfg: RigConfig, source: str) -> None:
    """Every actuator's friction sub-step ratio h_f (F_c / v_s + c) / J_min <= 2/3 (see the
    constant's note); J_min: the slider carriage, or the rotor plus the drive's reflected inertia
    (lower bounds of what the joints carry)."""
    sim = cfg.simulation
    h_f = cfg.servo_period_s / (sim.substeps * sim.friction_substeps)
    act = cfg.actuators
    rows = [
        ("a", act.a.coulomb_n, act.a.coulomb_smoothing_m_per_s, act.a.viscous_n_s_per_m, "m_per_s",
         cfg.masses.slider_carriage_kg),
        ("b", act.b.coulomb_n, act.b.coulomb_smoothing_m_per_s, act.b.viscous_n_s_per_m, "m_per_s",
         cfg.masses.slider_carriage_kg),
        ("gamma", act.gamma.coulomb_nm, act.gamma.coulomb_smoothing_rad_per_s, act.gamma.viscous_nm_s_per_rad,
         "rad_per_s", cfg.masses.motor_rotor_kgm2 + act.gamma.drive_inertia_kgm2),
    ]
    for name, coulomb, smooth, viscous, unit, inertia in rows:
        ratio = math.inf if inertia <= 0.0 else h_f * (coulomb / smooth + viscous) / inertia
        if ratio > _FRICTION_SUBSTEP_RATIO_MAX:
            raise ConfigError(
                f"actuators.{name}.coulomb_smoothing_{unit}",
                f"friction slope (coulomb / smoothing + viscous) * friction step {h_f:.3g} s / inertia {inertia:.3g} "
                f"= {ratio:.3g} > {_FRICTION_SUBSTEP_RATIO_MAX:.3g} makes the friction integrator unstable: raise "
                "the smoothing, simulation.friction_substeps or simulation.substeps",
                source,
            )


def read_named_toml(name_or_path: str | Path, directory: Path, kind: str) -> tuple[dict[str, Any], str]:
    """Parse ``directory/NAME.toml`` (a bare name) or a path; errors name the known files.

    Returns (data, source path) for messages; ``kind`` ("preset", "scenario") is used in them.
    """
    p = Path(name_or_path)
    if not p.suffix:
        p = directory / f"{name_or_path}.toml"
    try:
        return tomllib.loads(p.read_text(encoding="utf-8")), str(p)
    except FileNotFoundError as exc:
        known = sorted(x.stem for x in directory.glob("*.toml"))
        raise ConfigError(f"<{kind}>", f"no {kind} {str(name_or_path)!r} (known: {known})", str(p)) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"<{kind}>", f"not valid TOML: {exc}", str(p)) from exc


def rig_config_from_dict(data: dict[str, Any], source: str = "<dict>") -> RigConfig:
    """Build and validate a :class:`RigConfig` from a parsed TOML table."""
    cfg = _build(RigConfig, data, "", source)
    _cross_checks(cfg, source)
    return cfg


def load_rig_config(path: str | Path | None = None) -> RigConfig:
    """Load ``assets/rig.toml`` (or ``path``) and validate every key."""
    p = Path(path) if path is not None else DEFAULT_RIG_TOML
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError("<file>", f"no such file: {p}", str(p)) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("<file>", f"not valid TOML: {exc}", str(p)) from exc
    return rig_config_from_dict(data, str(p))
