"""One test per adapted-pivot equation helper (controller.control._avoid_equations, paper Sec. 3.2)
against an analytic result or central differences; the 12 Hz low-pass update from filters.

The helpers are numba functions inlined into avoidance_step; called from Python they compile
standalone with the same arithmetic. The Jacobians (eqs. 8a, 9) need the rigid pose built from
flat buffers, so they go through a small test-only kernel.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.control import _avoid as KA
from controller.control import _avoid_equations as E
from controller.control.filters import LowPass2, _lowpass2_step, lowpass2_update
from rigsim import kernels as K
from rigsim.model import RobotModel, new_workspace
from rigsim.numerics.flat import FlatBuffer, v1, v2
from rigsim.numerics.jit import kernel

RHO, SIGMA, VMAX, MU, C = 0.35, 5.0, 0.6, 0.35, 5.0  # Table 3/4 values [m, -, m/s, m, -]
EPS_D, EPS_V = 1e-3, 1e-3 * VMAX


def _v(d):
    """Eq. (4) in numpy."""
    return VMAX / (1.0 + np.exp((np.asarray(d) * 2.0 / RHO - 1.0) * SIGMA))


def test_eq3_repulsion_direction_is_the_regularised_unit_vector_away_from_the_hand():
    # a 3-4-5 triangle: d = (0.6, 0.8), shortened by the regularisation 5 / sqrt(25 + (eps/0.1)^2)
    px, py, ox, oy = 1.3, 0.9, 1.0, 0.5
    shrink = 0.5 / np.sqrt(0.25 + EPS_D**2)
    np.testing.assert_allclose(
        E.repulsion_direction(1.0, px, py, ox, oy, EPS_D), np.array([0.6, 0.8]) * shrink, rtol=1e-15
    )
    assert E.repulsion_direction(1.0, px, py, ox, oy, 0.0) == pytest.approx((0.6, 0.8), rel=1e-15)
    # scale = v gives eq. (2)'s v_r = v d; a hand centred on the point repels it not at all
    np.testing.assert_allclose(
        E.repulsion_direction(0.25, px, py, ox, oy, EPS_D), np.array([0.15, 0.2]) * shrink, rtol=1e-15
    )
    assert E.repulsion_direction(0.6, ox, oy, ox, oy, EPS_D) == (0.0, 0.0)
    # points away from the hand in every direction
    for ang in np.linspace(0.0, 2 * np.pi, 7):
        u = np.array([np.cos(ang), np.sin(ang)])
        dx, dy = E.repulsion_direction(1.0, ox + 0.2 * u[0], oy + 0.2 * u[1], ox, oy, 0.0)
        np.testing.assert_allclose([dx, dy], u, atol=1e-15)


def test_eq4_repulsion_magnitude_values_and_slope_by_central_differences():
    # d = rho/2: d 2/rho - 1 is exactly 0 (halving and doubling are exact), so v = v_max / 2 exactly
    assert KA.repulsion_magnitude(RHO / 2, RHO, SIGMA, VMAX) == VMAX / 2
    assert KA.repulsion_magnitude(-5.0, RHO, SIGMA, VMAX) == pytest.approx(VMAX, rel=1e-12)
    assert KA.repulsion_magnitude(5.0, RHO, SIGMA, VMAX) < 1e-30
    for t in (0.01, 0.1, 0.3):  # the logistic's point symmetry about (rho/2, v_max/2)
        s = KA.repulsion_magnitude(RHO / 2 + t, RHO, SIGMA, VMAX) + KA.repulsion_magnitude(
            RHO / 2 - t, RHO, SIGMA, VMAX
        )
        assert s == pytest.approx(VMAX, rel=1e-15)
    # dv/dd = -v_max (2 sigma / rho) e / (1 + e)^2, e = exp((d 2/rho - 1) sigma). Central differences
    # with h = 1e-6 m: truncation h^2/6 |v'''| <= h^2/6 v_max (2 sigma/rho)^3 / 8 (|L'''| <= 1/8 for the
    # logistic L) = 2.9e-10 m/s/m; rounding ~ 2 eps v_max / (2 h) = 1.3e-10. Sum < 5e-10 << atol 1e-8.
    h = 1e-6
    for d in (-0.1, 0.0, 0.1, RHO / 2, 0.3, 0.6):
        e = np.exp((d * 2.0 / RHO - 1.0) * SIGMA)
        slope = -VMAX * (2.0 * SIGMA / RHO) * e / (1.0 + e) ** 2
        fd = (KA.repulsion_magnitude(d + h, RHO, SIGMA, VMAX) - KA.repulsion_magnitude(d - h, RHO, SIGMA, VMAX)) / (
            2 * h
        )
        assert fd == pytest.approx(slope, abs=1e-8)
    assert slope < 0.0  # repulsion fades with distance


def test_clearances_and_the_critical_pair_match_brute_force():
    rng = np.random.default_rng(1)
    cp = rng.uniform(0.0, 1.0, (5, 2))
    obs = np.column_stack([rng.uniform(0.0, 1.0, (6, 2)), rng.uniform(0.0, 0.1, 6)])
    obs[5] = [cp[2, 0] - 0.01, cp[2, 1], 0.2]  # hand over point 2: clearance -0.19 < any other
    n_obs = 6
    padded = np.vstack([obs, [[cp[0, 0], cp[0, 1], 0.5]]])  # a row beyond n_obs must be ignored
    dist = np.empty(5)
    d_crit, p_min, o_min = E.critical_pair(cp, padded, n_obs, dist)
    D = np.linalg.norm(cp[:, None, :] - obs[None, :, :2], axis=2) - obs[None, :, 2]
    np.testing.assert_allclose(dist, D.min(axis=1), rtol=1e-15, atol=1e-16)
    assert (p_min, o_min) == (2, 5) == np.unravel_index(np.argmin(D), D.shape)
    assert d_crit == pytest.approx(-0.19, abs=1e-15)
    assert E.clearance(0.3, 0.4, 0.0, 0.0, 0.1) == pytest.approx(0.4, rel=1e-15)
    # ties: the first pair in index order; no hands: nothing found
    twin = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 0.0]])
    assert E.critical_pair(np.array([[0.5, 0.6]]), twin, 2, dist[:1])[1:] == (0, 0)
    assert E.critical_pair(cp, padded, 0, dist) == (1e300, -1, -1)


def test_eqs5_6_repulsive_velocity_all_is_the_normalised_sum_with_the_closest_magnitude():
    rng = np.random.default_rng(2)
    p = np.array([1.1, 0.4])
    for m in (1, 2, 5):
        obs = np.column_stack([p + rng.uniform(-0.4, 0.4, (m, 2)), rng.uniform(0.0, 0.05, m)])
        d = np.linalg.norm(p - obs[:, :2], axis=1) - obs[:, 2]
        vr = E.repulsive_velocity_all(p[0], p[1], obs, m, d.min(), RHO, SIGMA, VMAX, EPS_D, EPS_V)
        # numpy, straight from the equations: v_r(p, o_i) = v(d_i) d(p, o_i) (2-3), their sum (5)
        dirs = (p - obs[:, :2]) / np.sqrt(np.sum((p - obs[:, :2]) ** 2, axis=1) + EPS_D**2)[:, None]
        s = (_v(d)[:, None] * dirs).sum(axis=0)
        expected = _v(d.min()) * s / np.sqrt(s @ s + EPS_V**2)  # (6)
        # np.exp and numba's exp may differ by an ulp; nothing else amplifies it
        np.testing.assert_allclose(vr, expected, rtol=1e-13)
        assert np.linalg.norm(vr) <= _v(d.min())
    # opposite hands at equal distance cancel: ~0, not an arbitrary direction, no NaN
    sym = np.array([[p[0] + 0.1, p[1], 0.0], [p[0] - 0.1, p[1], 0.0]])
    vr = E.repulsive_velocity_all(p[0], p[1], sym, 2, 0.1, RHO, SIGMA, VMAX, EPS_D, EPS_V)
    assert np.all(np.isfinite(vr)) and np.hypot(*vr) < 1e-15


def test_eq7_pivot_velocity_blends_the_repulsion_with_its_fixed_normal():
    vr = (0.3, -0.2)
    # p_f = 0: the repulsive action exactly
    assert E.pivot_velocity(*vr, 0.05, 0.0, MU, C, -1.0) == vr
    for sgn in (-1.0, 1.0):
        # deep inside the hand (d_min = -100 m) the sigmoid is exactly p_f: p_f = 1 is the normal
        # action alone, v_r rotated by sgn pi/2: perpendicular, as long, turning the sgn way
        vn = np.array(E.pivot_velocity(*vr, -100.0, 1.0, MU, C, sgn))
        np.testing.assert_array_equal(vn, [-sgn * vr[1], sgn * vr[0]])
        assert vn[0] * vr[0] + vn[1] * vr[1] == 0.0 and np.hypot(*vn) == np.hypot(*vr)
        assert vr[0] * vn[1] - vr[1] * vn[0] == pytest.approx(sgn * np.hypot(*vr) ** 2, rel=1e-15)
        # d_min = mu/2: the sigmoid is exactly p_f / 2 (d 2/mu - 1 = 0 exactly, as in eq. 4)
        got = E.pivot_velocity(*vr, MU / 2, 1.0, MU, C, sgn)
        np.testing.assert_allclose(got, 0.5 * np.array(vr) + 0.5 * vn, rtol=1e-15)
    # in general: v_r (1 - s) + v_n s, s = p_f / (1 + exp((d 2/mu - 1) c))
    for d, p_f in ((-0.02, 1.0), (0.1, 0.75), (0.6, 0.25)):
        s = p_f / (1.0 + np.exp((d * 2.0 / MU - 1.0) * C))
        expected = np.array(vr) * (1 - s) + np.array([vr[1], -vr[0]]) * s
        np.testing.assert_allclose(E.pivot_velocity(*vr, d, p_f, MU, C, -1.0), expected, rtol=1e-14)


@kernel
def _rigid_point_jacobian(q_a, coef, k0, ee_grad, pb, pl, wb, wl, ab, al, out3):
    """Test-only: J_m,p,rigid (eq. 9) of the point ``coef`` at the rigid pose of q_a, built the
    way avoidance_step builds it."""
    P = K.params_views(pb, pl)
    W = K.work_views(wb, wl)
    if not KA._rigid_jacobians(q_a, P, W, (ab, al)):
        return False
    K.vectors(v1(ab, al, 3), v1(ab, al, 4), P[0], P[1], P[2], P[3], P[4], W[0], W[1], W[2])
    KA._point_jacobian(
        coef, k0, ee_grad, W[0], W[1], W[2], v1(ab, al, 5), v2(ab, al, 6), v1(ab, al, 7), v2(ab, al, 8), out3
    )
    return True


@pytest.fixture(scope="module")
def rigid_jacobians(rig_cfg):
    """(model, q_a, x_point, J_ef, J_m) at a pose in the middle of the workspace."""
    model = RobotModel(rig_cfg, 1, 1)
    buf = FlatBuffer(KA.avoid_shapes(model.n, model.n3, 1))
    buf["prm"][KA.PRM_O2] = rig_cfg.geometry.o2_side
    ws = new_workspace(model.n, model.n2, model.n3)
    p = model.flat_params
    l3 = rig_cfg.geometry.link3_length_m
    q_a = np.array([0.02, -0.01, 0.3])
    x_point = 0.238
    Js = []
    for x in (l3, x_point):
        k0, coef, _ = model.point_coefficients(3, x)
        _, _, ee_grad = model.point_coefficients(3, l3)
        out3 = np.zeros((3, 3))
        assert _rigid_point_jacobian(
            q_a, coef, k0, ee_grad, p.buf, p.layout, ws.buf, ws.layout, buf.buf, buf.layout, out3
        )
        Js.append(out3)
    return model, q_a, x_point, Js[0], Js[1]


def _rigid_pose(model, x, q_a):
    """[x_p, y_p, theta_ef] of the point x on link 3 at the rigid pose (q_e = 0) of q_a."""
    q = model.assemble(*q_a)
    r, _, _ = model.point(3, x, q)
    return np.array([r[0], r[1], model.ee_pose(q)[2]])


# Central differences in q_a [m, m, rad] with h = 1e-6: the pose is smooth here (lever arms
# <= 1.5 m, loop transmission angles far from 0), |third derivatives| <= ~1e2, so truncation
# h^2/6 * 1e2 ~ 2e-11; rounding ~ eps * 1.5 m / h ~ 3e-10 (positions O(1 m), eps = 2.2e-16).
# Sum < 4e-10 against Jacobian entries O(1): atol 1e-8.
H_FD, ATOL_FD = 1e-6, 1e-8


def test_eq9_rigid_mixed_jacobians_match_central_differences(rigid_jacobians):
    model, q_a, x_point, Jef, Jm = rigid_jacobians
    l3 = model.cfg.geometry.link3_length_m
    for x, J in ((l3, Jef), (x_point, Jm)):
        fd = np.column_stack(
            [
                (_rigid_pose(model, x, q_a + H_FD * e) - _rigid_pose(model, x, q_a - H_FD * e)) / (2 * H_FD)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(J, fd, atol=ATOL_FD)


def test_eq11_point_velocity_to_ee_velocity_analytic_and_by_central_differences(rigid_jacobians):
    model, q_a, x_point, Jef, Jm = rigid_jacobians
    l3 = model.cfg.geometry.link3_length_m
    v_p = np.array([0.12, -0.3])
    b3, x3 = np.zeros(3), np.zeros(3)
    assert E.ee_velocity_of_point(Jef, Jm.copy(), v_p[0], v_p[1], b3, x3)
    qd_a = np.linalg.solve(Jm, [*v_p, 0.0])
    np.testing.assert_allclose(b3, qd_a, rtol=1e-12)  # b3 holds q_a' afterwards
    np.testing.assert_allclose(x3, Jef @ qd_a, rtol=1e-12, atol=1e-15)
    # the actuator motion q_a' moves the point at v_p, keeps the EE angle, moves the EE at x3
    point = (_rigid_pose(model, x_point, q_a + H_FD * qd_a) - _rigid_pose(model, x_point, q_a - H_FD * qd_a)) / (
        2 * H_FD
    )
    ee = (_rigid_pose(model, l3, q_a + H_FD * qd_a) - _rigid_pose(model, l3, q_a - H_FD * qd_a)) / (2 * H_FD)
    np.testing.assert_allclose(point, [*v_p, 0.0], atol=ATOL_FD * np.abs(qd_a).sum())
    np.testing.assert_allclose(ee, x3, atol=ATOL_FD * np.abs(qd_a).sum())
    # the EE point itself: J_ef J_ef^-1 = I
    assert E.ee_velocity_of_point(Jef, Jef.copy(), v_p[0], v_p[1], b3, x3)
    np.testing.assert_allclose(x3, [*v_p, 0.0], atol=1e-15)
    # a singular J_m (the motor point has no lever): False, x3 untouched
    x3[:] = 7.0
    assert not E.ee_velocity_of_point(Jef, np.zeros((3, 3)), v_p[0], v_p[1], b3, x3)
    assert np.all(x3 == 7.0)


def test_eqs13_14_combined_velocity_gets_the_direction_of_the_sum_and_the_critical_magnitude():
    d = 0.1
    vc = np.array([0.3, -0.4, 0.12])
    mag, *v = E.pivot_velocity_all(*vc, d, RHO, SIGMA, VMAX, EPS_V)
    assert mag == pytest.approx(_v(d), rel=1e-14)
    np.testing.assert_allclose(v, mag * vc / np.sqrt(vc @ vc + EPS_V**2), rtol=1e-15)
    # |v_piv,c| >> eps_v: unit direction; the magnitude does not depend on |v_piv,c|
    mag, *v = E.pivot_velocity_all(*(1e3 * vc), d, RHO, SIGMA, VMAX, EPS_V)
    assert np.linalg.norm(v) == pytest.approx(mag, rel=1e-12)
    # nothing to combine: zero, no NaN
    assert E.pivot_velocity_all(0.0, 0.0, 0.0, d, RHO, SIGMA, VMAX, EPS_V)[1:] == (0.0, 0.0, 0.0)


def test_the_12hz_lowpass_update_is_the_exact_critically_damped_step_response():
    dt = 1e-3
    lp = LowPass2(12.0, dt, channels=1)
    w0 = 2.0 * np.pi * 12.0 / np.sqrt(np.sqrt(2.0) - 1.0)
    state = np.zeros((3, 1))  # the avoid buffer's lp column: y, y', initialised flag
    d0, d1 = 0.1, 0.2
    # the first distance starts the filter at rest there (|Ad00 + Bd0 - 1| ~ eps)
    assert E.filtered_critical_distance(state, lp.Ad, lp.Bd, d0, RHO) == pytest.approx(d0, rel=1e-14)
    assert state[2, 0] == 1.0
    # then a step d0 -> d1, held: ZOH is exact for it, y = d0 + (d1 - d0)(1 - (1 + w0 t) e^{-w0 t}),
    # y' = (d1 - d0) w0^2 t e^{-w0 t}. 200 stable steps accumulate ~200 eps of rounding: atol 1e-13.
    x = np.zeros((2, 1))
    x[0, 0] = state[0, 0]
    x[1, 0] = state[1, 0]
    for k in range(1, 201):
        y = E.filtered_critical_distance(state, lp.Ad, lp.Bd, d1, RHO)
        _lowpass2_step(lp.Ad, lp.Bd, x, np.array([d1]))  # the per-channel kernel: bit for bit the same
        assert y == x[0, 0] and state[1, 0] == x[1, 0]
        t = k * dt
        assert y == pytest.approx(d0 + (d1 - d0) * (1 - (1 + w0 * t) * np.exp(-w0 * t)), abs=1e-13)
        assert state[1, 0] == pytest.approx((d1 - d0) * w0 * w0 * t * np.exp(-w0 * t), abs=1e-11)
    # the input is clamped to [-rho, 10 rho] (no hand: d_crit = 1e300 must not wind it up)
    for d_crit, clamped in ((1e300, 10 * RHO), (-3.0, -RHO)):
        fresh = np.zeros((3, 1))
        assert E.filtered_critical_distance(fresh, lp.Ad, lp.Bd, d_crit, RHO) == pytest.approx(clamped, rel=1e-14)
    # one channel of lowpass2_update == that channel of the multi-channel kernel
    xs = np.array([[0.3, -0.1], [0.5, 2.0]])
    one = xs.copy()
    lowpass2_update(lp.Ad, lp.Bd, one, 1, 0.7)
    _lowpass2_step(lp.Ad, lp.Bd, xs, np.array([0.0, 0.7]))
    assert np.array_equal(one[:, 1], xs[:, 1])
