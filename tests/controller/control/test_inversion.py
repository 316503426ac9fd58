"""Flexible and rigid inversion: exactness along smooth paths, RK4 order, health errors."""

from __future__ import annotations

import numpy as np
import pytest

from controller.benchmarks.inverse_numpy import rhs_numpy, rk4_step_numpy
from controller.control.inversion import FlexibleInversion, InversionError, RigidInversion, make_inversion
from controller.control.weights import load_default_weights
from controller.offline.weight_search import quintic

MOVE = np.array([-0.10, 0.0, 0.0])  # 10 cm along x
MOVE_S = 0.5


def _run(inv, seconds: float, move=MOVE, move_s=MOVE_S, dt=None):
    dt = inv.period_s if dt is None else dt
    y0 = inv.reset(np.zeros(3))
    outs = []
    for k in range(1, int(round(seconds / dt)) + 1):
        p, v, a = quintic(k * dt, move_s)
        outs.append(inv.step(y0 + move * p, move * v, move * a))
    return y0, outs


@pytest.fixture(scope="module")
def flex(rig_cfg) -> FlexibleInversion:
    return FlexibleInversion(rig_cfg, load_default_weights())


@pytest.mark.slow
def test_flexible_inversion_tracks_a_quintic_exactly_and_settles(flex):
    """10 cm in 0.5 s, then rest, 10 s: the redefined output is on y_d to 1e-6 (RK4 leaves ~1e-12
    per step), the loop closed to 1e-6 m, and the zero dynamics (stable, slowest real part
    -0.8 1/s) decay: after 10 s the elastic coordinates and all velocities are small."""
    _, outs = _run(flex, 10.0)
    assert max(o.servo_residual for o in outs) < 1e-6
    assert max(o.constraint_residual_m for o in outs) < 1e-6
    qa = np.array([o.q_a for o in outs])
    assert np.all(np.abs(qa[:, :2]) < 0.2) and np.all(np.abs(qa[:, 2]) < 1.6)  # bounded
    assert np.max(np.abs(flex.q[5:])) < 1e-4  # bending decayed to < 0.1 mm
    assert np.max(np.abs(flex.qd)) < 1e-3
    np.testing.assert_allclose(outs[-1].q_a[:2], [-0.1, -0.1], atol=1e-4)  # pure translation


def test_compiled_step_matches_the_numpy_reference(flex, rig_cfg):
    flex.reset(np.zeros(3))
    rng = np.random.default_rng(2)
    m = flex.model
    q = m.assemble(0.03, -0.02, 0.5, rng.normal(0, 0.01, m.n2 + m.n3))
    qd = rng.normal(0, 0.2, m.n)
    yd, ydd = rng.normal(0, 0.2, 3), rng.normal(0, 1.0, 3)
    a = flex.rhs(q, qd, yd, ydd)
    b = rhs_numpy(flex, q, qd, yd, ydd)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-9, atol=1e-9)


def test_rk4_order(rig_cfg):
    """Global error at t = 0.3 s (mid-motion) against a fine reference: halving dt divides it by
    ~2^4 = 16 (measured 15.96 for 4 -> 2 ms, 16.05 for 2 -> 1 ms)."""
    w = load_default_weights()

    def final_q(dt: float) -> np.ndarray:
        inv = FlexibleInversion(rig_cfg, w, period_s=dt)
        _run(inv, 0.3, dt=dt)
        return inv.q

    ref = final_q(0.25e-3)
    e1 = np.max(np.abs(final_q(4e-3) - ref))
    e2 = np.max(np.abs(final_q(2e-3) - ref))
    assert 14.0 < e1 / e2 < 18.0


def test_numpy_reference_rk4_matches_the_compiled_step(flex):
    flex.reset(np.zeros(3))
    q0, qd0 = flex.q, flex.qd
    inputs = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001, -0.0005, 0.002, 1.0, -0.5, 2.0])  # from rest
    q1, qd1 = rk4_step_numpy(flex, q0, qd0, inputs, flex.period_s)
    out = flex.step(flex.output() + 0.0, inputs[6:9], inputs[9:12])  # y_d only for the health check
    np.testing.assert_allclose(flex.q, q1, atol=1e-12)
    np.testing.assert_allclose(flex.qd, qd1, atol=1e-9)
    assert out.servo_residual < 1e-6


def test_non_finite_input_raises_and_changes_nothing(flex):
    flex.reset(np.zeros(3))
    _run(flex, 0.05)
    q, qd = flex.q, flex.qd
    with pytest.raises(InversionError) as err:
        flex.step(np.array([np.nan, 0, 0]), np.zeros(3), np.zeros(3))
    assert err.value.reason == "non_finite"
    with pytest.raises(InversionError):
        flex.step(flex.output(), np.array([0.0, np.inf, 0.0]), np.zeros(3))
    np.testing.assert_array_equal(flex.q, q)
    np.testing.assert_array_equal(flex.qd, qd)


def test_inconsistent_desired_output_is_an_error(flex):
    y0 = flex.reset(np.zeros(3))
    with pytest.raises(InversionError) as err:
        flex.step(y0 + np.array([0.01, 0.0, 0.0]), np.zeros(3), np.zeros(3))  # y_d jumps 1 cm
    assert err.value.reason == "inconsistent_input"


def test_explicit_euler_desired_output_is_accepted(flex):
    """The pipeline integrates y_d by explicit Euler (paper Fig. 4): within dt |y_d'| / 2 of the
    inversion's own reference, so it passes, and the redefined output stays on the reference."""
    y0 = flex.reset(np.zeros(3))
    y_euler = y0.copy()
    dt = flex.period_s
    for k in range(1, 800):
        _, v, a = quintic(k * dt, MOVE_S)
        out = flex.step(y_euler, MOVE * v, MOVE * a)
        y_euler = y_euler + dt * MOVE * v
        assert out.servo_residual < 1e-9


def test_generalized_inputs_satisfy_the_equations_of_motion(flex):
    flex.reset(np.zeros(3))
    _run(flex, 0.2)
    yd, ydd = np.array([-0.1, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])
    u, lam = flex.generalized_inputs(yd, ydd)
    qd_new, qdd = flex.rhs(flex.q, flex.qd, yd, ydd)
    M, f = flex.model.mass_and_forces(flex.q, qd_new)
    _, C, _ = flex.model.constraint(flex.q)
    np.testing.assert_allclose(M @ qdd - f, flex.model.B @ u + C.T @ lam, atol=1e-9)


def test_rigid_inversion_is_exact_and_refuses_the_impossible(rig_cfg):
    inv = RigidInversion(rig_cfg)
    y0, outs = _run(inv, 0.6)
    assert max(o.servo_residual for o in outs) < 1e-10
    assert max(o.constraint_residual_m for o in outs) < 1e-12
    # velocities: [C; H] q' = [0; y']
    p, v, _ = quintic(0.25, MOVE_S)
    out = inv.step(y0 + MOVE * p, MOVE * v, np.zeros(3))
    q = inv.q
    J = np.vstack(
        [
            inv.model.constraint(q)[1],
            inv.model.point(3, rig_cfg.geometry.link3_length_m, q)[1],
            inv.model.point_angle(3, rig_cfg.geometry.link3_length_m, q)[1],
        ]
    )[:, :5]
    qd5 = np.linalg.solve(J, np.concatenate([[0, 0], MOVE * v]))
    np.testing.assert_allclose(out.qd_a, qd5[[0, 1, 4]], atol=1e-12)
    with pytest.raises(InversionError) as err:
        inv.step(y0 + np.array([0.0, 1.0, 0.0]), np.zeros(3), np.zeros(3))  # 1 m away: unreachable
    assert err.value.reason in ("not_converged", "outside_workspace", "singular")


def test_one_interface_for_both(rig_cfg):
    for mode in ("flexible", "rigid"):
        inv = make_inversion(mode, rig_cfg, load_default_weights())
        assert inv.mode == mode
        y0 = inv.reset(np.zeros(3))
        out = inv.step(y0, np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(out.q_a, 0.0, atol=1e-12)
    with pytest.raises(InversionError):
        make_inversion("magic", rig_cfg, load_default_weights())
