"""Live parameters without a bus: specs describe every parameter, check applies nothing, filter
and braking changes keep the signals continuous, refusals change nothing."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.avoidance import load_preset
from controller.control.pipeline import Pipeline
from controller.control.weights import load_default_weights
from controller.runtime.params import ParamStore


@pytest.fixture()
def store(rig_cfg):
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights())
    return ParamStore(pipe, lambda: True)


def test_every_parameter_has_a_spec_and_its_value_lies_in_range(store):
    values, specs = store.snapshot(), store.specs()
    assert set(values) == set(specs)
    for name, spec in specs.items():
        v = values[name]
        if spec.kind == "float":
            assert spec.minimum <= v <= spec.maximum, name
        elif spec.kind == "floats":
            assert all(spec.minimum <= x <= spec.maximum for x in v), name
        elif spec.kind == "choice":
            assert str(v) in spec.choices, name


def test_check_reports_the_zero_dynamics_and_applies_nothing(store):
    before = store.snapshot()
    errors, zd = store.request({"redefinition.weights": [1.0, 1.0, 1.0, 1.0]}, check=True)
    assert "redefinition.weights" in errors and "not minimum phase" in errors["redefinition.weights"]
    assert zd is not None and not zd.minimum_phase and zd.max_real_part > 0  # the true EE (docs/rig.md)
    errors, zd = store.request({"redefinition.weights": [0.9, 1.1, 0.8, 0.5]}, check=True)
    assert errors == {} and zd.minimum_phase and zd.max_real_part < 0
    store.apply_pending()
    assert store.snapshot() == before


def test_out_of_range_values_are_refused_per_field_and_nothing_changes(store):
    before = store.snapshot()
    errors, _ = store.request(
        {"filters.desired_cutoff_hz": 900.0, "braking.a.h": 0.5, "avoidance.rho_m": 0.3, "braking.q.h": 1.0}
    )
    assert set(errors) == {"filters.desired_cutoff_hz", "braking.a.h", "braking.q.h"}
    store.apply_pending()
    assert store.snapshot() == before


@pytest.mark.parametrize("fused", [False, True])
def test_filter_change_mid_motion_keeps_the_desired_velocity_continuous(store, fused):
    """Both the block-by-block step and the fused 1 kHz step see the new cut-offs, without a jump."""
    pipe = store.pipeline
    u = np.array([0.05, 0.0, 0.0])
    no_hands = np.zeros((0, 3))
    prev, jumps = None, []
    for k in range(400):
        if k == 200:
            assert store.request({"filters.desired_cutoff_hz": 10.0, "filters.return_a_f_per_s": -3.0})[0] == {}
            store.apply_pending()
        if fused:
            pipe.step_into(u, "gamepad", no_hands)
            yd = pipe.output().yd_d
        else:
            yd = pipe.step(u, "gamepad", no_hands).yd_d
        if prev is not None:
            jumps.append(np.max(np.abs(yd - prev)))
        prev = yd
    # the per-step change of y_d' is bounded by what the 1.4 Hz-filtered input makes anyway
    # (<< 1 mm/s per step at 5 cm/s); a reset filter state would jump by the whole velocity
    assert max(jumps) < 1e-3
    assert store.snapshot()["filters.desired_cutoff_hz"] == 10.0
    # the new cut-offs are the ones in force
    assert pipe._desired.cutoff_hz == 10.0 and pipe.avoidance._lp.cutoff_hz == store.snapshot()[
        "filters.distance_cutoff_hz"
    ]


@pytest.mark.parametrize("fused", [False, True])
def test_braking_change_reaches_the_step(store, fused):
    """A braking onset moved inside the current position brakes the very next step."""
    pipe = store.pipeline
    pipe.reset(np.array([0.1, 0.0, 0.0]))  # slider a at 0.1 m, f(0.1) = 0.98 with docs/rig.md's h = 0.15
    assert store.request({"braking.a.h": 0.05, "braking.a.r": 200.0})[0] == {}
    store.apply_pending()
    if fused:
        pipe.step_into(np.zeros(3), "gamepad", np.zeros((0, 3)))
        f_a = pipe.output().braking[0]
    else:
        f_a = pipe.step(np.zeros(3), "gamepad", np.zeros((0, 3))).braking[0]
    assert f_a == pytest.approx(1.0 / (1.0 + np.exp(200.0 * (0.1 - 0.05))), rel=1e-12)  # eq. (1)


def test_braking_change_is_applied(store):
    assert store.request({"braking.a.h": 0.12, "braking.a.r": 150.0})[0] == {}
    store.apply_pending()
    h, r = store.pipeline.braking_hr
    assert h[0] == 0.12 and r[0] == 150.0


def test_the_feasibility_stage_switches_live(store):
    assert store.snapshot()["feasibility.enabled"] is True
    refused = store.request({"feasibility.enabled": "no"})[0]
    assert refused == {"feasibility.enabled": "expected true or false, got 'no'"}
    assert store.request({"feasibility.enabled": False})[0] == {}
    store.apply_pending()
    assert store.pipeline.feasibility_on is False and store.snapshot()["feasibility.enabled"] is False
