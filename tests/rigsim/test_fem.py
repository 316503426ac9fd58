"""Euler-Bernoulli Hermite beam elements (rigsim.fem) against closed-form beam theory.

A uniform spring-steel strip on edge (the rig's sheet section) is modelled with 100 elements and
compared with the analytic cantilever and pinned-pinned eigenfrequencies and the static tip
deflection; the interpolation is checked against nodal values and exact cubics.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from rigsim import fem
from rigsim.errors import RigError

EPS = np.finfo(float).eps

# a uniform steel strip standing on edge: 8 cm high, 2 mm thick, 0.5 m long
E_PA, H_M, T_M, RHO, L_M = 200e9, 0.08, 0.002, 7900.0, 0.5
EI = E_PA * H_M * T_M**3 / 12.0
MU = RHO * H_M * T_M
N_EL = 100

# cantilever roots of 1 + cos(bL) cosh(bL) = 0
BETA_L_CANTILEVER = np.array([1.8751040687, 4.6940911330, 7.8547574382])


def strip(n_el: int = N_EL) -> fem.BeamFE:
    return fem.assemble([fem.BeamSegment(L_M, EI, MU, n_el)])


def analytic_omega(beta_l: np.ndarray) -> np.ndarray:
    """omega_n = (beta_n L)^2 / L^2 sqrt(EI / mu) [rad/s]."""
    return beta_l**2 / L_M**2 * np.sqrt(EI / MU)


def eig_roundoff_bound(fe: fem.BeamFE, fixed: list[int]) -> float:
    """Relative round-off bound on omega_1 of the generalized eigensolve: eps * lambda_max / lambda_1 / 2.

    A backward-stable solver perturbs K and M by eps relative to their norms, i.e. each
    eigenvalue by ~eps * lambda_max absolutely; omega = sqrt(lambda) halves the relative error.
    """
    free = np.setdiff1d(np.arange(fe.n_dof), fixed)
    lam = scipy.linalg.eigh(fe.stiffness[np.ix_(free, free)], fe.mass[np.ix_(free, free)], eigvals_only=True)
    return 0.5 * EPS * lam[-1] / lam[0]


def test_cantilever_first_three_frequencies_match_euler_bernoulli():
    """Clamped-free strip: omega_1..3 within 1e-5 (far inside the 0.1 % requirement) of the analytic values."""
    fe = strip()
    omega, _ = fem.eigenmodes(fe.stiffness, fe.mass, [0, 1], 3)
    rel = omega / analytic_omega(BETA_L_CANTILEVER) - 1.0
    # Discretisation: consistent-mass Hermite frequencies err by ~(beta_n h)^4 / 1440 (fitted on
    # coarse meshes, see the convergence test) -> <= 3e-8 for n = 3, h = L/100. Round-off of the
    # eigensolve: eps * lambda_max / lambda_1 / 2 ~ 3e-6 as an upper bound (the mesh's
    # lambda_max / lambda_1 ~ 3e10). 1e-5 covers both, and 0.1 % is the requirement.
    assert eig_roundoff_bound(fe, [0, 1]) < 1e-5
    np.testing.assert_array_less(np.abs(rel), 1e-5)


def test_cantilever_frequencies_converge_from_above_at_fourth_order():
    """Rayleigh-Ritz: FE frequencies are upper bounds and the error falls as h^4 (ratio 16 per halving)."""
    rel = {}
    for n_el in (10, 20):
        fe = strip(n_el)
        omega, _ = fem.eigenmodes(fe.stiffness, fe.mass, [0, 1], 3)
        rel[n_el] = omega / analytic_omega(BETA_L_CANTILEVER) - 1.0
    # on these coarse meshes the discretisation error (>= 1e-5 for mode 3) dwarfs round-off (~1e-13)
    assert np.all(rel[10] > 0) and np.all(rel[20] > 0)
    ratio = rel[10][2] / rel[20][2]
    # exact asymptotic ratio 2^4 = 16; the next term in (beta h)^2 lowers it by a few % at beta h ~ 0.8
    assert 14.0 < ratio < 17.0


def test_cantilever_static_tip_deflection_is_exact():
    """Tip load P: tip deflection P L^3 / 3EI and tip slope P L^2 / 2EI.

    Hermite cubics contain the exact (cubic) solution of a beam loaded only at nodes, so the FE
    answer is exact in exact arithmetic; the only error is the round-off of the linear solve,
    bounded by cond(K) * eps (~2e-6 here, observed ~1e-9) -- much tighter than 0.1 %.
    """
    fe = strip()
    p = 3.0
    load = np.zeros(fe.n_dof)
    load[-2] = p
    u = fem.static_solve(fe.stiffness, load, [0, 1])
    tol = np.linalg.cond(fe.stiffness[2:, 2:]) * EPS
    assert tol < 1e-5
    assert abs(u[-2] / (p * L_M**3 / (3 * EI)) - 1.0) < tol
    assert abs(u[-1] / (p * L_M**2 / (2 * EI)) - 1.0) < tol


def test_static_deflection_exact_on_coarse_mesh():
    """Exactness does not depend on the mesh: 3 elements, load at the tip, deflection along the beam.

    Analytic v(x) = P x^2 (3L - x) / (6 EI); cond(K) ~ 1e3 so round-off is ~1e-13.
    """
    fe = strip(3)
    load = np.zeros(fe.n_dof)
    load[-2] = 1.0
    u = fem.static_solve(fe.stiffness, load, [0, 1])
    x = np.linspace(0.0, L_M, 37)
    v = fem.interpolate(fe, u, x)[0]
    exact = x**2 * (3 * L_M - x) / (6 * EI)
    np.testing.assert_allclose(v, exact, rtol=0, atol=1e-12 * exact.max())


def test_pinned_pinned_first_frequency():
    """Simply supported strip: omega_1 = pi^2 / L^2 sqrt(EI / mu).

    Same error budget as the cantilever: discretisation ~(pi h / L)^4 / 1440 ~ 7e-11 and round-off
    <= eps lambda_max / lambda_1 / 2 (computed, ~1e-5 at most) -> 2e-5.
    """
    fe = strip()
    fixed = [0, fe.n_dof - 2]
    omega, vec = fem.eigenmodes(fe.stiffness, fe.mass, fixed, 1)
    assert eig_roundoff_bound(fe, fixed) < 2e-5
    assert abs(omega[0] / (np.pi**2 / L_M**2 * np.sqrt(EI / MU)) - 1.0) < 2e-5
    # the mode is the half sine: compare shapes normalised at mid-span (FE shape error O(h^4) ~ 1e-8)
    x = np.linspace(0.0, L_M, 41)
    v = fem.interpolate(fe, vec[:, 0], x)[0]
    v = v / fem.interpolate(fe, vec[:, 0], L_M / 2)[0, 0]
    np.testing.assert_allclose(v, np.sin(np.pi * x / L_M), atol=1e-6)


def test_eigenmodes_are_mass_orthonormal_and_satisfy_fixed_dofs():
    """Phi^T M Phi = I, Phi^T K Phi = diag(omega^2) (eigh normalisation), constrained dofs zero."""
    fe = strip()
    omega, vec = fem.eigenmodes(fe.stiffness, fe.mass, [0, 1], 3)
    np.testing.assert_allclose(vec.T @ fe.mass @ vec, np.eye(3), atol=1e-10)
    kk = vec.T @ fe.stiffness @ vec
    np.testing.assert_allclose(kk, np.diag(omega**2), rtol=1e-9, atol=1e-9 * omega[-1] ** 2)
    assert np.all(vec[[0, 1], :] == 0.0)


def two_segment_beam() -> fem.BeamFE:
    """Non-uniform mesh with an offset start, like link 2 (x from -0.6 to 0.4 m)."""
    return fem.assemble(
        [fem.BeamSegment(0.6, 2.0, 1.0, 7), fem.BeamSegment(0.4, 5.0, 3.0, 5)],
        x_start=-0.6,
    )


def test_segment_assembly_nodes_and_total_mass():
    """Nodes at the exact segment ends; 1^T M 1 is the total mass sum(mu_i L_i)."""
    fe = two_segment_beam()
    assert fe.x_nodes[0] == -0.6 and fe.x_nodes[7] == pytest.approx(0.0, abs=1e-15)
    assert fe.x_nodes[-1] == pytest.approx(0.4, abs=1e-15)
    one = fem.nodal_of_polynomial(fe, 0)
    assert one @ fe.mass @ one == pytest.approx(0.6 * 1.0 + 0.4 * 3.0, rel=1e-14)
    # rigid-body motions (constant, linear) store no strain energy
    lin = fem.nodal_of_polynomial(fe, 1)
    assert abs(lin @ fe.stiffness @ lin) < 1e-12 * np.abs(fe.stiffness).max()


def test_interpolate_reproduces_nodal_values():
    """At the nodes the interpolant returns the nodal deflection and slope (C1 continuity)."""
    fe = two_segment_beam()
    rng = np.random.default_rng(1)
    nodal = rng.normal(size=fe.n_dof)
    s = fem.interpolate(fe, nodal, fe.x_nodes)
    # xi is 0 or 1 at a node: the Hermite basis is 1/0 there up to round-off of (x - x_e) / L
    np.testing.assert_allclose(s[0], nodal[0::2], atol=1e-13)
    np.testing.assert_allclose(s[1], nodal[1::2], atol=1e-13)
    # several vectors at once
    many = rng.normal(size=(fe.n_dof, 3))
    out = fem.interpolate(fe, many, fe.x_nodes)
    assert out.shape == (3, len(fe.x_nodes), 3)
    np.testing.assert_allclose(out[0], many[0::2], atol=1e-13)


def test_interpolate_is_exact_for_cubics():
    """p(x) = 0.3 - 1.2 x + 2.5 x^2 - 4 x^3: deflection, slope and curvature exact between nodes."""
    fe = two_segment_beam()
    coef = [0.3, -1.2, 2.5, -4.0]
    nodal = sum(c * fem.nodal_of_polynomial(fe, k) for k, c in enumerate(coef))
    x = np.random.default_rng(2).uniform(-0.6, 0.4, 200)
    s = fem.interpolate(fe, nodal, x)
    p = np.polynomial.Polynomial(coef)
    # |p| and its derivatives are O(10); round-off of the Hermite sums is ~1e-14 per unit
    np.testing.assert_allclose(s[0], p(x), atol=1e-13)
    np.testing.assert_allclose(s[1], p.deriv(1)(x), atol=1e-12)
    # curvature carries 1/L^2 ~ 1e2: atol 1e-10
    np.testing.assert_allclose(s[2], p.deriv(2)(x), atol=1e-10)


def test_interpolate_and_polynomial_guards():
    """Degree > 3 is not Hermite-exact, points off the beam and bodies off a node are refused."""
    fe = two_segment_beam()
    with pytest.raises(RigError):
        fem.nodal_of_polynomial(fe, 4)
    with pytest.raises(RigError):
        fem.interpolate(fe, np.zeros(fe.n_dof), 0.41)
    with pytest.raises(RigError):
        fe.node_at(0.05)


def test_rigid_body_on_node_adds_its_kinetic_energy():
    """A body clamped to a node: T = 1/2 (m v^2 + 2 S v v' + I v'^2) adds exactly the 2x2 block."""
    fe = two_segment_beam()
    node = fe.node_at(0.4)
    body = fem.rigid_body_mass(0.8, 0.2, 0.07)
    M = fem.with_body(fe.mass, node, body)
    u = np.random.default_rng(3).normal(size=fe.n_dof)
    v, dv = u[2 * node], u[2 * node + 1]
    assert u @ M @ u - u @ fe.mass @ u == pytest.approx(0.8 * v * v + 2 * 0.2 * v * dv + 0.07 * dv * dv, rel=1e-12)
    assert not np.shares_memory(M, fe.mass)
