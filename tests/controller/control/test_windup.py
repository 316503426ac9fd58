"""The stage's shares per source and eq. (15)'s anti-windup (controller.control.windup)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.filters import ReturnHighPass
from controller.control.windup import applied_parts, applied_shares, unwind_return

DT = 1e-3


def shares(t_u, t_f, a):
    a_u, a_f = np.empty(3), np.empty(3)
    sigma = applied_shares(np.asarray(t_u, float), np.asarray(t_f, float), np.asarray(a, float), a_u, a_f)
    return sigma, a_u, a_f


def test_a_pure_scale_scales_each_source_alike():
    t_u, t_f = np.array([0.02, -0.01, 0.1]), np.array([-0.3, 0.02, 0.0])
    sigma, a_u, a_f = shares(t_u, t_f, 0.29 * (t_u + t_f))
    assert sigma == pytest.approx(0.29, rel=1e-12)
    np.testing.assert_allclose(a_u, 0.29 * t_u, atol=1e-15)
    np.testing.assert_allclose(a_f, 0.29 * t_f, atol=1e-15)


def test_without_avoidance_the_operator_has_the_whole_applied_command():
    a = np.array([0.05, 0.01, -0.02])  # rate-limited: not along t_u
    _, a_u, a_f = shares([0.1, 0.0, 0.0], np.zeros(3), a)
    assert np.array_equal(a_u, a)  # exactly: ordinary operation's y_user is y_d's command
    assert np.array_equal(a_f, np.zeros(3))


def test_a_reversal_under_the_rate_limit_is_the_operators():
    t_u, t_f = np.array([-0.1, 0.0, 0.0]), np.array([0.02, 0.0, 0.0])
    sigma, a_u, a_f = shares(t_u, t_f, [0.06, 0.0, 0.0])  # still moving the old way
    assert sigma == 0.0
    assert np.array_equal(a_f, np.zeros(3))
    assert np.array_equal(a_u, [0.06, 0.0, 0.0])


def test_parts_that_cancel_pass_whole():
    """An operator pushing into a hand that pushes back as hard: v = 0, nothing was cut."""
    sigma, a_u, a_f = shares([0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], np.zeros(3))
    assert sigma == 1.0
    np.testing.assert_array_equal(a_f, [-0.1, 0.0, 0.0])
    np.testing.assert_array_equal(a_u + a_f, np.zeros(3))


@pytest.mark.parametrize("seed", range(5))
def test_the_shares_sum_to_the_applied_command(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        t_u, t_f, a = rng.normal(size=(3, 3)) * 0.1
        _, a_u, a_f = shares(t_u, t_f, a)
        np.testing.assert_allclose(a_u + a_f, a, rtol=0, atol=1e-16)


def _push(scale: float, unwind: bool) -> np.ndarray:
    """The avoidance's displacement of y_d (the Euler of what it got) [m] over a 0.5 s push of
    0.3 m/s in x that a stage scales by ``scale``, then 5 s without the hand; eq. (15) at a_f = -1.2."""
    ret = ReturnHighPass(-1.2, DT, 1)
    y_f, disp, out = np.zeros(1), 0.0, []
    for k in range(5500):
        v = np.array([0.3 if k < 500 else 0.0])
        y_f[0] = ret.a_f * ret.x[0] + v[0]
        ret.x[:] = ret.ad * ret.x + ret.bd * v
        a = (scale if k < 500 else 1.0) * y_f  # the stage cuts the push only
        t3, a3 = np.zeros(3), np.zeros(3)
        t3[0], a3[0] = y_f[0], a[0]
        _, _, a_f = shares(np.zeros(3), t3, a3)
        if unwind:
            unwind_return(ret.x, y_f, a_f[:1], DT)
        disp += DT * a_f[0]
        out.append(disp)
    return np.array(out)


def test_with_the_anti_windup_the_return_gives_back_exactly_the_displacement_made():
    """Eq. (15) alone: its state after the push is X = v (1 - e^(a_f T)) / |a_f| while the push,
    scaled by s = 0.3, made s X; the return then gives back the whole X and leaves the EE
    (1 - s) X past where the operator steered it. Unwound, the state is the displacement made,
    D' = s (v + a_f D): D(T) = v (1 - e^(s a_f T)) / |a_f|, which returns to e^(a_f 5 s) of it,
    plus the mismatch of eq. (15)'s exact step with y_d's Euler, dt^2 |a_f| v / 2 a period."""
    v, s, a_f, n = 0.3, 0.3, -1.2, 500
    wound, unwound = _push(s, unwind=False), _push(s, unwind=True)
    x_end = v * (1.0 - np.exp(a_f * n * DT)) / -a_f
    d_end = v * (1.0 - np.exp(s * a_f * n * DT)) / -a_f
    assert wound[n - 1] == pytest.approx(s * x_end, rel=2e-3)
    assert wound[-1] == pytest.approx(-(1.0 - s) * x_end, rel=0.01)  # the overshoot eq. (15) alone leaves
    assert unwound[n - 1] == pytest.approx(d_end, rel=2e-3)
    euler = n * DT * DT * -a_f * v / 2.0
    assert abs(unwound[-1]) < d_end * np.exp(a_f * 5.0) + 1.1 * euler
    assert np.min(unwound) > -1.1 * euler  # and never past the operator's path


def test_the_closest_modes_split_gives_the_avoidance_what_passed_of_its_part():
    """The closest mode's split (applied_parts): the avoidance's part of the target (its scaled
    push plus the evasion) times the share the rate step passed; the operator the rest, so the
    two sum to the applied command; nothing passed, the avoidance got nothing."""
    part, a = np.array([-0.03, 0.01, 0.2]), np.array([0.02, -0.01, 0.1])
    a_u, a_f = np.empty(3), np.empty(3)
    applied_parts(part, a, 0.4, a_u, a_f)
    assert a_f == pytest.approx(0.4 * part) and a_u + a_f == pytest.approx(a)
    applied_parts(part, a, 0.0, a_u, a_f)
    assert np.all(a_f == 0.0) and a_u == pytest.approx(a)
