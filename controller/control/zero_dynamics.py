"""Zero dynamics of the flexible inverse model: is the redefined output minimum phase?

The paper's check (Sec. 4.3): linearise the inverse model (21) with the output held fixed
(y_d' = y_d'' = 0) at a working point at rest by finite differences, drop the zero eigenvalues
that belong to the dependent coordinates (n_c + n_s position and as many velocity directions,
which the ODE neither restores nor excites), and require every remaining real part < 0.

Exact reduced form for comparison: at rest the motion with fixed output is q = q0 + J_r xi, and
projecting (16) with J_l^T removes lambda and u:

    (J_l^T M J_r) xi'' + (J_l^T D J_r) xi' + (J_l^T K J_r) xi = 0

with K = -df/dq and D = -df/dq' at rest (only the elastic block and modal damping survive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.control.inversion import FlexibleInversion
from rigsim.config import RigConfig
from rigsim.model import N_RIGID

N_DEPENDENT = 5  # n_c + n_s: position directions fixed by the loop and the servo constraints


@dataclass(frozen=True)
class ZeroDynamics:
    """Eigenvalues [1/s] of the zero dynamics at one pose, and the verdict."""

    eigenvalues: np.ndarray  # complex, sorted by real part, descending
    dropped: np.ndarray  # the eigenvalues dropped as belonging to dependent coordinates

    @property
    def max_real_part(self) -> float:
        return float(np.max(self.eigenvalues.real))

    @property
    def minimum_phase(self) -> bool:
        return self.max_real_part < 0.0

    def as_dict(self) -> dict:
        return {
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "minimum_phase": self.minimum_phase,
            "max_real_part": self.max_real_part,
        }


def _sorted(z: np.ndarray) -> np.ndarray:
    return z[np.lexsort((-z.imag, -z.real))]


def finite_difference_zero_dynamics(
    inv: FlexibleInversion, q_a: tuple[float, float, float] = (0.0, 0.0, 0.0), eps: float = 1e-6
) -> ZeroDynamics:
    """The paper's procedure: central differences of (21) at rest with the output fixed.

    ``eps`` [m, rad, m/s ...]: the state perturbation; the RHS is smooth, so the truncation error
    is O(eps^2 |F'''|) and round-off O(1e-16 |F| / eps): ~1e-10 relative at 1e-6.
    """
    inv.reset(np.asarray(q_a, dtype=float))
    q0, qd0 = inv.q, inv.qd
    n = q0.size
    zero = np.zeros(3)
    x0 = np.concatenate([q0, qd0])
    Jac = np.empty((2 * n, 2 * n))
    for k in range(2 * n):
        dx = np.zeros(2 * n)
        dx[k] = eps
        xp, xm = x0 + dx, x0 - dx
        fp = np.concatenate(inv.rhs(xp[:n], xp[n:], zero, zero))
        fm = np.concatenate(inv.rhs(xm[:n], xm[n:], zero, zero))
        Jac[:, k] = (fp - fm) / (2 * eps)
    inv.reset(np.asarray(q_a, dtype=float))
    lam = np.linalg.eigvals(Jac)
    order = np.argsort(np.abs(lam))
    n_drop = 2 * N_DEPENDENT
    return ZeroDynamics(_sorted(lam[order[n_drop:]]), lam[order[:n_drop]])


def exact_zero_dynamics(inv: FlexibleInversion, q_a: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> ZeroDynamics:
    """Eigenvalues of (J_l^T M J_r) xi'' + (J_l^T D J_r) xi' + (J_l^T K J_r) xi = 0 at rest."""
    model = inv.model
    q = model.assemble(*q_a)
    M = model.mass_matrix(q)
    _, C, _ = model.constraint(q)
    _, H, _ = inv.output_and_jacobian(q)
    n = model.n
    Qr, _ = np.linalg.qr(np.hstack([C.T, H.T]), mode="complete")
    Ql, _ = np.linalg.qr(np.hstack([C.T, model.B]), mode="complete")
    Jr, Jl = Qr[:, N_DEPENDENT:], Ql[:, N_DEPENDENT:]
    K = np.zeros((n, n))
    D = np.zeros((n, n))
    K[N_RIGID:, N_RIGID:] = model.params.Ke
    D[N_RIGID:, N_RIGID:] = model.params.De
    A, Dr, Kr = Jl.T @ M @ Jr, Jl.T @ D @ Jr, Jl.T @ K @ Jr
    m = A.shape[0]
    companion = np.block([[np.zeros((m, m)), np.eye(m)], [-np.linalg.solve(A, Kr), -np.linalg.solve(A, Dr)]])
    return ZeroDynamics(_sorted(np.linalg.eigvals(companion)), np.zeros(0, dtype=complex))


def pose_grid(cfg: RigConfig, n_gamma: int = 7, fraction: float = 0.9) -> list[tuple[float, float, float]]:
    """Poses spanning the actuator ranges: a, b at -f, 0, +f of their range, gamma on n_gamma points."""
    act = cfg.actuators
    a = [-fraction * act.a.range_m, 0.0, fraction * act.a.range_m]
    b = [-fraction * act.b.range_m, 0.0, fraction * act.b.range_m]
    g = np.linspace(-fraction * act.gamma.range_rad, fraction * act.gamma.range_rad, n_gamma)
    return [(ai, bi, float(gi)) for ai in a for bi in b for gi in g]
