"""Braking factor (eq. 1 with its C^1 spline) and the signal chain's filters."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.braking import braking_factor, braking_parameters, braking_product
from controller.control.filters import LowPass2, ReturnHighPass
from rigsim.errors import ConfigError


@pytest.mark.parametrize("k", [0, 1, 2])
def test_braking_factor_is_c1_and_matches_eq_1(rig_cfg, k):
    h, r, delta = (arr[k] for arr in braking_parameters(rig_cfg))
    # eq. (1) outside the spline
    for q in (delta * 1.01, 0.5 * h, h, 1.2 * h):
        assert braking_factor(q, h, r, delta) == pytest.approx(1 / (1 + np.exp((q - h) * r)), rel=1e-14)
        assert braking_factor(-q, h, r, delta) == braking_factor(q, h, r, delta)
    assert braking_factor(h, h, r, delta) == pytest.approx(0.5)
    # C^1 at the spline ends (one-sided differences agree to O(eps)) and slope 0 at q = 0
    eps = 1e-7 * h
    for x in (delta, -delta):
        left = (braking_factor(x, h, r, delta) - braking_factor(x - eps, h, r, delta)) / eps
        right = (braking_factor(x + eps, h, r, delta) - braking_factor(x, h, r, delta)) / eps
        assert left == pytest.approx(right, rel=1e-4, abs=1e-9 * r)
        jump = braking_factor(x + 1e-12, h, r, delta) - braking_factor(x - 1e-12, h, r, delta)
        assert abs(jump) < 1e-12
    slope0 = (braking_factor(eps, h, r, delta) - braking_factor(-eps, h, r, delta)) / (2 * eps)
    assert abs(slope0) < 1e-9


def test_braking_product_multiplies_the_factors(rig_cfg):
    h, r, delta = braking_parameters(rig_cfg)
    f = np.zeros(3)
    q = np.array([0.16, -0.09, 1.0])
    b = braking_product(q, h, r, delta, f)
    assert b == pytest.approx(np.prod([braking_factor(q[k], h[k], r[k], delta[k]) for k in range(3)]))
    np.testing.assert_allclose(f, [braking_factor(q[k], h[k], r[k], delta[k]) for k in range(3)])


def test_low_pass_cutoff_unit_gain_and_exact_derivative():
    dt = 1e-3
    for fc in (1.4, 12.0, 30.0):
        lp = LowPass2(fc, dt, channels=1)
        # steady state: unit DC gain
        for _ in range(int(5.0 / fc / dt)):
            y, yd = lp.step(np.array([1.0]))
        assert y[0] == pytest.approx(1.0, abs=1e-6) and abs(yd[0]) < 1e-4
        # -3 dB at the cut-off: amplitude of the sine response
        lp.reset(0.0)
        n = int(round(10.0 / fc / dt))
        t = np.arange(n) * dt
        out = np.array([lp.step(np.array([np.sin(2 * np.pi * fc * tk)]))[0][0] for tk in t])
        m = int(round(3.0 / fc / dt))
        e = np.exp(-2j * np.pi * fc * t[-m:])
        gain = abs((out[-m:] * e).sum() / (np.sin(2 * np.pi * fc * t[-m:]) * e).sum())
        assert gain == pytest.approx(1 / np.sqrt(2), rel=0.02)  # ZOH at 1 ms shifts it by < 2 %
    # the derivative output is the derivative of the output (finite differences of y)
    lp = LowPass2(30.0, dt, channels=1)
    ys, yds = [], []
    for k in range(200):
        y, yd = lp.step(np.array([np.sin(0.05 * k)]))
        ys.append(y[0])
        yds.append(yd[0])
    fd = np.gradient(np.array(ys), dt)
    assert np.max(np.abs(fd[5:-5] - np.array(yds)[5:-5])) < 1e-2 * np.max(np.abs(yds))
    with pytest.raises(ConfigError):
        LowPass2(600.0, dt)


def test_return_high_pass_removes_a_constant_offset():
    """Eq. (15): for a constant input u the output decays as u exp(a_f t): the robot returns."""
    dt = 1e-3
    hp = ReturnHighPass(-1.2, dt, channels=1)
    outs = [hp.step(np.array([0.3]))[0] for _ in range(5000)]
    assert outs[0] == pytest.approx(0.3)
    assert outs[1000] == pytest.approx(0.3 * np.exp(-1.2 * 1.0), rel=1e-3)
    assert abs(outs[-1]) < 0.3 * np.exp(-1.2 * 4.9)
    with pytest.raises(ConfigError):
        ReturnHighPass(0.5, dt)
