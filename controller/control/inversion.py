"""Model inversion: desired end-effector motion -> desired actuator positions and velocities.

Two implementations behind one interface (:class:`Inversion`), switchable by the controller:

- :class:`FlexibleInversion` -- servo constraints on the *redefined output* (eq. 22) of the
  flexible model, the DAE turned into the ODE (21) by QR null-space projections, integrated by
  classical RK4 at the control period (paper Sec. 4.2-4.3).
- :class:`RigidInversion` -- the equivalent rigid, fully actuated robot (q_e = 0): Newton root
  finding of c(q) = 0, y_ef(q) = y_d and velocities from [C; H] q' = [0; y_d'].

Both use the one rig model of :mod:`rigsim.model`. Frames: inertial (x along the rail, y into
the workspace); outputs y = [x, y, theta] [m, m, rad]; actuators (a, b, gamma) [m, m, rad].
Health: every step checks finiteness and the loop and servo-constraint residuals and raises
:class:`InversionError` (the controller turns it into an e-stop); a failed step leaves the
state as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from controller.control import _inverse as KI
from controller.control import _inverse_model as KM
from controller.control import _rigid as KR
from controller.control.weights import RedefinitionWeights
from rigsim.config import RigConfig
from rigsim.errors import AssemblyError, FlexTeleopError
from rigsim.model import RobotModel, new_workspace
from rigsim.numerics.flat import FlatBuffer

# Residual tolerances of the health check. RK4 at 1 ms leaves ~1e-12 m per step on smooth input;
# 1e-5 m is three orders above what a healthy inversion drifts in hours, and far below anything
# that would move the robot noticeably.
CONSTRAINT_TOL_M = 1e-5
SERVO_TOL_M = 1e-5
# The flexible inversion follows y_d' and y_d'' (eq. 21 has no y_d); its own reference y_ref is
# the exact integral of the cubic y_d' it integrates, and the servo residual is y_r - y_ref. The
# caller's y_d may be integrated differently (the pipeline uses explicit Euler, paper Fig. 4),
# which differs from y_ref by at most dt * |y_d'|max / 2 = 0.3 mm at 0.6 m/s and 1 ms; a larger
# difference means inconsistent inputs (a jump in y_d) and is refused.
INPUT_TOL = 1e-3


class InversionError(FlexTeleopError, RuntimeError):
    """The inversion cannot continue; ``reason`` is one of non_finite, singular, residual,
    inconsistent_input, outside_workspace, not_converged."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"inversion failed ({reason}): {detail}")


@dataclass(frozen=True)
class InversionOutput:
    """One step's result: desired actuator states and the health figures."""

    q_a: np.ndarray  # (3,) desired a, b [m], gamma [rad]
    qd_a: np.ndarray  # (3,) desired velocities
    y_model: np.ndarray  # (3,) the inverted model's output (redefined / rigid EE) [m, m, rad]
    constraint_residual_m: float  # max |c(q)|
    servo_residual: float  # max |y_model - y_ref| (m and rad mixed: both ~1e-12 when healthy)


InversionMode = Literal["flexible", "rigid"]


class Inversion(Protocol):
    """What the controller needs from either inversion."""

    model: RobotModel

    @property
    def mode(self) -> InversionMode:
        """Which inversion this is."""
        ...

    def reset(self, q_a: np.ndarray) -> np.ndarray:
        """Rest at actuator positions q_a; returns the output y there (the first y_d)."""
        ...

    def step(self, y_d: np.ndarray, yd_d: np.ndarray, ydd_d: np.ndarray) -> InversionOutput:
        """Advance one period to the desired output state (y_d, y_d', y_d'') at its end."""
        ...

    @property
    def q(self) -> np.ndarray:
        """The inverted model's coordinates (for control points and drawing)."""
        ...

    @property
    def kernel_args(self) -> tuple:
        """The buffers of the whole-period kernel before (y_d, y_d', y_d'')."""
        ...

    @property
    def kernel_tail(self) -> tuple:
        """The scalars of the whole-period kernel after (y_d, y_d', y_d'')."""
        ...

    @property
    def out_row(self) -> np.ndarray:
        """The kernel's out row: q_a (3), q'_a (3), the model's output (3), then health figures."""
        ...

    def raise_for(self, status: int, y_d, yd_d, ydd_d) -> None:
        """The :class:`InversionError` of the kernel's failure ``status`` (non-zero)."""
        ...


def _check_finite(name: str, *arrays: np.ndarray) -> None:
    for arr in arrays:
        if not np.all(np.isfinite(arr)):
            raise InversionError("non_finite", f"{name} is not finite: {arr!r}")


def _checked_step(inv, kernel, y_d, yd_d, ydd_d) -> np.ndarray:
    """Run an inversion's whole-period kernel (status 0 = ok, either inversion) on its
    ``kernel_args``/``kernel_tail``; raise its error or return its out row."""
    status = kernel(
        *inv.kernel_args,
        np.ascontiguousarray(y_d, dtype=float),
        np.ascontiguousarray(yd_d, dtype=float),
        np.ascontiguousarray(ydd_d, dtype=float),
        *inv.kernel_tail,
    )
    if status != 0:
        inv.raise_for(status, y_d, yd_d, ydd_d)
    return inv.out_row


def _rest_pose(model: RobotModel, q_a: np.ndarray) -> np.ndarray:
    """q at rest (q_e = 0) for actuator positions q_a, or InversionError outside the workspace."""
    qa = np.asarray(q_a, dtype=float)
    _check_finite("q_a", qa)
    try:
        return model.assemble(qa[0], qa[1], qa[2])
    except AssemblyError as exc:
        raise InversionError("outside_workspace", str(exc)) from exc


class FlexibleInversion:
    """Flexible model inversion with redefined output (ODE 21, RK4 at ``period_s``)."""

    mode: Literal["flexible"] = "flexible"

    def __init__(
        self,
        cfg: RigConfig,
        weights: RedefinitionWeights,
        *,
        n2: int | None = None,
        n3: int | None = None,
        period_s: float | None = None,
    ) -> None:
        n2 = cfg.modes.controller_link2 if n2 is None else n2
        n3 = cfg.modes.controller_link3 if n3 is None else n3
        self.cfg = cfg
        self.model = RobotModel(cfg, n2, n3)
        self.period_s = cfg.servo_period_s if period_s is None else period_s
        n = self.model.n
        self._p = self.model.flat_params
        self._w = new_workspace(n, n2, n3)
        self._iw = FlatBuffer(KM.inverse_work_shapes(n, n3))
        self._iw.set("phi3t", self.model.modes3.tip_deflection)
        self._rk = FlatBuffer(KI.rk_shapes(n))
        self._inp = np.zeros(12)
        self._prev = np.zeros(6)  # y'_d, y''_d at the start of the next step
        self._yd = np.zeros(3)
        self._y_ref = np.zeros(3)
        self.set_weights(weights)
        y0 = self.reset(np.zeros(3))
        self.step(y0, np.zeros(3), np.zeros(3))  # compile (or load) the kernels before any loop
        self.reset(np.zeros(3))

    # --- configuration ------------------------------------------------------------------------
    @property
    def weights(self) -> RedefinitionWeights:
        return self._weights

    def set_weights(self, weights: RedefinitionWeights) -> None:
        """Change the redefinition weights (the caller makes sure the robot is at rest)."""
        self._weights = weights
        self._iw.set("w", weights.as_array())

    # --- state --------------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        return self._rk["q"].copy()

    @property
    def qd(self) -> np.ndarray:
        return self._rk["qd"].copy()

    def reset(self, q_a: np.ndarray) -> np.ndarray:
        """Rest (q_e = 0, the equilibrium without gravity) at actuator positions q_a."""
        self._rk.set("q", _rest_pose(self.model, q_a))
        self._rk.set("qd", 0.0)
        self._prev[:] = 0.0
        y0 = self.output()
        self._y_ref[:] = y0
        return y0

    def output(self, q: np.ndarray | None = None, qd: np.ndarray | None = None) -> np.ndarray:
        """Redefined output y_r (3,) at q (default: the current state)."""
        return self.output_and_jacobian(q, qd)[0]

    def output_and_jacobian(
        self, q: np.ndarray | None = None, qd: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(y_r (3,), H = dy_r/dq (3, n), h'' = H' q' (3,)) of eq. (22)."""
        q = self._rk["q"] if q is None else np.ascontiguousarray(q, dtype=float)
        qd = np.zeros(self.model.n) if qd is None else np.ascontiguousarray(qd, dtype=float)
        _output_eval(self, q, qd)
        iw = self._iw
        return iw["y"].copy(), iw["H"].copy(), iw["hdd"].copy()

    def rhs(self, q: np.ndarray, qd: np.ndarray, yd_d: np.ndarray, ydd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q'_new, q'') of eq. (21) at an arbitrary state (linearisation, tests)."""
        rk, p, w, iw = self._rk, self._p, self._w, self._iw
        saved = rk.buf.copy()
        rk.set("q", q)
        rk.set("qd", qd)
        ok = KI.inverse_eval(
            rk.buf,
            rk.layout,
            p.buf,
            p.layout,
            w.buf,
            w.layout,
            iw.buf,
            iw.layout,
            np.ascontiguousarray(yd_d, dtype=float),
            np.ascontiguousarray(ydd_d, dtype=float),
        )
        dq, ddq = rk["dq"].copy(), rk["ddq"].copy()
        rk.buf[:] = saved
        if not ok:
            raise InversionError("singular", "a QR or the projected mass matrix is singular at this state")
        return dq, ddq

    # --- the step -----------------------------------------------------------------------------
    def step(self, y_d: np.ndarray, yd_d: np.ndarray, ydd_d: np.ndarray) -> InversionOutput:
        out = _checked_step(self, KI.flexible_step, y_d, yd_d, ydd_d)
        return InversionOutput(out[0:3].copy(), out[3:6].copy(), out[6:9].copy(), float(out[9]), float(out[10]))

    @property
    def kernel_args(self) -> tuple:
        """The buffers of :func:`controller.control._inverse.flexible_step` before (y_d, y_d', y_d'')."""
        rk, p, w, iw = self._rk, self._p, self._w, self._iw
        return (rk.buf, rk.layout, p.buf, p.layout, w.buf, w.layout, iw.buf, iw.layout, self._inp, self._prev,
                self._y_ref, self._yd)

    @property
    def out_row(self) -> np.ndarray:
        """The kernel's out row: q_a (3), q'_a (3), y_r (3), loop and servo residuals."""
        return self._rk["out"]

    @property
    def kernel_tail(self) -> tuple:
        """The scalars of :func:`controller.control._inverse.flexible_step` after (y_d, y_d', y_d'')."""
        return (self.period_s, CONSTRAINT_TOL_M, SERVO_TOL_M, INPUT_TOL)

    def raise_for(self, status: int, y_d, yd_d, ydd_d) -> None:
        """The :class:`InversionError` of a failed :func:`controller.control._inverse.flexible_step`."""
        out = self._rk["out"]
        if status == KI.OUT_INPUT_NON_FINITE:
            raise InversionError("non_finite", f"desired output y_d = {y_d!r}, y_d' = {yd_d!r}, y_d'' = {ydd_d!r}")
        if status == KI.OUT_INCONSISTENT:
            raise InversionError(
                "inconsistent_input",
                f"y_d is {out[9]:.3g} from the integral of y_d' (tolerance {INPUT_TOL:g}): a jump?",
            )
        if status == KI.OUT_RESIDUAL:
            raise InversionError(
                "residual",
                f"loop residual {out[9]:.3g} m, servo-constraint residual {out[10]:.3g} (tolerance 1e-5)",
            )
        reason = "singular" if status == KI.OUT_SINGULAR else "non_finite"
        raise InversionError(
            reason,
            "a QR or the projected mass matrix became singular"
            if status == KI.OUT_SINGULAR
            else "the inverse model's state diverged",
        )

    def _advance(self) -> int:
        """The compiled RK4 step with health checks on the prepared inputs; a KI.OUT_* code."""
        rk, p, w, iw = self._rk, self._p, self._w, self._iw
        return KI.inverse_step(
            rk.buf,
            rk.layout,
            p.buf,
            p.layout,
            w.buf,
            w.layout,
            iw.buf,
            iw.layout,
            self._inp,
            self._yd,
            self.period_s,
            CONSTRAINT_TOL_M,
            SERVO_TOL_M,
        )

    def generalized_inputs(self, yd_d: np.ndarray, ydd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u [N, N, N m], lambda [N]) recovered from (16) at the current state: diagnostics and
        simulator feed-forward. Solves [C^T B] [lambda; u] = M q'' - f in the least-squares sense
        (consistent by construction)."""
        q = self._rk["q"]
        qd_new, qdd = self.rhs(q, self._rk["qd"], yd_d, ydd_d)
        M, f = self.model.mass_and_forces(q, qd_new)
        _, C, _ = self.model.constraint(q)
        G = np.hstack([C.T, self.model.B])
        sol, *_ = np.linalg.lstsq(G, M @ qdd - f, rcond=None)
        return sol[2:], sol[:2]


def _output_eval(inv: FlexibleInversion, q: np.ndarray, qd: np.ndarray) -> None:
    rk, p, w, iw = inv._rk, inv._p, inv._w, inv._iw
    saved = rk.buf.copy()
    rk.set("q", q)
    rk.set("qd", qd)
    KI.output_eval(rk.buf, rk.layout, p.buf, p.layout, w.buf, w.layout, iw.buf, iw.layout)
    rk.buf[:] = saved


class RigidInversion:
    """Inversion of the equivalent rigid robot (q_e = 0, fully actuated): Newton on
    c(q) = 0, y_ef(q) = y_d for (a, b, alpha, beta, gamma), then [C; H] q' = [0; y_d']
    (compiled: :mod:`controller.control._rigid`)."""

    mode: Literal["rigid"] = "rigid"
    max_iterations = 20
    tolerance = 1e-12

    def __init__(self, cfg: RigConfig, *, n2: int | None = None, n3: int | None = None) -> None:
        self.period_s = cfg.servo_period_s
        n2 = cfg.modes.controller_link2 if n2 is None else n2
        n3 = cfg.modes.controller_link3 if n3 is None else n3
        self.cfg = cfg
        self.model = RobotModel(cfg, n2, n3)
        n = self.model.n
        self._p = self.model.flat_params
        self._w = new_workspace(n, n2, n3)
        self._rb = FlatBuffer(KR.rigid_shapes(n, n3))
        k0, coef, grad = self.model.point_coefficients(3, cfg.geometry.link3_length_m)
        self._ee_k0 = k0
        self._rb.set("ee_coef", coef)
        self._rb.set("ee_grad", grad)
        act = cfg.actuators
        self._range = np.array(act.ranges)
        self._yd = np.zeros(3)
        self._ydd = np.zeros(3)
        self._save = np.zeros(self._rb.buf.size + 3)  # the buffer before a step (and refused actuators)
        y0 = self.reset(np.zeros(3))
        self.step(y0, np.zeros(3), np.zeros(3))  # compile (or load) the kernel before any loop
        self.reset(np.zeros(3))

    @property
    def q(self) -> np.ndarray:
        return self._rb["q"].copy()

    def reset(self, q_a: np.ndarray) -> np.ndarray:
        self._rb.set("q", _rest_pose(self.model, q_a))
        self._rb.set("qd", 0.0)
        return self.model.ee_pose(self._rb["q"])

    def step(self, y_d: np.ndarray, yd_d: np.ndarray, ydd_d: np.ndarray) -> InversionOutput:
        out = _checked_step(self, KR.rigid_checked_step, y_d, yd_d, ydd_d)
        c_res = float(out[9])  # |F| covers the loop residual and the servo residual
        return InversionOutput(out[0:3].copy(), out[3:6].copy(), out[6:9].copy(), c_res, float(out[9]))

    @property
    def kernel_args(self) -> tuple:
        """The buffers of :func:`controller.control._rigid.rigid_checked_step` before (y_d, y_d', y_d'')."""
        rb, p, w = self._rb, self._p, self._w
        return (rb.buf, rb.layout, p.buf, p.layout, w.buf, w.layout, self._yd, self._ydd, self._save, self._range)

    @property
    def out_row(self) -> np.ndarray:
        """The kernel's out row: q_a (3), q'_a (3), y_ef (3), |F|, iterations."""
        return self._rb["out"]

    @property
    def kernel_tail(self) -> tuple:
        """The scalars of :func:`controller.control._rigid.rigid_checked_step` after (y_d, y_d', y_d'')."""
        return (self._ee_k0, self.tolerance, self.max_iterations)

    def raise_for(self, status: int, y_d, yd_d, ydd_d) -> None:
        """The :class:`InversionError` of a failed :func:`controller.control._rigid.rigid_checked_step`."""
        if status == KR.RIGID_INPUT_NON_FINITE:
            raise InversionError("non_finite", f"desired output y_d = {y_d!r}, y_d' = {yd_d!r}, y_d'' = {ydd_d!r}")
        if status == KR.RIGID_OUTSIDE:
            n = self._rb.buf.size
            raise InversionError("outside_workspace", f"y_d = {y_d!r} needs actuators at {self._save[n : n + 3]!r}")
        reason = {KR.RIGID_SINGULAR: "singular", KR.RIGID_NOT_CONVERGED: "not_converged"}.get(status, "non_finite")
        raise InversionError(reason, f"rigid Newton failed for y_d = {y_d!r} from q = {self._rb['q']!r}")


def make_inversion(mode: str, cfg: RigConfig, weights: RedefinitionWeights) -> Inversion:
    """``flexible`` or ``rigid`` inversion for the controller and the UI switch."""
    if mode == "flexible":
        return FlexibleInversion(cfg, weights)
    if mode == "rigid":
        return RigidInversion(cfg)
    raise InversionError("unknown_mode", f"inversion mode must be 'flexible' or 'rigid', got {mode!r}")
