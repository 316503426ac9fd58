"""Physics of the flexible multibody model (rigsim.model) checked against independent computations.

Both variants, linear and second-order (rigsim.second_order), unless a test says otherwise:

* kinetic energy 1/2 q'^T M q' against a quadrature point cloud of the deformed links, with
  velocities from complex-step differentiation of a position function written here from docs/rig.md
  (not from the model's Gram matrices or kernel; the draw-in integrals of the second-order links
  by exact polynomial integration of the Hermite pieces, not the module's Gauss quadrature);
* M symmetric positive definite;
* every Jacobian and convective acceleration against finite differences of its own kinematics;
* f's Coriolis / centrifugal terms against Lagrange's equations with dM/dq by finite differences,
  the elastic forces against the gradient of the potential energy;
* the locked robot's frequencies against the one-beam FE reference; the middle pose of docs/rig.md.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from rigsim import fem, modes
from rigsim.errors import AssemblyError
from rigsim.model import N_RIGID, RobotModel

CASES = [(1, 1), (2, 2)]
VARIANTS = [(1, 1, False), (2, 2, False), (1, 1, True), (2, 2, True)]  # n2, n3, second_order
CS_H = 1e-30  # complex step: f(q + i h qd).imag / h is exact to round-off (no subtraction)
# exact to degree 11: |v|^2 is degree 6 for the linear links; with the draw-in, whose velocity
# q^T S(x) q' is degree 5 in x (S integrates the degree-4 phi_i' phi_j'), degree 10
GL_X, GL_W = np.polynomial.legendre.leggauss(6)


def _variant_id(c) -> str:
    return f"n2={c[0]},n3={c[1]}," + ("second_order" if c[2] else "linear")


@pytest.fixture(scope="module", params=VARIANTS, ids=_variant_id)
def model(rig_cfg, request) -> RobotModel:
    n2, n3, second_order = request.param
    return RobotModel(rig_cfg, n2, n3, second_order=second_order)


def random_states(model: RobotModel, seed: int, count: int = 6):
    """Admissible q (loop closed by assemble) and arbitrary velocities (the tree's M covers all q')."""
    rng = np.random.default_rng(seed)
    n2, n3 = model.n2, model.n3
    scale = np.r_[0.03, np.full(n2 - 1, 0.003), 0.03, np.full(n3 - 1, 0.003)]  # few cm / few mm
    for _ in range(count):
        qe = rng.uniform(-1, 1, n2 + n3) * scale
        q = model.assemble(rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(-1.2, 1.2), qe)
        qd = np.r_[rng.normal(0, 0.3, 2), rng.normal(0, 1.0, 3), rng.normal(0, 3.0, n2 + n3) * scale]
        yield q, qd


def slope_integrals(fe: fem.BeamFE, shapes: np.ndarray, x) -> np.ndarray:
    """S(x) (len(x), n, n) = integral from 0 to x of phi_i' phi_j', by exact integration of the
    polynomials: on an element of length L, phi(xi) is the Hermite cubic of its nodal values, so
    d phi / d xi = c0 + c1 xi + c2 xi^2 and the integral over [0, xi] of the product is a quintic."""
    xn = fe.x_nodes
    L = np.diff(xn)[:, None]
    idx = 2 * np.arange(len(xn) - 1)[:, None] + np.arange(4)[None, :]
    d0, d1, d2, d3 = (shapes[idx[:, k]] for k in range(4))  # (elements, n) each
    c = np.stack([d1 * L, -6 * d0 - 4 * d1 * L + 6 * d2 - 2 * d3 * L, 6 * d0 + 3 * d1 * L - 6 * d2 + 3 * d3 * L])
    prod = np.zeros((5, len(L), shapes.shape[1], shapes.shape[1]))
    for a in range(3):
        for b in range(3):
            prod[a + b] += np.einsum("ei,ej->eij", c[a], c[b])
    anti = prod / np.arange(1, 6)[:, None, None, None] / L[None, :, :, None]  # coefficients of xi^(k+1)

    def partial(e, xi):  # integral over [x_e, x_e + xi L] (d x = L d xi, phi' = p(xi) / L)
        return sum(anti[k, e] * xi[:, None, None] ** (k + 1) for k in range(5))

    whole = partial(np.arange(len(L)), np.ones(len(L)))
    cum = np.concatenate([np.zeros((1, *whole.shape[1:])), np.cumsum(whole, axis=0)])

    def from_start(xs):
        e = np.clip(np.searchsorted(xn, xs, side="right") - 1, 0, len(L) - 1)
        return cum[e] + partial(e, (xs - xn[e]) / L[e, 0])

    xq = np.atleast_1d(np.asarray(x, float))
    return from_start(xq) - from_start(np.zeros(1))


class Geometry:
    """Positions of every material point as plain numpy of q (complex q allowed), from docs/rig.md;
    in the second-order variant the inextensible links 2 and 3 draw in along their axes by
    1/2 q^T S(x) q (rigsim.second_order), S from :func:`slope_integrals`."""

    def __init__(self, model: RobotModel):
        g = model.cfg.geometry
        self.o, self.l1, self.l21, self.l22, self.l3 = (
            g.slider_b_offset_m,
            g.link1_length_m,
            g.link21_length_m,
            g.link22_length_m,
            g.link3_length_m,
        )
        self.n2, self.n3 = model.n2, model.n3
        self.fe2, self.sh2 = model.modes2.fe, model.modes2.shapes
        self.fe3, self.sh3 = model.modes3.fe, model.modes3.shapes
        self.psi2 = fem.interpolate(self.fe2, self.sh2, self.l22)[1, 0]  # link-2 mode slopes at the motor
        self.psi3 = fem.interpolate(self.fe3, self.sh3, self.l3)[1, 0]
        self.second_order = model.second_order

    def draw_in(self, fe, shapes, x, qe):
        """1/2 q^T S(x) q [m] (zero in the linear variant), x (len(x),)."""
        if not self.second_order:
            return 0.0 * x
        return 0.5 * np.einsum("xij,i,j->x", slope_integrals(fe, shapes, x), qe, qe)

    def split(self, q):
        return q[0], q[1], q[2], q[3], q[4], q[N_RIGID : N_RIGID + self.n2], q[N_RIGID + self.n2 :]

    @staticmethod
    def rot(angle, u, v):
        return np.stack([u * np.cos(angle) - v * np.sin(angle), u * np.sin(angle) + v * np.cos(angle)], axis=-1)

    def link1(self, q, x):
        """A + x R(alpha) e_x, x in [0, l1]."""
        a, _, al, *_ = self.split(q)
        x = np.atleast_1d(np.asarray(x, float))
        return np.stack([a + 0 * x, 0 * x], axis=-1) + self.rot(al, x, 0 * x)

    def link2(self, q, x):
        """B + R(beta) [x - draw-in, sum_j phi2_j(x) q2_j], x in [-l21, l22] (chord frame)."""
        _, b, _, be, _, q2, _ = self.split(q)
        x = np.atleast_1d(np.asarray(x, float))
        v = fem.interpolate(self.fe2, self.sh2, x)[0] @ q2
        u = x - self.draw_in(self.fe2, self.sh2, x, q2)
        return np.stack([self.o + b + 0 * x, 0 * x], axis=-1) + self.rot(be, u, v)

    def theta3(self, q):
        _, _, _, be, ga, q2, _ = self.split(q)
        return be + ga + self.psi2 @ q2

    def gripper_angle(self, q):
        return self.theta3(q) + self.psi3 @ self.split(q)[6]

    def link3(self, q, x):
        """P_M + R(theta3) [x - draw-in, sum_j phi3_j(x) q3_j], P_M = link 2 at x = l22 (tangent frame)."""
        x = np.atleast_1d(np.asarray(x, float))
        q3 = self.split(q)[6]
        v = fem.interpolate(self.fe3, self.sh3, x)[0] @ q3
        u = x - self.draw_in(self.fe3, self.sh3, x, q3)
        return self.link2(q, self.l22)[0] + self.rot(self.theta3(q), u, v)


def cs_velocity(fun, q, qd):
    return fun(q + 1j * CS_H * qd).imag / CS_H


def gauss_points(nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """6 Gauss-Legendre points and weights on every interval [nodes[e], nodes[e+1]]."""
    a, b = nodes[:-1, None], nodes[1:, None]
    return (0.5 * (a + b) + 0.5 * (b - a) * GL_X).ravel(), (0.5 * (b - a) * GL_W).ravel()


def cloud_kinetic_energy(cfg, geo: Geometry, q, qd) -> float:
    """T = sum 1/2 mu w |v|^2 over the links' quadrature points + lumped masses and inertias (docs/rig.md)."""
    mat, links, ms = cfg.material, cfg.links, cfg.masses

    def mu(name):
        return mat.density_kg_m3 * mat.sheet_height_m * getattr(links, name).thickness_m

    def sheet(fun, nodes, mus):
        x, w = gauss_points(nodes)
        v = cs_velocity(lambda qq: fun(qq, x), q, qd)
        return 0.5 * np.sum(np.repeat(mus, len(GL_X)) * w * np.sum(v**2, axis=1))

    def point(fun, x, m):
        return 0.5 * m * np.sum(cs_velocity(lambda qq: fun(qq, x), q, qd) ** 2)

    # own meshes with the element counts of rig.toml; the quadrature is exact only if the
    # element ends coincide with the FE nodes, where the mode shapes' cubic pieces change
    n21, n22 = links.link21.elements, links.link22.elements
    nodes2 = np.r_[np.linspace(-geo.l21, 0.0, n21 + 1), np.linspace(0.0, geo.l22, n22 + 1)[1:]]
    nodes3 = np.linspace(0.0, geo.l3, links.link3.elements + 1)
    np.testing.assert_allclose(nodes2, geo.fe2.x_nodes, atol=1e-15)
    np.testing.assert_allclose(nodes3, geo.fe3.x_nodes, atol=1e-15)
    T = sheet(geo.link1, np.array([0.0, geo.l1]), np.array([mu("link1")]))
    T += sheet(geo.link2, nodes2, np.r_[np.full(n21, mu("link21")), np.full(n22, mu("link22"))])
    T += sheet(geo.link3, nodes3, np.full(links.link3.elements, mu("link3")))
    T += point(geo.link1, 0.0, ms.slider_carriage_kg)  # carriage a at A
    T += point(geo.link2, 0.0, ms.slider_carriage_kg + ms.bearing_b_kg)  # carriage b + bearing at B
    T += point(geo.link1, geo.l1, ms.bearing_o2_kg)  # bearing O2 on link 1's tip
    T += point(geo.link2, geo.l22, ms.motor_stator_kg)  # stator at the motor point
    T += point(geo.link3, geo.l3, ms.gripper_kg)  # gripper at link 3's tip
    T += 0.5 * ms.motor_rotor_kgm2 * cs_velocity(geo.theta3, q, qd) ** 2
    T += 0.5 * ms.gripper_kgm2 * cs_velocity(geo.gripper_angle, q, qd) ** 2
    return float(T)


def test_kinetic_energy_equals_point_cloud(rig_cfg, model):
    """1/2 q'^T M q' == the kinetic energy of the deformed links integrated point by point.

    Both sides are exact (Gram matrices from the consistent mass matrix and exact quadratures,
    Gauss quadrature here exact for the degree-10 integrand, complex-step velocities exact); what
    remains is round-off of sums of ~2400 positive terms, ~1e-14 relative. 1e-12 leaves margin
    (and is tighter than 1e-8). In the second-order variant the draw-in terms carry ~1e-3 of T
    at these amplitudes (3 cm deflections: c w^2 ~ 1 mm, its rate ~ 2 c w w'), far above 1e-12.
    """
    geo = Geometry(model)
    worst = 0.0
    for q, qd in random_states(model, seed=11):
        for v in (qd, model.project_velocity(q, qd)):
            t_model = 0.5 * v @ model.mass_matrix(q) @ v
            t_cloud = cloud_kinetic_energy(rig_cfg, geo, q, v)
            worst = max(worst, abs(t_model / t_cloud - 1))
    assert worst < 1e-12, worst


def test_point_positions_and_jacobians_match_independent_geometry(model):
    """model.point(link, x, q) == the docs/rig.md geometry; its Jacobian == complex-step Jacobian of it.

    Positions O(1) m and Jacobian entries O(1): both are exact up to round-off, ~1e-15; atol 1e-12.
    """
    geo = Geometry(model)
    funs = {1: geo.link1, 2: geo.link2, 3: geo.link3}
    eye = np.eye(model.n)
    for q, _ in random_states(model, seed=12, count=3):
        for link, x in [(1, 0.0), (1, 0.42), (2, -0.6), (2, -0.31), (2, 0.4), (3, 0.0), (3, 0.2), (3, 0.476)]:
            r, J, _ = model.point(link, x, q)
            np.testing.assert_allclose(r, np.reshape(funs[link](q, x), 2), atol=1e-12)
            J_cs = np.column_stack(
                [np.reshape(cs_velocity(lambda qq, f=funs[link], x=x: f(qq, x), q, e), 2) for e in eye]
            )
            np.testing.assert_allclose(J, J_cs, atol=1e-12)
        ee = model.ee_pose(q)
        np.testing.assert_allclose(ee[:2], geo.link3(q, geo.l3)[0], atol=1e-12)
        assert ee[2] == pytest.approx(geo.gripper_angle(q), abs=1e-12)


def test_mass_matrix_symmetric_positive_definite(model):
    """M = M^T (to round-off of the kernel's summation order) and all eigenvalues > 0 (a kinetic energy)."""
    for q, _ in random_states(model, seed=13):
        M = model.mass_matrix(q)
        scale = np.abs(M).max()
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15 * scale)
        eig = np.linalg.eigvalsh(M)
        # eigenvalues mix kg, kg m, kg m^2; the smallest (~3e-5 of the largest, a rotary inertia
        # of the sheets and gripper) is far above round-off ~1e-16 of the largest
        assert eig[0] > 1e-6 * eig[-1], eig
        np.linalg.cholesky(M)


@pytest.mark.parametrize("n2, n3", CASES)
def test_mass_and_forces_on_filled_vectors_equals_the_full_evaluation(rig_cfg, n2, n3):
    """mass_and_forces_filled (val, jac of q kept, conv refilled for q') gives the same bits
    (the controller's linear inverse model uses it)."""
    from rigsim import kernels as K
    model = RobotModel(rig_cfg, n2, n3)
    p, w = model.params, model.ws
    for q, qd in random_states(model, 5, 3):
        M, f = model.mass_and_forces(q, qd)
        K.vectors(q, np.ones(model.n), p.geo, p.n2, p.n3, p.phi2t, p.psi2t, w["val"], w["jac"], w["conv"])
        K.mass_and_forces_filled(
            q, qd, p.geo, p.n2, p.n3, p.phi2t, p.psi2t, p.psi3t, p.G1, p.G2, p.G3, p.rot_inertia, p.Ke, p.De,
            w["val"], w["jac"], w["conv"], w["g3"], w["Y"], w["M"], w["F"],
        )  # fmt: skip
        np.testing.assert_array_equal(w["M"], M)
        np.testing.assert_array_equal(w["F"], f)


def central_jacobian(fun, q, h):
    cols = [(np.atleast_1d(fun(q + h * e)) - np.atleast_1d(fun(q - h * e))) / (2 * h) for e in np.eye(len(q))]
    return np.column_stack(cols)


# Central first differences with h = 1e-6: truncation h^2/6 |d^3 r/dq^3| <= 2e-13 (lengths <= 1.5 m,
# mode slopes psi <= 3 rad/m, so |r'''| <= ~10 m) plus round-off ~eps |r| / h ~ 3e-10 for |r| ~ 1.5 m.
FD_H, FD_ATOL = 1e-6, 2e-9


def test_point_jacobian_equals_finite_differences(model):
    """dr/dq of material points on all three links == central differences of model.point."""
    for q, _ in random_states(model, seed=14, count=3):
        for link, x in [(1, 0.42), (2, -0.6), (2, 0.13), (2, 0.4), (3, 0.1), (3, 0.476)]:
            _, J, _ = model.point(link, x, q)
            J_fd = central_jacobian(lambda qq, link=link, x=x: model.point(link, x, qq)[0], q, FD_H)
            np.testing.assert_allclose(J, J_fd, rtol=0, atol=FD_ATOL)


def test_constraint_jacobian_and_angle_gradients_equal_finite_differences(model):
    """C == dc/dq and the cross-section angle gradients == d(angle)/dq; ee_pose == point(3, l3) + angle."""
    for q, _ in random_states(model, seed=15, count=3):
        _, C, _ = model.constraint(q)
        np.testing.assert_allclose(C, central_jacobian(lambda qq: model.constraint(qq)[0], q, FD_H), atol=FD_ATOL)
        for link, x in [(1, 0.3), (2, -0.2), (2, 0.4), (3, 0.0), (3, 0.476)]:
            _, grad = model.point_angle(link, x, q)
            # the angle is linear in q: FD is exact up to round-off eps |theta| / h ~ 1e-9
            fd = central_jacobian(lambda qq, link=link, x=x: model.point_angle(link, x, qq)[0], q, FD_H)[0]
            np.testing.assert_allclose(grad, fd, atol=FD_ATOL)
        # ee_pose is the gripper point and its cross-section angle
        l3 = model.cfg.geometry.link3_length_m
        th, _ = model.point_angle(3, l3, q)
        np.testing.assert_array_equal(model.ee_pose(q), np.r_[model.point(3, l3, q)[0], th])


# Second differences along q(t) = q0 + qd t (q'' = 0): truncation h^2/12 |r''''| with |r''''| <~ l omega^4
# <~ 1.5 m * (3 rad/s)^4 ~ 120 m/s^4 (sampled rates reach ~3 rad/s) -> 1e-7, plus round-off
# 4 eps |r| / h^2 ~ 1.3e-7 for |r| ~ 1.5 m; h = 1e-4 balances the two, bound ~2.5e-7 -> atol 1e-6
# (|w|, |c''| ~ 1-4 m/s^2; a wrong convective term would be off by O(1) m/s^2).
SD_H, SD_ATOL = 1e-4, 1e-6


def second_difference(fun, q, qd, h=SD_H):
    return (fun(q + h * qd) - 2 * fun(q) + fun(q - h * qd)) / h**2


def test_constraint_cdd_equals_second_derivative_along_motion(model):
    """c'' = C' q' is d^2 c / dt^2 along a uniform motion q0 + qd t."""
    for q, qd in random_states(model, seed=16):
        _, _, cdd = model.constraint(q, qd)
        np.testing.assert_allclose(cdd, second_difference(lambda qq: model.constraint(qq)[0], q, qd), atol=SD_ATOL)


def test_point_convective_acceleration_equals_second_derivative_along_motion(model):
    """w = J' q' of model.point is d^2 r / dt^2 along q0 + qd t (centripetal + Coriolis of the modes)."""
    for q, qd in random_states(model, seed=17):
        for link, x in [(1, 0.42), (2, -0.6), (2, 0.4), (3, 0.2), (3, 0.476)]:
            _, _, w = model.point(link, x, q, qd)
            fd = second_difference(lambda qq, link=link, x=x: model.point(link, x, qq)[0], q, qd)
            np.testing.assert_allclose(w, fd, atol=SD_ATOL)


@pytest.mark.parametrize("second_order", [False, True], ids=["linear", "second_order"])
def test_coriolis_forces_follow_from_lagrange_equations(rig_cfg, second_order):
    """Without damping, f - f(q, 0) == -(dM/dt) q' + 1/2 d(q'^T M q')/dq (dM by central differences).

    h = 1e-5: truncation h^2/6 |d^3(q'^T M q')/dq^3| <~ 2e-9 (|q'^T M q'| <~ 10 J, trig in the
    angles, psi^3 ~ 20 in q_e2, quadratic in q_e3 -- quartic with the draw-in, whose third
    derivatives ~ S^2 q ~ 1 1/m^3 are smaller) and round-off eps |q'^T M q'| / h ~ 2e-10;
    tolerance 1e-8 of the force scale (forces ~1 N; a wrong Coriolis factor would be off by O(1) N).
    """
    model = RobotModel(rig_cfg, 2, 2, damping=False, second_order=second_order)
    h = 1e-5
    for q, qd in random_states(model, seed=18):
        M, f = model.mass_and_forces(q, qd)
        _, f0 = model.mass_and_forces(q, np.zeros(model.n))
        f_conv = f - f0
        Mdot_qd = (model.mass_matrix(q + h * qd) - model.mass_matrix(q - h * qd)) @ qd / (2 * h)
        grad_T2 = np.array(
            [
                (qd @ model.mass_matrix(q + h * e) @ qd - qd @ model.mass_matrix(q - h * e) @ qd) / (2 * h)
                for e in np.eye(model.n)
            ]
        )
        lagrange = -Mdot_qd + 0.5 * grad_T2
        np.testing.assert_allclose(f_conv, lagrange, rtol=0, atol=1e-8 * max(1.0, np.abs(lagrange).max()))
        # at rest the only force is elastic: no velocity, no Coriolis term
        assert np.all(f0[:N_RIGID] == 0.0)
        if not second_order:
            np.testing.assert_allclose(f0[N_RIGID:], -model.params.Ke @ q[N_RIGID:], rtol=1e-14)


@pytest.mark.parametrize("second_order", [False, True], ids=["linear", "second_order"])
def test_elastic_forces_are_the_gradient_of_the_potential(rig_cfg, second_order):
    """f(q, 0) on q_e == -dV/dq_e, V = model.energy's potential (with the stiffening V4 of the
    second-order variant), by the five-point central difference.

    V is a polynomial of degree <= 4 in q_e, for which the five-point stencil
    (-V(2h) + 8 V(h) - 8 V(-h) + V(-2h)) / 12 h is exact: what remains is round-off,
    ~ 3 eps V / h = 1e-11 N for V ~ 10 J and h = 1e-3 m. Deflections up to 5 cm at the motor and
    15 cm at the gripper (a third of link 3's length, where V4 is several % of V), forces up to
    ~100 N: a tolerance of 1e-9 N leaves margin, and a stiffening force off by a factor (or with
    a wrongly symmetrised tensor) fails by far.
    """
    model = RobotModel(rig_cfg, 2, 2, damping=False, second_order=second_order)
    rng = np.random.default_rng(21)
    h = 1e-3
    zero = np.zeros(model.n)

    def potential(q):
        return model.energy(q, zero)[1]

    for _ in range(4):
        qe = rng.uniform(-1, 1, 4) * np.array([0.05, 0.005, 0.15, 0.01])
        q = model.assemble(0.03, -0.02, 0.4, qe)
        _, f0 = model.mass_and_forces(q, zero)
        grad = np.zeros(4)
        for i in range(4):
            e = np.zeros(model.n)
            e[N_RIGID + i] = h
            grad[i] = (-potential(q + 2 * e) + 8 * potential(q + e) - 8 * potential(q - e) + potential(q - 2 * e)) / (
                12 * h
            )
        np.testing.assert_allclose(f0[N_RIGID:], -grad, rtol=0, atol=1e-9)


@pytest.mark.parametrize("n2, n3", CASES)
def test_locked_robot_frequencies_match_one_beam_fe(rig_cfg, n2, n3):
    """Actuators locked at the middle pose: Ke w = omega^2 M[5:, 5:] w vs modes.locked_robot_fe_hz.

    Linearised at q_e = 0 the reduced model is a Ritz approximation of the locked one-beam FE
    model (same elements, link 3 clamped in link 2's tip tangent), so its frequencies are upper
    bounds (up to eigensolver round-off ~1e-6) and the modal truncation error must stay below 1 %.
    """
    model = RobotModel(rig_cfg, n2, n3)
    q = model.assemble(0.0, 0.0, 0.0)
    M = model.mass_matrix(q)
    omega2 = scipy.linalg.eigh(model.params.Ke, M[N_RIGID:, N_RIGID:], eigvals_only=True)
    f_model = np.sqrt(omega2[:2]) / (2 * np.pi)
    f_ref = modes.locked_robot_fe_hz(rig_cfg, 2)
    rel = f_model / f_ref - 1
    assert np.all(np.abs(rel) < 0.01), rel
    assert np.all(rel > -1e-6), rel


def test_middle_pose_reproduces_rig_md(rig_cfg):
    """docs/rig.md: alpha ~ -68.4 deg, beta ~ 40.6 deg, O2 ~ (0.155, -0.391) m, motor ~ (0.914, 0.260) m,
    gripper ~ (1.275, 0.570) m, and the loop closed."""
    model = RobotModel(rig_cfg, 1, 1)
    q = model.assemble(0.0, 0.0, 0.0)
    # printed to 0.1 deg and 1 mm: half a unit of the last printed digit
    assert np.degrees(q[2]) == pytest.approx(-68.4, abs=0.05)
    assert np.degrees(q[3]) == pytest.approx(40.6, abs=0.05)
    np.testing.assert_allclose(model.point(1, rig_cfg.geometry.link1_length_m, q)[0], [0.155, -0.391], atol=5e-4)
    np.testing.assert_allclose(model.point(2, -rig_cfg.geometry.link21_length_m, q)[0], [0.155, -0.391], atol=5e-4)
    np.testing.assert_allclose(model.point(2, rig_cfg.geometry.link22_length_m, q)[0], [0.914, 0.260], atol=5e-4)
    np.testing.assert_allclose(model.ee_pose(q)[:2], [1.275, 0.570], atol=5e-4)
    assert np.abs(model.constraint(q)[0]).max() < 1e-12


def test_assembly_closes_the_loop_over_the_actuator_ranges(model):
    """c(q) = 0 (closed form, round-off ~1e-16 m) at random and corner poses, O2 behind the rail."""
    acts = model.cfg.actuators
    corners = [(sa * acts.a.range_m, sb * acts.b.range_m) for sa in (-1, 1) for sb in (-1, 1)]
    for q, _ in random_states(model, seed=19):
        assert np.abs(model.constraint(q)[0]).max() < 1e-12
    for a, b in corners:
        q = model.assemble(a, b, 0.3)
        assert np.abs(model.constraint(q)[0]).max() < 1e-12
        assert model.point(1, model.cfg.geometry.link1_length_m, q)[0][1] < 0


@pytest.mark.parametrize("a, b", [(-0.3, 0.2), (0.3, -0.15), (float("nan"), 0.0)])
def test_assembly_error_when_loop_cannot_close(rig_cfg, a, b):
    """|AB| outside (|l1 - l21|, l1 + l21) = (0.18, 1.02) m, or non-finite: no O2 exists."""
    model = RobotModel(rig_cfg, 1, 1)
    with pytest.raises(AssemblyError):
        model.assemble(a, b, 0.0)
