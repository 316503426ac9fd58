"""Planar Euler-Bernoulli beam finite elements with cubic Hermite shape functions.

A beam lies along its frame's x-axis from ``x_nodes[0]`` to ``x_nodes[-1]`` [m]; each node has
two degrees of freedom, the transverse deflection v [m] and the slope v' [rad], ordered
``[v_0, v'_0, v_1, v'_1, ...]``. Element matrices are the classical consistent ones
(stiffness EI/L^3 ..., mass mu L/420 ...); cross-section rotary inertia, shear and geometric
stiffening are neglected (thin sheets, docs/rig.md). Lumped bodies add to the global mass matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from rigsim.errors import RigError


@dataclass(frozen=True)
class BeamSegment:
    """A uniform stretch of beam: length [m], bending stiffness EI [N m^2], mass per length [kg/m]."""

    length_m: float
    ei_nm2: float
    mu_kg_per_m: float
    elements: int


@dataclass(frozen=True)
class BeamFE:
    """Assembled beam: nodes [m], per-element EI [N m^2] and mu [kg/m], global K and M."""

    x_nodes: np.ndarray
    ei: np.ndarray
    mu: np.ndarray
    stiffness: np.ndarray
    mass: np.ndarray

    @property
    def n_dof(self) -> int:
        return 2 * len(self.x_nodes)

    def node_at(self, x: float) -> int:
        """Index of the node at ``x`` [m]; a lumped body or a support must sit on a node."""
        i = int(np.argmin(np.abs(self.x_nodes - x)))
        span = self.x_nodes[-1] - self.x_nodes[0]
        if abs(self.x_nodes[i] - x) > 1e-9 * max(span, 1.0):
            raise RigError(f"no FE node at x = {x!r} m (nearest {self.x_nodes[i]!r} m)")
        return i


def element_stiffness(length: float, ei: float) -> np.ndarray:
    """Consistent 4x4 bending stiffness of a Hermite element, dofs (v1, v1', v2, v2')."""
    L = length
    return (ei / L**3) * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, 4 * L * L, -6 * L, 2 * L * L],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, 2 * L * L, -6 * L, 4 * L * L],
        ]
    )


def element_mass(length: float, mu: float) -> np.ndarray:
    """Consistent 4x4 translational mass of a Hermite element, dofs (v1, v1', v2, v2')."""
    L = length
    return (mu * L / 420.0) * np.array(
        [
            [156.0, 22 * L, 54.0, -13 * L],
            [22 * L, 4 * L * L, 13 * L, -3 * L * L],
            [54.0, 13 * L, 156.0, -22 * L],
            [-13 * L, -3 * L * L, -22 * L, 4 * L * L],
        ]
    )


def assemble(segments: list[BeamSegment], x_start: float = 0.0) -> BeamFE:
    """Assemble consecutive uniform segments starting at ``x_start`` [m]."""
    ei: list[float] = []
    mu: list[float] = []
    for seg in segments:
        if seg.elements < 1 or seg.length_m <= 0:
            raise RigError(f"invalid beam segment {seg}")
        ei.extend([seg.ei_nm2] * seg.elements)
        mu.extend([seg.mu_kg_per_m] * seg.elements)
    # node coordinates: exact segment ends, uniform inside each segment
    x = [x_start]
    for seg in segments:
        x0 = x[-1]
        x.extend(x0 + seg.length_m * np.arange(1, seg.elements + 1) / seg.elements)
    x_nodes = np.asarray(x, dtype=float)
    n_dof = 2 * len(x_nodes)
    K = np.zeros((n_dof, n_dof))
    M = np.zeros((n_dof, n_dof))
    for e in range(len(ei)):
        L = x_nodes[e + 1] - x_nodes[e]
        sl = slice(2 * e, 2 * e + 4)
        K[sl, sl] += element_stiffness(L, ei[e])
        M[sl, sl] += element_mass(L, mu[e])
    return BeamFE(x_nodes, np.asarray(ei), np.asarray(mu), K, M)


def rigid_body_mass(mass_kg: float, first_moment_kgm: float, inertia_kgm2: float) -> np.ndarray:
    """2x2 mass matrix on a node's (v, v') of a rigid body clamped to it.

    A body point at axial offset s from the node moves transversely by v + s v'; ``first_moment``
    is the integral of s dm and ``inertia`` the moment of inertia about the node (incl. own
    rotary inertias) [kg m^2].
    """
    return np.array([[mass_kg, first_moment_kgm], [first_moment_kgm, inertia_kgm2]])


def with_body(M: np.ndarray, node: int, body: np.ndarray) -> np.ndarray:
    """A copy of ``M`` with the 2x2 rigid-body block ``body`` added on ``node``."""
    out = M.copy()
    out[2 * node : 2 * node + 2, 2 * node : 2 * node + 2] += body
    return out


def eigenmodes(K: np.ndarray, M: np.ndarray, fixed_dofs: list[int], n_modes: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``n_modes`` of K phi = omega^2 M phi with ``fixed_dofs`` held at zero.

    Returns (omega [rad/s], full-size mode vectors as columns, the fixed dofs zero).
    """
    free = np.setdiff1d(np.arange(K.shape[0]), fixed_dofs)
    # the full generalized solve (divide and conquer) is accurate to round-off even with the
    # wide stiffness range of stiff and soft parts in one beam; the subset drivers are not
    w2_all, vec_all = scipy.linalg.eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], driver="gvd")
    w2, vec = w2_all[:n_modes], vec_all[:, :n_modes]
    if np.any(w2 <= 0):
        raise RigError(f"beam model has a rigid-body or unstable mode (omega^2 = {w2.min():.3g})")
    full = np.zeros((K.shape[0], n_modes))
    full[free, :] = vec
    return np.sqrt(w2), full


def static_solve(K: np.ndarray, load: np.ndarray, fixed_dofs: list[int]) -> np.ndarray:
    """Static displacement K u = load with ``fixed_dofs`` held at zero."""
    free = np.setdiff1d(np.arange(K.shape[0]), fixed_dofs)
    u = np.zeros(K.shape[0])
    u[free] = np.linalg.solve(K[np.ix_(free, free)], load[free])
    return u


def hermite_basis(xi: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Hermite shape functions and their x-derivatives up to 2 at xi in [0, 1].

    Returns shape (3, 4, len(xi)): [derivative order, local dof, point].
    """
    L = length
    N = np.array(
        [1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, L * (-(xi**2) + xi**3)]
    )
    dN = np.array([(-6 * xi + 6 * xi**2) / L, 1 - 4 * xi + 3 * xi**2, (6 * xi - 6 * xi**2) / L, -2 * xi + 3 * xi**2])
    ddN = np.array([(-6 + 12 * xi) / L**2, (-4 + 6 * xi) / L, (6 - 12 * xi) / L**2, (-2 + 6 * xi) / L])
    return np.stack([N, dN, ddN])


def interpolate(fe: BeamFE, nodal: np.ndarray, x: np.ndarray | float) -> np.ndarray:
    """Deflection, slope and curvature of nodal vector(s) at points ``x`` [m].

    ``nodal`` is (n_dof,) or (n_dof, k); returns (3, len(x)) or (3, len(x), k).
    """
    xq = np.atleast_1d(np.asarray(x, dtype=float))
    xn = fe.x_nodes
    tol = 1e-12 * max(1.0, xn[-1] - xn[0])
    if np.any(xq < xn[0] - tol) or np.any(xq > xn[-1] + tol):
        raise RigError(f"x outside the beam [{xn[0]:g}, {xn[-1]:g}] m")
    e = np.clip(np.searchsorted(xn, xq, side="right") - 1, 0, len(xn) - 2)
    L = xn[e + 1] - xn[e]
    xi = np.clip((xq - xn[e]) / L, 0.0, 1.0)
    basis = hermite_basis(xi, L)  # (3, 4, n)
    idx = 2 * e[:, None] + np.arange(4)[None, :]  # (n, 4)
    nod = np.asarray(nodal)
    local = nod[idx]  # (n, 4) or (n, 4, k)
    if nod.ndim == 1:
        return np.einsum("dpn,np->dn", basis, local)
    return np.einsum("dpn,npk->dnk", basis, local)


def nodal_of_polynomial(fe: BeamFE, degree: int) -> np.ndarray:
    """Exact Hermite nodal vector of x**degree (degree <= 3 is represented exactly)."""
    if not 0 <= degree <= 3:
        raise RigError("only polynomials up to degree 3 are exact in Hermite elements")
    x = fe.x_nodes
    out = np.zeros(fe.n_dof)
    out[0::2] = x**degree
    out[1::2] = degree * x ** (degree - 1) if degree > 0 else 0.0
    return out
