"""Plain-numpy reference of one inverse-model step (eq. 21): readable, slow, independent.

The same algorithm as the compiled kernels (:mod:`controller.control._inverse_model`, stepped by
:mod:`controller.control._inverse`), written with numpy's LAPACK QR and solves on top of the
public model API. Two uses: the tests compare the compiled step against it, and
``flexteleop bench`` reports the compiled step's speed-up over it.
"""

from __future__ import annotations

import numpy as np

from controller.control.inversion import FlexibleInversion

N_DEP = 5  # n_c + n_s


def rhs_numpy(inv: FlexibleInversion, q: np.ndarray, qd: np.ndarray, yd_d: np.ndarray, ydd_d: np.ndarray):
    """(q'_new, q'') of (21) with numpy linear algebra."""
    model = inv.model
    _, C, _ = model.constraint(q)
    _, H, _ = inv.output_and_jacobian(q)
    Qr, Rr = np.linalg.qr(np.hstack([C.T, H.T]), mode="complete")
    Q1, R1, Jr = Qr[:, :N_DEP], Rr[:N_DEP, :N_DEP], Qr[:, N_DEP:]
    th1 = Q1 @ np.linalg.solve(R1.T, np.concatenate([[0.0, 0.0], yd_d]))
    qd_new = Jr @ (Jr.T @ (qd - th1)) + th1
    M, f = model.mass_and_forces(q, qd_new)
    _, C, cdd = model.constraint(q, qd_new)
    _, _, hdd = inv.output_and_jacobian(q, qd_new)
    th2 = Q1 @ np.linalg.solve(R1.T, np.concatenate([-cdd, ydd_d - hdd]))
    Ql, _ = np.linalg.qr(np.hstack([C.T, model.B]), mode="complete")
    Jl = Ql[:, N_DEP:]
    qdd = Jr @ np.linalg.solve(Jl.T @ M @ Jr, Jl.T @ (f - M @ th2)) + th2
    return qd_new, qdd


def rk4_step_numpy(inv: FlexibleInversion, q: np.ndarray, qd: np.ndarray, inputs: np.ndarray, h: float):
    """One RK4 step of (21) from (q, q'), inputs = [y'_0, y''_0, y'_1, y''_1] (cubic Hermite in
    between, as the compiled step)."""
    p0, m0, p1, m1 = inputs[0:3], inputs[3:6], inputs[6:9], inputs[9:12]

    def at(s: float):
        yd = (
            (2 * s**3 - 3 * s**2 + 1) * p0
            + (s**3 - 2 * s**2 + s) * h * m0
            + (-2 * s**3 + 3 * s**2) * p1
            + (s**3 - s**2) * h * m1
        )
        ydd = (
            ((6 * s**2 - 6 * s) * p0 + (-6 * s**2 + 6 * s) * p1) / h
            + (3 * s**2 - 4 * s + 1) * m0
            + (3 * s**2 - 2 * s) * m1
        )
        return yd, ydd

    k1q, k1v = rhs_numpy(inv, q, qd, *at(0.0))
    k2q, k2v = rhs_numpy(inv, q + 0.5 * h * k1q, qd + 0.5 * h * k1v, *at(0.5))
    k3q, k3v = rhs_numpy(inv, q + 0.5 * h * k2q, qd + 0.5 * h * k2v, *at(0.5))
    k4q, k4v = rhs_numpy(inv, q + h * k3q, qd + h * k3v, *at(1.0))
    return (q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q), qd + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))
