"""Adapted pivot avoidance: eqs. 2-7 for one point, no NaN in degenerate cases, continuity, eq. 11."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control.avoidance import Avoidance, AvoidanceParams, load_preset
from rigsim.errors import ConfigError
from rigsim.model import RobotModel


@pytest.fixture(scope="module")
def setup(rig_cfg):
    model = RobotModel(rig_cfg, 1, 1)
    q = model.assemble(0.0, 0.0, 0.0)
    return model, q


def _run(rig_cfg, model, q, hands, preset="table3"):
    av = Avoidance(rig_cfg, load_preset(preset), model)
    return av.step(q, np.zeros(3), np.asarray(hands, dtype=float).reshape(-1, 3))


def test_single_hand_at_the_end_effector_repels_along_the_line(rig_cfg, setup):
    model, q = setup
    ee = model.ee_pose(q)[:2]
    p = load_preset("table3")
    for offset in (np.array([0.1, 0.0]), np.array([0.0, 0.15]), np.array([0.07, 0.07])):  # away from link 3
        out = _run(rig_cfg, model, q, [[*(ee + offset), 0.0]])
        d = np.linalg.norm(offset)
        v_expected = p.v_max_m_per_s / (1 + np.exp((d * 2 / p.rho_m - 1) * p.sigma))
        # other control points are farther; the direction is dominated by the EE's repulsion
        assert out.pair == (0, 0) and out.critical_distance_m == pytest.approx(d)
        assert np.linalg.norm(out.v_piv[:2]) == pytest.approx(v_expected, rel=1e-6)
        assert abs(out.v_piv[2]) < 1e-12  # no EE rotation from avoidance (eq. 11's appended 0)
        assert np.dot(out.v_piv[:2], -offset) > 0.9 * np.linalg.norm(out.v_piv[:2]) * d


def test_pivot_factor_one_moves_sideways(rig_cfg, setup):
    """p = 1 close to the hand: the EE's velocity is the normal action, v_r rotated by -pi/2.
    A small zone (rho = 0.12 m) keeps the other control points out of range."""
    model, q = setup
    ee = model.ee_pose(q)[:2]
    for p_f, along in ((1.0, False), (0.0, True)):
        params = AvoidanceParams(0.12, 5.0, 0.6, 0.35, 5.0, (p_f, 0.0, 0.0, 0.0, 0.0), -1)
        av = Avoidance(rig_cfg, params, model)
        out = av.step(q, np.zeros(3), np.array([[ee[0] + 0.03, ee[1], 0.0]]))
        v = out.v_piv[:2] / np.linalg.norm(out.v_piv[:2])
        s = p_f / (1 + np.exp((0.03 * 2 / 0.35 - 1) * 5.0))  # eq. (7)'s blend
        # the next control point (14 cm from the hand) still feels v(0.14) ~ 1e-3 of the EE's
        # repulsion, mapped to the EE with a lever gain of a few: direction within 3e-3
        np.testing.assert_allclose(v, np.array([-(1 - s), s]) / np.hypot(1 - s, s), atol=3e-3)
        assert (abs(v[0]) > 0.99) == along


def test_degenerate_cases_give_no_nan_and_go_to_zero(rig_cfg, setup):
    model, q = setup
    ee = model.ee_pose(q)[:2]
    assert np.all(_run(rig_cfg, model, q, np.zeros((0, 3))).v_piv == 0.0)  # no hand
    out = _run(rig_cfg, model, q, [[ee[0], ee[1], 0.0]])  # a hand exactly on the EE point
    assert np.all(np.isfinite(out.v_piv))
    far = _run(rig_cfg, model, q, [[ee[0] + 5.0, ee[1], 0.0]])  # out of range
    assert np.linalg.norm(far.v_piv) < 1e-10
    # two hands symmetric about the EE, far from the other control points: repulsions cancel
    d = np.array([0.06, 0.0])
    out = _run(rig_cfg, model, q, [[*(ee + d), 0.0], [*(ee - d), 0.0]])
    assert np.all(np.isfinite(out.v_piv))


def test_pivot_velocity_is_continuous_as_a_hand_crosses_the_zones(rig_cfg, setup):
    """A hand sweeps across all of link 3's zones. Continuity (no jump anywhere, even where the
    closest pair changes or repulsions cancel): the largest change between consecutive samples
    shrinks in proportion to the sample spacing (a jump would not shrink). Four times finer
    sampling must cut it by more than 3."""
    model, q = setup

    def worst_change(n: int) -> float:
        av = Avoidance(rig_cfg, load_preset("table4"), model)
        start, end = np.array([0.7, 0.75]), np.array([1.4, 0.05])
        prev, worst = None, 0.0
        for s in np.linspace(0.0, 1.0, n):
            av.reset()  # the 12 Hz distance filter starts at the current distance: no memory
            out = av.step(q, np.zeros(3), np.array([[*(start + s * (end - start)), 0.02]]))
            assert np.all(np.isfinite(out.v_piv))
            if prev is not None:
                worst = max(worst, float(np.linalg.norm(out.v_piv - prev)))
            prev = out.v_piv
        return worst

    coarse, fine = worst_change(500), worst_change(2000)
    # (where the combined sum of eq. 12 passes near zero its direction (13) turns fast -- the
    # paper's caveat on hands at both sides -- but continuously: the change still shrinks)
    assert coarse / fine > 3.0


def test_eq_11_mapping_matches_finite_differences_of_the_rigid_kinematics(rig_cfg, setup):
    """J_ef J_m,p^-1 [v; 0]: the actuator velocity that moves control point p by v without
    rotating the EE, applied to the EE. Checked by moving the rigid robot along that actuator
    velocity and differencing the EE position."""
    model, q = setup
    # a small zone (rho = 5 cm) so that only control point 2 feels the hand
    av = Avoidance(rig_cfg, AvoidanceParams(0.05, 5.0, 0.6, 0.35, 5.0, (0.0, 0.0, 0.0, 0.0, 0.0), -1), model)
    x_p = rig_cfg.control_points.link3_positions_m[2]
    v_p = np.array([0.1, -0.05])

    def rigid(qa):
        return model.assemble(*qa)

    def point(qa, link_x):
        return model.point(3, link_x, rigid(qa))[0]

    def angle(qa):
        return model.point_angle(3, rig_cfg.geometry.link3_length_m, rigid(qa))[0]

    h = 1e-6
    qa0 = np.zeros(3)
    Jm = np.column_stack(
        [
            np.concatenate(
                [
                    (point(qa0 + h * e, x_p) - point(qa0 - h * e, x_p)) / (2 * h),
                    [(angle(qa0 + h * e) - angle(qa0 - h * e)) / (2 * h)],
                ]
            )
            for e in np.eye(3)
        ]
    )
    qa_dot = np.linalg.solve(Jm, np.concatenate([v_p, [0.0]]))
    l3 = rig_cfg.geometry.link3_length_m
    v_ef_fd = (point(qa0 + h * qa_dot, l3) - point(qa0 - h * qa_dot, l3)) / (2 * h)
    # the kernel's mapping, isolated: a hand near control point 2 only, pivot factors 0, so the
    # combined direction is that of the mapped point velocity
    p2 = point(qa0, x_p)
    hand = p2 - 0.03 * v_p / np.linalg.norm(v_p)  # repels point 2 along +v_p
    out = av.step(q, qa0, np.array([[*hand, 0.0]]))
    assert out.pair[0] == 2
    direction = out.v_piv[:2] / np.linalg.norm(out.v_piv[:2])
    np.testing.assert_allclose(direction, v_ef_fd / np.linalg.norm(v_ef_fd), atol=1e-6)


def test_parameters_are_validated():
    with pytest.raises(ConfigError, match="rho_m"):
        AvoidanceParams(-0.1, 5.0, 0.6, 0.35, 5.0, (0.0,), -1)
    with pytest.raises(ConfigError, match=r"pivot_factors\[1\]"):
        AvoidanceParams(0.3, 5.0, 0.6, 0.35, 5.0, (0.0, 1.5), -1)
    with pytest.raises(ConfigError, match="normal_rotation"):
        AvoidanceParams(0.3, 5.0, 0.6, 0.35, 5.0, (0.0,), 0)
    with pytest.raises(ConfigError, match="no preset"):
        load_preset("table9")


def test_the_critical_pairs_clearance_gradient_is_its_finite_difference(rig_cfg, setup):
    """The clearance gradient the avoidance hands the feasibility stage (d' = grad . q_a', the
    closest mode's evasion) against central differences of the critical clearance over the
    rigid poses at q_a +- eps e_k: the point's rigid Jacobian is exact, so they agree to the
    differences' own error (eps^2 x curvature, ~1e-10 here; 1e-6 relative allowed)."""
    from controller.control import _avoid as KA

    model, _ = setup
    av = Avoidance(rig_cfg, load_preset("table3"), model)
    eps = 1e-6
    for qa, hand in (((0.0, 0.0, 0.0), (1.0227, 0.4988)), ((0.05, -0.03, 0.3), (1.17, 0.33)),
                     ((0.02, 0.02, -0.7), (1.55, 0.27))):  # fmt: skip
        qa = np.array(qa)
        hands = np.array([[*hand, 0.02]])

        def clearance(q, hands=hands):
            return av.step(model.assemble(*q), q, hands).critical_distance_m

        clearance(qa)
        grad = av._a["out"][KA.OUT_GRAD : KA.OUT_GRAD + 3].copy()
        fd = np.array([(clearance(qa + eps * e) - clearance(qa - eps * e)) / (2 * eps) for e in np.eye(3)])
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
