"""Servo loops of the simulated rig: step response, bandwidth, saturation (rig.toml's tuning note)."""

from __future__ import annotations

import numpy as np
import pytest

from rigsim.plant import Setpoint
from rigsim.simulator import RigSim, SimOptions

# Documented in assets/rig.toml (servo note): 5 mm slider step overshoot < 2 %, 2 % settling < 60 ms.
SLIDER_OVERSHOOT_MAX = 0.02
SLIDER_SETTLE_MAX_S = 0.060
ACT_Q = (0, 1, 4)  # a, b, gamma in q


@pytest.fixture(scope="module")
def servo_sim() -> RigSim:
    # noise off so that the response is the servo's; jump check off: a *step* setpoint is what
    # the servo's step response means (the rig refuses steps from a controller, see test_simulator)
    return RigSim(options=SimOptions(noise=False, check_jumps=False))


def _step_response(sim: RigSim, k: int, amp: float, steps: int = 300) -> np.ndarray:
    sim.reset()
    sp = np.zeros(3)
    sp[k] = amp
    out = np.empty(steps)
    for i in range(steps):
        sim.step(Setpoint(sp.copy(), np.zeros(3)))
        out[i] = sim.q[ACT_Q[k]]
    return out


@pytest.mark.parametrize("k", [0, 1])
def test_slider_5mm_step_settles_without_overshoot(servo_sim: RigSim, k: int):
    amp = 0.005
    x = _step_response(servo_sim, k, amp)
    overshoot = (x.max() - amp) / amp
    outside = np.nonzero(np.abs(x - amp) > 0.02 * amp)[0]
    settle_s = (outside[-1] + 1) * servo_sim.period_s if outside.size else 0.0
    assert overshoot < SLIDER_OVERSHOOT_MAX
    assert settle_s < SLIDER_SETTLE_MAX_S
    # the integrator removes the friction offset (5 N Coulomb would leave 5 N / (km kv kp) =
    # 18 um with P-P action alone): the mean error over 0.3..1 s is below one encoder count
    # (the links' lightly damped bending, zeta = 1 %, still rocks the slider by a few um)
    sim = servo_sim
    tail = []
    for _ in range(700):
        sim.step(Setpoint(np.eye(3)[k] * amp, np.zeros(3)))
        tail.append(sim.q[ACT_Q[k]] - amp)
    assert abs(np.mean(tail)) < sim.cfg.actuators.a.encoder_resolution_m


def _gain_at(sim: RigSim, k: int, f_hz: float, amp: float) -> float:
    """|q(jw)/q_d(jw)| at f_hz from a sine setpoint, by projection on the last 3 periods."""
    sim.reset()
    T = sim.period_s
    n = int(round((6.0 / f_hz + 0.3) / T))
    t = np.arange(1, n + 1) * T
    q_d = amp * np.sin(2 * np.pi * f_hz * t)
    y = np.empty(n)
    for i in range(n):
        sp = np.zeros(3)
        sp[k] = q_d[i]
        sim.step(Setpoint(sp, np.zeros(3)))
        y[i] = sim.q[ACT_Q[k]]
    m = int(round(3.0 / f_hz / T))
    e = np.exp(-2j * np.pi * f_hz * t[-m:])
    return float(abs((y[-m:] * e).sum() / (q_d[-m:] * e).sum()))


@pytest.mark.parametrize(("k", "amp"), [(0, 5e-4), (1, 5e-4), (2, 5e-3)])
def test_position_bandwidth_at_least_20_hz(servo_sim: RigSim, k: int, amp: float):
    # -3 dB (|G| = 1/sqrt 2) at or above 20 Hz; at 5 Hz the loop follows closely
    assert _gain_at(servo_sim, k, 20.0, amp) >= 1 / np.sqrt(2)
    assert abs(_gain_at(servo_sim, k, 5.0, amp) - 1.0) < 0.1


def test_current_saturates_and_integrator_does_not_wind_up(servo_sim: RigSim):
    """A 5 cm step saturates the drive for many periods: the current stays at its limit and the
    velocity integrator is frozen meanwhile (clamping), so the step still ends at the target
    without a wound-up overshoot (what remains, < 10 %, is the current limit on braking)."""
    sim = servo_sim
    sim.reset()
    amp = 0.05
    i_max = sim.cfg.actuators.a.current_max_a
    x = []
    saturated_steps = 0
    for _ in range(1000):
        integ_before = sim._state["integ"][0]
        meas = sim.step(Setpoint(np.array([amp, 0.0, 0.0]), np.zeros(3)))
        assert abs(meas.currents[0]) <= i_max
        if abs(meas.currents[0]) == i_max:
            saturated_steps += 1
            assert sim._state["integ"][0] == integ_before
        x.append(sim.q[0])
    assert saturated_steps >= 10
    assert (max(x) - amp) / amp < 0.10
    assert abs(np.mean(x[-300:]) - amp) < sim.cfg.actuators.a.encoder_resolution_m


def test_ideal_servos_land_exactly_on_the_setpoints():
    """With ideal servos the actuators follow the cubic between consecutive setpoints (position
    and velocity at both ends); RK4 integrates a cubic exactly, so they land on each setpoint."""
    sim = RigSim(options=SimOptions(noise=False, ideal_servos=True))
    sim.reset()
    T = sim.period_s
    for k in range(1, 300):
        t = k * T
        pos = np.array([0.05 * np.sin(3 * t), -0.03 * np.sin(2 * t), 0.3 * np.sin(4 * t)])
        vel = np.array([0.15 * np.cos(3 * t), -0.06 * np.cos(2 * t), 1.2 * np.cos(4 * t)])
        sim.step(Setpoint(pos, vel))
        np.testing.assert_allclose(sim.q[list(ACT_Q)], pos, atol=1e-12)
        np.testing.assert_allclose(sim.qd[list(ACT_Q)], vel, atol=1e-10)
