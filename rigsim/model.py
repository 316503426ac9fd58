"""The flexible multibody model of the rig (floating frame of reference, paper Sec. 4.1, eq. 16).

Coordinates ``q = [a, b, alpha, beta, gamma, q_e2 (n2), q_e3 (n3)]``: slider positions [m] from
their middle positions, absolute angles alpha (link 1), beta (link 2 chord frame) and the
relative motor angle gamma [rad], and the modal coordinates of links 2 and 3 [m] (see
:mod:`rigsim.modes`). Inertial frame: x along the rail, origin at slider a's middle, y towards
the workspace, angles counter-clockwise.

    M(q) q'' = f(q, q') + B u + C(q)^T lambda,    c(q) = 0                         (16)

u = [F_a, F_b, tau_gamma] [N, N, N m]; B selects a, b and gamma (the motor torque acts on the
relative angle, its reaction on link 2 comes with the coordinate). c (2) is the loop closure at
O2 (17). Derivation and kernel: :mod:`rigsim.kernels`.

Two variants of the same links, chosen by ``second_order`` (one flag in the parameters, read by
every kernel): the *linear* model of the paper (the controller's inverse model) and the
*second-order* one (:mod:`rigsim.second_order`, the simulated rig's default), which adds the axial
foreshortening of the bent, inextensible links 2 and 3 to every material point, the motor point,
the gripper and the chord O2-B of the loop closure, and the geometric stiffening of the bending
energy to fourth order; its linearisation at q_e = 0 is the linear model. Neglected in both, as
docs/rig.md says: rotary inertia of the sheets' cross-sections, axial (extensional) deformation,
gravity (the robot lies on a table); the linear model also neglects geometric stiffening.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigsim import kernels as K
from rigsim import second_order as SO
from rigsim.config import RigConfig
from rigsim.errors import AssemblyError, RigError
from rigsim.modes import LinkModes, link2_modes, link3_modes, link_mass
from rigsim.numerics.flat import FlatBuffer

N_RIGID = K.N_RIGID
IDX_A, IDX_B, IDX_ALPHA, IDX_BETA, IDX_GAMMA = 0, 1, 2, 3, 4
ACTUATED = (IDX_A, IDX_B, IDX_GAMMA)
LINKS = (1, 2, 3)


@dataclass(frozen=True)
class ModelParams:
    """Numeric parameters of one model variant, as the kernels take them."""

    geo: np.ndarray  # o, l1, l21, l22, l3 [m]
    n2: int
    n3: int
    phi2t: np.ndarray  # link 2 mode deflections at the motor point
    psi2t: np.ndarray  # link 2 mode slopes at the motor point [rad/m]
    psi3t: np.ndarray  # link 3 mode slopes at the gripper [rad/m]
    G1: np.ndarray
    G2: np.ndarray
    G3: np.ndarray
    rot_inertia: np.ndarray  # rotor, gripper [kg m^2]
    Ke: np.ndarray  # (n2+n3)^2 [N/m]
    De: np.ndarray  # (n2+n3)^2 [N s/m]
    # second order (rigsim.second_order); present in both variants, used if second_order
    second_order: bool
    cM2: np.ndarray  # (P2,) pair coefficients N_p of link 2 at the motor point [1/m]
    cO2: np.ndarray  # (P2,) pair coefficients N_p of link 2 at O2 (x = -l21) [1/m]
    Gx2: np.ndarray  # extended Gram matrices of links 2 and 3, basis [1, x, phi, N_p]
    Gx3: np.ndarray
    E2: np.ndarray  # (n2,)*4 stiffening tensors [N/m^2]: V4 = 1/2 E qqqq
    E3: np.ndarray

    def flat(self) -> FlatBuffer:
        """The parameters packed for the kernels (row order :data:`rigsim.kernels.PARAM_NAMES`)."""
        arrays = {
            "geo": self.geo,
            "phi2t": self.phi2t,
            "psi2t": self.psi2t,
            "psi3t": self.psi3t,
            "G1": self.G1,
            "G2": self.G2,
            "G3": self.G3,
            "rot": self.rot_inertia,
            "Ke": self.Ke,
            "De": self.De,
            "order": np.array([2.0 if self.second_order else 1.0]),
            "cM2": self.cM2,
            "cO2": self.cO2,
            "Gx2": self.Gx2,
            "Gx3": self.Gx3,
            "F2": SO.stiffening_force_tensor(self.E2),
            "F3": SO.stiffening_force_tensor(self.E3),
        }
        fb = FlatBuffer([(name, arrays[name].shape) for name in K.PARAM_NAMES])
        for name, arr in arrays.items():
            fb.set(name, arr)
        return fb


def new_workspace(n: int, n2: int, n3: int) -> FlatBuffer:
    """Preallocated scratch for the kernels: reused by every evaluation, never reallocated."""
    return FlatBuffer(K.work_shapes(n, n2, n3))


def _link1_gram(cfg: RigConfig) -> np.ndarray:
    l1 = cfg.geometry.link1_length_m
    m_rod = link_mass(cfg, "link1", l1)
    m_a = cfg.masses.slider_carriage_kg
    m_o2 = cfg.masses.bearing_o2_kg
    return np.array(
        [
            [m_a + m_rod + m_o2, m_rod * l1 / 2 + m_o2 * l1],
            [m_rod * l1 / 2 + m_o2 * l1, m_rod * l1**2 / 3 + m_o2 * l1**2],
        ]
    )


def _second_order_terms(
    cfg: RigConfig,
    modes2: LinkModes,
    modes3: LinkModes,
    link2: tuple[np.ndarray, list[tuple[float, float]]],
    link3: tuple[np.ndarray, list[tuple[float, float]]],
    enabled: bool,
) -> dict[str, np.ndarray]:
    """The second-order parameters of :class:`ModelParams` (rigsim.second_order); zeros of their
    shapes for the linear variant, whose kernels never read them (saves ~30 ms a model)."""
    n2, n3 = modes2.n, modes3.n
    p2, p3 = SO.pair_count(n2), SO.pair_count(n3)
    if not enabled:
        return {"cM2": np.zeros(p2), "cO2": np.zeros(p2), "Gx2": np.zeros((2 + n2 + p2,) * 2),
                "Gx3": np.zeros((2 + n3 + p3,) * 2), "E2": np.zeros((n2,) * 4), "E3": np.zeros((n3,) * 4)}
    g = cfg.geometry
    return {
        "cM2": SO.pair_coefficients(modes2, g.link22_length_m)[0],
        "cO2": SO.pair_coefficients(modes2, -g.link21_length_m)[0],
        "Gx2": SO.extended_gram(modes2, *link2),
        "Gx3": SO.extended_gram(modes3, *link3),
        "E2": SO.stiffening_tensor(modes2),
        "E3": SO.stiffening_tensor(modes3),
    }


class RobotModel:
    """The rig's equations of motion with ``n2`` / ``n3`` retained modes of links 2 / 3.

    Evaluation methods return fresh arrays (for tests and tools); the hot paths call the kernels
    with :attr:`flat_params` and a :func:`new_workspace` buffer directly. ``second_order``
    selects the variant (module doc); the default is the linear model of the paper.
    """

    def __init__(self, cfg: RigConfig, n2: int, n3: int, *, damping: bool = True, second_order: bool = False) -> None:
        self.cfg = cfg
        self.modes2: LinkModes = link2_modes(cfg, n2)
        self.modes3: LinkModes = link3_modes(cfg, n3)
        g = cfg.geometry
        m = cfg.masses
        geo = np.array([g.slider_b_offset_m, g.link1_length_m, g.link21_length_m, g.link22_length_m, g.link3_length_m])
        masses2 = [(0.0, m.slider_carriage_kg + m.bearing_b_kg), (g.link22_length_m, m.motor_stator_kg)]
        masses3 = [(g.link3_length_m, m.gripper_kg)]
        G2 = self.modes2.gram(masses2)
        G3 = self.modes3.gram(masses3)
        ne = n2 + n3
        Ke = np.zeros((ne, ne))
        De = np.zeros((ne, ne))
        Ke[:n2, :n2] = self.modes2.stiffness
        Ke[n2:, n2:] = self.modes3.stiffness
        if damping:
            De[:n2, :n2] = self.modes2.damping
            De[n2:, n2:] = self.modes3.damping
        self.params = ModelParams(
            geo=geo,
            n2=n2,
            n3=n3,
            phi2t=np.ascontiguousarray(self.modes2.tip_deflection),
            psi2t=np.ascontiguousarray(self.modes2.tip_slope),
            psi3t=np.ascontiguousarray(self.modes3.tip_slope),
            G1=_link1_gram(cfg),
            G2=G2,
            G3=G3,
            rot_inertia=np.array([m.motor_rotor_kgm2, m.gripper_kgm2]),
            Ke=Ke,
            De=De,
            second_order=second_order,
            **_second_order_terms(cfg, self.modes2, self.modes3, (G2, masses2), (G3, masses3), second_order),
        )
        self.n = N_RIGID + ne
        self.B = np.zeros((self.n, 3))
        for col, idx in enumerate(ACTUATED):
            self.B[idx, col] = 1.0
        self.flat_params = self.params.flat()
        self.ws = new_workspace(self.n, n2, n3)
        self._polyline_coefs: dict[tuple[int, int], tuple[int, np.ndarray]] = {}

    # --- layout -------------------------------------------------------------------------------
    @property
    def n2(self) -> int:
        return self.params.n2

    @property
    def second_order(self) -> bool:
        return self.params.second_order

    @property
    def n3(self) -> int:
        return self.params.n3

    def slice_qe2(self) -> slice:
        return slice(N_RIGID, N_RIGID + self.n2)

    def slice_qe3(self) -> slice:
        return slice(N_RIGID + self.n2, self.n)

    def _check(self, q: np.ndarray, qd: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.zeros(self.n) if qd is None else np.ascontiguousarray(qd, dtype=float)
        if q.shape != (self.n,) or qd.shape != (self.n,):
            raise RigError(f"q and qd must have shape ({self.n},), got {q.shape} and {qd.shape}")
        return q, qd

    def _fill(self, q: np.ndarray, qd: np.ndarray) -> FlatBuffer:
        p, w = self.flat_params, self.ws
        K.model_vectors(q, qd, p.buf, p.layout, w.buf, w.layout)
        return w

    # --- equations of motion ------------------------------------------------------------------
    def mass_and_forces(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M(q) [n, n], f(q, q') [n]) of eq. (16)."""
        q, qd = self._check(q, qd)
        p, w = self.flat_params, self.ws
        K.model_mass_and_forces(q, qd, p.buf, p.layout, w.buf, w.layout)
        return w["M"].copy(), w["F"].copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        return self.mass_and_forces(q, np.zeros(self.n))[0]

    def constraint(self, q: np.ndarray, qd: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(c(q) [m] (2,), C = dc/dq (2, n), c'' = C' q' [m/s^2] (2,)) of eq. (17)."""
        q, qd = self._check(q, qd)
        w = self._fill(q, qd)
        p = self.flat_params
        K.model_constraint(p.buf, p.layout, w.buf, w.layout)
        return w["c"].copy(), w["C"].copy(), w["cdd"].copy()

    def energy(self, q: np.ndarray, qd: np.ndarray) -> tuple[float, float]:
        """(kinetic, elastic potential) energy [J]; the potential includes the geometric stiffening
        V4 of the second-order variant."""
        M, _ = self.mass_and_forces(q, qd)
        qe = np.asarray(q)[N_RIGID:]
        v = 0.5 * float(qe @ self.params.Ke @ qe)
        if self.second_order:
            p = self.params
            v += SO.stiffening_energy(p.E2, qe[: self.n2]) + SO.stiffening_energy(p.E3, qe[self.n2 :])
        return 0.5 * float(qd @ M @ qd), v

    # --- kinematics ---------------------------------------------------------------------------
    def point_coefficients(self, link: int, x: float) -> tuple[int, np.ndarray, np.ndarray]:
        """(first vector index, position coefficients, angle gradient) of the material point at
        ``x`` [m] along ``link``'s frame x-axis: r = sum_k coef_k v_k, theta = grad . q.

        In the second-order variant the coefficients also hold the link's pair vectors' N_p(x)
        (link 3's follow its modes; link 2's come last, after zeros for the rows between)."""
        n2 = self.n2
        grad = np.zeros(self.n)
        if link == 1:
            grad[IDX_ALPHA] = 1.0
            return 0, np.array([1.0, x]), grad
        if link == 2:
            s = self.modes2.shape_at(x)
            grad[IDX_BETA] = 1.0
            grad[self.slice_qe2()] = s[1, 0]
            coef = np.concatenate([[1.0, x], s[0, 0]])
            if self.second_order:
                k2 = 6 + n2 + self.n3 + SO.pair_count(self.n3)  # link 2's first pair vector
                coef = np.concatenate([coef, np.zeros(k2 - 4 - n2), SO.pair_coefficients(self.modes2, x)[0]])
            return 2, coef, grad
        if link == 3:
            s = self.modes3.shape_at(x)
            grad[IDX_BETA] = 1.0
            grad[IDX_GAMMA] = 1.0
            grad[self.slice_qe2()] = self.params.psi2t
            grad[self.slice_qe3()] = s[1, 0]
            coef = np.concatenate([[1.0, x], s[0, 0]])
            if self.second_order:
                coef = np.concatenate([coef, SO.pair_coefficients(self.modes3, x)[0]])
            return 4 + n2, coef, grad
        raise RigError(f"link must be one of {LINKS}, got {link!r}")

    def point(
        self, link: int, x: float, q: np.ndarray, qd: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position r [m] (2,), Jacobian dr/dq (2, n) and convective acceleration J' q' (2,)
        of the material point at ``x`` on ``link``, in the inertial frame."""
        q, qd = self._check(q, qd)
        k0, coef, _ = self.point_coefficients(link, x)
        w = self._fill(q, qd)
        K.point_combination(coef, k0, w["val"], w["jac"], w["conv"], w["r"], w["J"], w["w"])
        return w["r"].copy(), w["J"].copy(), w["w"].copy()

    def point_angle(self, link: int, x: float, q: np.ndarray) -> tuple[float, np.ndarray]:
        """Cross-section angle [rad] at ``x`` on ``link`` and its (constant) gradient (n,)."""
        _, _, grad = self.point_coefficients(link, x)
        return float(grad @ np.asarray(q, dtype=float)), grad

    def ee_pose(self, q: np.ndarray) -> np.ndarray:
        """End-effector pose [x, y, theta] (gripper point and its cross-section angle)."""
        l3 = self.cfg.geometry.link3_length_m
        r, _, _ = self.point(3, l3, q)
        th, _ = self.point_angle(3, l3, q)
        return np.array([r[0], r[1], th])

    def vector_values(self, q: np.ndarray) -> np.ndarray:
        """The vector functions v_k(q) (K, 2) of :mod:`rigsim.kernels`; a material point with
        :meth:`point_coefficients` (k0, coef) is at ``coef @ v[k0 : k0 + len(coef)]``."""
        q, _ = self._check(q)
        return self._fill(q, np.zeros(self.n))["val"].copy()

    def vector_values_along(self, Q: np.ndarray) -> np.ndarray:
        """:meth:`vector_values` for every row of Q (N, n) at once: (N, K, 2)."""
        Q = np.ascontiguousarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.n:
            raise RigError(f"Q must have shape (N, {self.n}), got {Q.shape}")
        p, w = self.flat_params, self.ws
        out = np.empty((Q.shape[0], *w["val"].shape))
        K.model_vectors_along(Q, p.buf, p.layout, w.buf, w.layout, np.zeros(self.n), out)
        return out

    def link_polyline(self, link: int, q: np.ndarray, num: int = 50) -> np.ndarray:
        """(num, 2) points [m] of the deformed link, equally spaced along its frame x-axis, for
        drawing. Every point of a link combines the same vector functions, so this is one
        (num, L) @ (L, 2) product with coefficients cached per (link, num)."""
        key = (link, num)
        if key not in self._polyline_coefs:
            g = self.cfg.geometry
            lo, hi = {1: (0.0, g.link1_length_m), 2: (-g.link21_length_m, g.link22_length_m)}.get(
                link, (0.0, g.link3_length_m)
            )
            rows = [self.point_coefficients(link, float(x)) for x in np.linspace(lo, hi, num)]
            self._polyline_coefs[key] = (rows[0][0], np.array([c for _, c, _ in rows]))
        k0, C = self._polyline_coefs[key]
        q, _ = self._check(q)
        w = self._fill(q, np.zeros(self.n))
        return C @ w["val"][k0 : k0 + C.shape[1]]

    # --- assembly -----------------------------------------------------------------------------
    def assemble(self, a: float, b: float, gamma: float, qe: np.ndarray | None = None) -> np.ndarray:
        """q with the passive angles solving c(q) = 0 in the configured elbow mode (docs/rig.md)."""
        q = np.zeros(self.n)
        q[IDX_A], q[IDX_B], q[IDX_GAMMA] = a, b, gamma
        if qe is not None:
            q[N_RIGID:] = qe
        q[IDX_ALPHA], q[IDX_BETA] = passive_angles(self.cfg, a, b, self.chord21(q))
        return q

    def chord21(self, q: np.ndarray) -> float:
        """Length [m] of part 21's chord O2-B: l21, shortened by the bending in the second-order variant."""
        l21 = self.cfg.geometry.link21_length_m
        if not self.second_order:
            return l21
        q2 = np.asarray(q)[self.slice_qe2()]
        return l21 - float(sum(c * q2[i] * q2[j] for c, (i, j) in zip(self.params.cO2, SO.pairs(self.n2), strict=True)))

    def project_velocity(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """qd with alpha', beta' chosen so that C q' = 0 (the other velocities kept)."""
        _, C, _ = self.constraint(q, qd)
        out = np.array(qd, dtype=float)
        dep = [IDX_ALPHA, IDX_BETA]
        rest = [i for i in range(self.n) if i not in dep]
        out[dep] = np.linalg.solve(C[:, dep], -C[:, rest] @ out[rest])
        return out


def passive_angles(cfg: RigConfig, a: float, b: float, chord21_m: float | None = None) -> tuple[float, float]:
    """(alpha, beta) [rad] closing the loop at O2 for slider positions a, b [m] (closed form).

    O2 is the intersection of the circles of radius l1 about A and the chord of part 21
    (``chord21_m``, default l21) about B on the side ``geometry.o2_side``; link 2's axis points
    from O2 through B towards the motor.
    """
    g = cfg.geometry
    ax, bx = a, g.slider_b_offset_m + b
    d = bx - ax
    l1 = g.link1_length_m
    l21 = g.link21_length_m if chord21_m is None else chord21_m
    if not (np.isfinite(d) and abs(l1 - l21) < d < l1 + l21):
        raise AssemblyError(
            f"no loop closure for a = {a!r} m, b = {b!r} m: |AB| = {d!r} m must lie in "
            f"({abs(l1 - l21):g}, {l1 + l21:g}) m"
        )
    x_rel = (d * d + l1 * l1 - l21 * l21) / (2 * d)
    y = g.o2_side * np.sqrt(l1 * l1 - x_rel * x_rel)
    alpha = float(np.arctan2(y, x_rel))
    beta = float(np.arctan2(-y, bx - (ax + x_rel)))
    return alpha, beta
