"""Eigenmodes of the flexible links (rigsim.modes) against beam theory and docs/rig.md.

Checked: the paper's statement that the first bending frequencies of links 2 and 3 are below
2.25 Hz; tip scaling; boundary conditions of the chord / tangent frames; the generalized
eigen-relations of the modal matrices; the first two frequencies of each link against the
*analytic* Euler-Bernoulli frequency equation with the attached rigid bodies (a determinant of the
boundary and transition conditions, solved by root finding, independent of the FE code); and the
rigid-body moments of the Gram matrix.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from rigsim import modes


def section(cfg, name: str) -> tuple[float, float]:
    """(EI, mu) from docs/rig.md: I = h t^3 / 12, mu = density h t."""
    sec = getattr(cfg.links, name)
    h = cfg.material.sheet_height_m
    return sec.youngs_modulus_pa * h * sec.thickness_m**3 / 12, cfg.material.density_kg_m3 * h * sec.thickness_m


def basis(beta: float, x: float) -> np.ndarray:
    """Rows: w, w', w'', w''' of [cos bx, sin bx, cosh bx, sinh bx] (general solution of EI w'''' = mu w^2 w)."""
    c, s, ch, sh = np.cos(beta * x), np.sin(beta * x), np.cosh(beta * x), np.sinh(beta * x)
    b = beta
    return np.array(
        [
            [c, s, ch, sh],
            [-b * s, b * c, b * sh, b * ch],
            [-(b**2) * c, -(b**2) * s, b**2 * ch, b**2 * sh],
            [b**3 * s, -(b**3) * c, b**3 * sh, b**3 * ch],
        ]
    )


def _det(rows: list[np.ndarray]) -> float:
    A = np.array(rows)
    return float(np.linalg.det(A / np.abs(A).max(axis=1, keepdims=True)))  # rows scaled to O(1)


def link3_frequency_determinant(cfg, omega: float) -> float:
    """Cantilever, gripper (m, J) at the tip.

    From T = 1/2 int mu w'^2 + 1/2 m w(L)'^2 + 1/2 J w'(L)'^2 the natural tip conditions are
    EI w''(L) = omega^2 J w'(L) and EI w'''(L) = -omega^2 m w(L); w(0) = w'(0) = 0.
    """
    ei, mu = section(cfg, "link3")
    L = cfg.geometry.link3_length_m
    m, J = cfg.masses.gripper_kg, cfg.masses.gripper_kgm2
    b = (mu * omega**2 / ei) ** 0.25
    B0, BL = basis(b, 0.0), basis(b, L)
    return _det([B0[0], B0[1], ei * BL[2] - omega**2 * J * BL[1], ei * BL[3] + omega**2 * m * BL[0]])


def link2_frequency_determinant(cfg, omega: float) -> float:
    """Two-part beam pinned at O2 and B with the motor-point rigid body (m, S, I about the tip).

    Part 21 on xi = x + l21 in [0, l21]: w = w'' = 0 at O2; at B both parts have w = 0 and share
    slope and bending moment (the pin reaction makes the shear jump). Tip body energy
    1/2 (m w^2 + 2 S w w' + I w'^2)' gives EI w''' = -omega^2 (m w + S w'), EI w'' = omega^2 (S w + I w').
    The body's m, S, I are recomputed here from docs/rig.md (stator, rotor, link 3 rigid, gripper).
    """
    g, ms = cfg.geometry, cfg.masses
    e1, m1 = section(cfg, "link21")
    e2, m2 = section(cfg, "link22")
    l3 = g.link3_length_m
    m3 = section(cfg, "link3")[1] * l3
    m = ms.motor_stator_kg + m3 + ms.gripper_kg
    S = m3 * l3 / 2 + ms.gripper_kg * l3
    I = ms.motor_rotor_kgm2 + m3 * l3**2 / 3 + ms.gripper_kg * l3**2 + ms.gripper_kgm2
    b1, b2 = (m1 * omega**2 / e1) ** 0.25, (m2 * omega**2 / e2) ** 0.25
    P0, P1 = basis(b1, 0.0), basis(b1, g.link21_length_m)
    Q0, QL = basis(b2, 0.0), basis(b2, g.link22_length_m)
    z = np.zeros(4)
    w2 = omega**2
    return _det(
        [
            np.r_[P0[0], z],
            np.r_[P0[2], z],
            np.r_[P1[0], z],
            np.r_[z, Q0[0]],
            np.r_[P1[1], -Q0[1]],
            np.r_[e1 * P1[2], -e2 * Q0[2]],
            np.r_[z, e2 * QL[3] + w2 * (m * QL[0] + S * QL[1])],
            np.r_[z, e2 * QL[2] - w2 * (S * QL[0] + I * QL[1])],
        ]
    )


def analytic_root_near(det, omega_guess: float) -> float:
    lo, hi = 0.99 * omega_guess, 1.01 * omega_guess
    assert det(lo) * det(hi) < 0, "no analytic eigenfrequency within 1 % of the FE one"
    return scipy.optimize.brentq(det, lo, hi, xtol=1e-12, rtol=1e-14)


@pytest.fixture(scope="module")
def m2(rig_cfg):
    return modes.link2_modes(rig_cfg, 2)


@pytest.fixture(scope="module")
def m3(rig_cfg):
    return modes.link3_modes(rig_cfg, 2)


def test_first_bending_frequencies_below_2_25_hz(m2, m3):
    """The paper: the first eigenfrequencies of links 2 and 3 are below 2.25 Hz."""
    assert 0.5 < m2.freqs_hz[0] < 2.25
    assert 0.5 < m3.freqs_hz[0] < 2.25
    assert np.all(np.diff(m2.freqs_hz) > 0) and np.all(np.diff(m3.freqs_hz) > 0)


def test_first_mode_scaled_to_unit_tip_deflection(m2, m3):
    """q_e2,1 is the motor-point deflection and q_e3,1 the gripper deflection [m]."""
    for m in (m2, m3):
        assert m.scaled_by_tip[0]
        # division by the interpolated tip value, re-interpolated: round-off only
        assert m.tip_deflection[0] == pytest.approx(1.0, abs=1e-14)
        assert m.shape_at(m.tip_x_m)[0, 0, 0] == pytest.approx(1.0, abs=1e-14)
    # a mode whose tip barely moves is scaled to unit peak deflection instead (module doc)
    for m in (m2, m3):
        for j, by_tip in enumerate(m.scaled_by_tip):
            if by_tip:
                assert m.tip_deflection[j] == pytest.approx(1.0, abs=1e-12)
            else:
                assert np.abs(m.shape_at(m.fe.x_nodes)[0, :, j]).max() == pytest.approx(1.0, abs=1e-12)


def test_boundary_conditions_of_the_frames(rig_cfg, m2, m3):
    """Link 2 chord frame: deflection 0 at O2 and B. Link 3 tangent frame: deflection and slope 0 at the motor."""
    g = rig_cfg.geometry
    s2 = m2.shape_at([-g.link21_length_m, 0.0])
    assert np.all(s2[0] == 0.0)  # fixed dofs are set to exactly zero
    s3 = m3.shape_at(0.0)
    assert np.all(s3[0] == 0.0) and np.all(s3[1] == 0.0)
    # pinned, not clamped: link 2 rotates at B (nonzero slope)
    assert np.all(np.abs(s2[1, 1]) > 0.1)


def test_modal_matrices_satisfy_the_eigen_relations(rig_cfg, m2, m3):
    """Phi^T K Phi = diag(omega_j^2 m_j) (stiffness orthogonal) and D = diag(2 zeta omega_j m_j)."""
    zeta = rig_cfg.modes.damping_ratio
    for m in (m2, m3):
        Kd = np.diag(m.stiffness)
        # exact in exact arithmetic; the eigensolver's round-off is bounded by ~eps lambda_max /
        # lambda_1 ~ 5e-6 for these meshes (see test_fem), observed <= 4e-8: tolerance 1e-5
        np.testing.assert_allclose(Kd, m.omega_rad_s**2 * m.modal_mass_kg, rtol=1e-5)
        off = m.stiffness - np.diag(Kd)
        # eigenvector orthogonality: same round-off budget (observed 3e-8 of sqrt(k_ii k_jj))
        assert np.all(np.abs(off) <= 1e-5 * np.sqrt(np.outer(Kd, Kd)))
        np.testing.assert_allclose(np.diag(m.damping), 2 * zeta * m.omega_rad_s * m.modal_mass_kg, rtol=1e-14)
        assert np.all(m.damping - np.diag(np.diag(m.damping)) == 0.0)


def test_link3_frequencies_match_cantilever_with_tip_body(rig_cfg, m3):
    """FE link 3 vs the analytic cantilever with the gripper's mass and rotary inertia at the tip.

    Discretisation ~(beta h)^4 / 1440 <= 1e-9 for these modes (h = 4.76 mm); eigensolver
    round-off bound eps lambda_max / lambda_1 / 2 ~ 3e-6 (observed ~2e-8): tolerance 1e-5.
    """
    for omega_fe in m3.omega_rad_s:
        omega = analytic_root_near(lambda w: link3_frequency_determinant(rig_cfg, w), omega_fe)
        assert abs(omega_fe / omega - 1) < 1e-5


def test_link2_frequencies_match_pinned_two_part_beam_with_motor_body(rig_cfg, m2):
    """FE link 2 (with the motor-point body) vs its analytic two-part frequency equation; same budget as link 3
    (round-off bound ~5e-6, observed ~1e-8)."""
    for omega_fe in m2.omega_rad_s:
        omega = analytic_root_near(lambda w: link2_frequency_determinant(rig_cfg, w), omega_fe)
        assert abs(omega_fe / omega - 1) < 1e-5


def test_link2_tip_body_collects_what_the_motor_point_carries(rig_cfg):
    """m = stator + link 3 + gripper, S = int s dm, I = rotor + link 3 about its base + gripper at l3
    + gripper inertia (docs/rig.md: everything the motor point carries, link 3 rigid and collinear)."""
    ms, l3 = rig_cfg.masses, rig_cfg.geometry.link3_length_m
    m3 = modes.link_mass(rig_cfg, "link3", l3)
    assert m3 == pytest.approx(7900 * 0.08 * 0.001 * 0.476, rel=1e-12)
    body = modes.link2_tip_body(rig_cfg)
    assert body[0, 0] == pytest.approx(ms.motor_stator_kg + m3 + ms.gripper_kg, rel=1e-14)
    assert body[0, 1] == body[1, 0] == pytest.approx(m3 * l3 / 2 + ms.gripper_kg * l3, rel=1e-14)
    assert body[1, 1] == pytest.approx(
        ms.motor_rotor_kgm2 + m3 * l3**2 / 3 + ms.gripper_kg * l3**2 + ms.gripper_kgm2, rel=1e-14
    )


def test_gram_matrix_rigid_moments(rig_cfg, m2, m3):
    """G over the basis [1, x, phi..]: mass, first and second moment of the links plus point masses (exact)."""
    g = rig_cfg.geometry
    _, mu21 = section(rig_cfg, "link21")
    _, mu22 = section(rig_cfg, "link22")
    l21, l22 = g.link21_length_m, g.link22_length_m
    pts = [(0.0, 2.1), (l22, 0.8)]
    G = m2.gram(pts)
    mass = mu21 * l21 + mu22 * l22 + 2.1 + 0.8
    first = -mu21 * l21**2 / 2 + mu22 * l22**2 / 2 + 0.8 * l22
    second = mu21 * l21**3 / 3 + mu22 * l22**3 / 3 + 0.8 * l22**2
    # the consistent mass matrix integrates products of cubics exactly: round-off only
    np.testing.assert_allclose([G[0, 0], G[0, 1], G[1, 1]], [mass, first, second], rtol=1e-12)
    # the point mass at the motor point enters the mode rows with phi(l22) = 1 for mode 1
    assert G[0, 2] - m2.gram([(0.0, 2.1)])[0, 2] == pytest.approx(0.8, rel=1e-12)
    assert np.allclose(G, G.T, rtol=0, atol=0)
    _, mu3 = section(rig_cfg, "link3")
    G3 = m3.gram([])
    L = g.link3_length_m
    np.testing.assert_allclose([G3[0, 0], G3[0, 1], G3[1, 1]], [mu3 * L, mu3 * L**2 / 2, mu3 * L**3 / 3], rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(G3) > 0)
