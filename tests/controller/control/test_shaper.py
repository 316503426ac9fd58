"""The input shaper on its own and against the flexible inversion it is for.

What must hold (controller.control.shaper module doc): a ZV shaper per mode; what it emits plus
what it still holds is what it took (the stage's position bounds count on it); its outputs keep
the speed and acceleration bounds of its input; and, the point of it, a rate-limited reversal
shaped by it leaves the flexible inversion's internal dynamics quiet where the unshaped one rings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.control import shaper as SH
from controller.control.filters import LowPass2

DT = 1e-3
RIG_MODES = [(4.95, 0.026), (9.88, 0.061)]


def _run(row, u):
    """Shape the commands ``u`` (N, 3); returns the outputs and the held travel before each."""
    ring, head, held = np.zeros((SH.RING, 3)), np.zeros(1), np.zeros(3)
    out, pend = np.empty_like(u), np.empty_like(u)
    for k in range(len(u)):
        SH.shaper_pending(ring, row, head, DT, held)
        pend[k] = held
        v = u[k].copy()
        SH.shape_command(ring, row, head, v, True)
        out[k] = v
    return out, pend


def test_zv_of_one_mode():
    f, z = 4.95, 0.026
    delays, amps = SH.zv_impulses(f, z, DT)
    k = math.exp(-z * math.pi / math.sqrt(1 - z * z))
    assert np.all(amps > 0) and abs(amps.sum() - 1.0) < 1e-15 and abs(amps[1] / amps[0] - k) < 1e-12
    assert delays[0] == 0 and delays[1] == round(0.5 / (f * math.sqrt(1 - z * z)) / DT) == 101


def test_the_rigs_two_modes_cascade_to_four_impulses():
    row = SH.shaper_row(RIG_MODES, DT)
    n = int(row[SH.SHP_N])
    delays, amps = row[SH.SHP_DELAY : SH.SHP_DELAY + n], row[SH.SHP_AMP : SH.SHP_AMP + n]
    assert n == 4 and sorted(delays) == [0, 51, 101, 152]
    assert np.all(amps > 0) and abs(amps.sum() - 1.0) < 1e-15
    assert int(SH.shaper_row([], DT)[SH.SHP_N]) == 1  # the identity (rigid inversion)


def test_modes_it_cannot_shape_are_refused():
    with pytest.raises(ValueError):
        SH.zv_impulses(0.0, 0.02, DT)
    with pytest.raises(ValueError):
        SH.shaper_row([(0.5, 0.02)], DT)  # a 0.5 Hz mode: 1 s half period, beyond the ring
    with pytest.raises(ValueError):
        SH.shaper_row(RIG_MODES + [(20.0, 0.05)], DT)  # six impulses


def test_what_it_emits_plus_what_it_holds_is_what_it_took():
    """Exact bookkeeping: the travel the stage's position bounds count. 400 random periods;
    sums of ~1e3 terms of ~0.1 dt: rounding ~1e-16 each, 1e-15 m is ample."""
    u = np.random.default_rng(3).uniform(-0.1, 0.1, (400, 3))
    out, pend = _run(SH.shaper_row(RIG_MODES, DT), u)
    for k in (0, 10, 151, 152, 399):
        took = DT * u[:k].sum(axis=0)
        emitted = DT * out[:k].sum(axis=0)
        assert np.allclose(emitted + pend[k], took, rtol=0, atol=1e-15), k
    step = np.ones((300, 3))
    assert np.allclose(_run(SH.shaper_row(RIG_MODES, DT), step)[0][152:], 1.0, rtol=0, atol=1e-15)


def test_the_stages_speed_and_acceleration_bounds_pass_through():
    """Outputs are convex combinations of inputs (and changes of changes): a random command
    within |u| <= 0.3 and |du| <= 0.15 dt stays within both after the shaper (rounding 1e-15)."""
    rng = np.random.default_rng(5)
    u = np.zeros((2000, 3))
    for k in range(1, 2000):
        u[k] = np.clip(u[k - 1] + rng.uniform(-1, 1, 3) * 0.15 * DT, -0.3, 0.3)
    out, _ = _run(SH.shaper_row(RIG_MODES, DT), u)
    assert np.max(np.abs(out)) <= 0.3 + 1e-15
    assert np.max(np.abs(np.diff(out, axis=0))) <= 0.15 * DT * (1 + 1e-9)


@pytest.mark.slow
def test_a_shaped_start_leaves_the_internal_dynamics_quiet(rig_cfg):
    """The flexible inversion at rest at the middle pose, an x command ramped from 0 to 5 cm/s
    at the stage's EE acceleration limit (0.15 m/s^2: acceleration steps at both ends of the
    ramp), through the 30 Hz filter: slider a's swing (flexible a' minus the rigid mapping's)
    after the ramp, without and with the shaper built from the inversion's own zero dynamics.
    ZV cancels a mode exactly at its frequency; here the delays are rounded to a period (0.5 ms
    of 101 and 51: a residual of ~2 pi f 0.5 ms A_2 ~ 1-2 % per mode) and the modes move by ~1 %
    with the pose over the 6 cm it travels -- so what rings after the shaped ramp must be
    below 5 % of the unshaped ring."""
    from controller.control.inversion import FlexibleInversion, RigidInversion
    from controller.control.weights import load_default_weights
    from controller.control.zero_dynamics import exact_zero_dynamics

    fi, ri = FlexibleInversion(rig_cfg, load_default_weights()), RigidInversion(rig_cfg)
    modes = SH.modes_of(exact_zero_dynamics(fi).eigenvalues)
    assert np.allclose(sorted(f for f, _ in modes), [f for f, _ in RIG_MODES], rtol=0.01)  # docs/algorithms.md
    n, ramp = 1500, int(round(0.05 / 0.15 / DT))
    u = np.zeros((n, 3))
    u[100 : 100 + ramp, 0] = 0.15 * DT * np.arange(1, ramp + 1)
    u[100 + ramp :, 0] = 0.05  # 6 cm of travel in all

    def ring_after(row):
        cmd, _ = _run(row, u)
        filt = LowPass2(30.0, DT)
        y = fi.reset(np.zeros(3)).copy()
        ri.reset(np.zeros(3))
        y_prev = np.zeros(3)
        swing = np.zeros(n)
        for k in range(n):
            yd, ydd = filt.step(cmd[k])
            y = y + DT * y_prev
            y_prev = yd
            swing[k] = fi.step(y, yd, ydd).qd_a[0] - ri.step(y, yd, ydd).qd_a[0]
        return np.max(np.abs(swing[100 + ramp + 200 :]))  # after the ramp and the shaper's 152 ms

    plain, shaped = ring_after(SH.shaper_row([], DT)), ring_after(SH.shaper_row(modes, DT))
    assert plain > 0.01, plain  # the unshaped ramp does ring [m/s]
    assert shaped < 0.05 * plain, (shaped, plain)
