"""The 1 kHz control pipeline (paper Figs. 4 and 7): operator velocity -> actuator setpoints.

Per period, in this order:

1. y_i' = low-pass 1.4 Hz of the operator velocity if it comes from a person (gamepad or mouse:
   a stick let go or a handle grabbed is a step), else (script) the velocity as given;
2. adapted pivot avoidance on the inverse model's control points -> v_piv,all, then the return
   high-pass (15) -> y_f;
3. braking factor b_Pi of the inverse model's desired actuator positions (eq. 1);
4. y' = b_Pi (y_i' + y_f) (Sec. 3.3: avoidance first, braking multiplies the sum), held at zero
   while the obstacle stop holds, then shaped by the feasibility stage
   (:mod:`controller.control.feasibility`: actuator speeds, accelerations, hard position bounds)
   and, with the flexible inversion, its input shaper (:mod:`controller.control.shaper`: no
   excitation of the inversion's internal dynamics); eq. (15)'s state keeps only what the
   avoidance got of it, and y_user, the operator's path, integrates the operator's share
   (:mod:`controller.control.windup`: the return filter's anti-windup);
5. low-pass 30 Hz -> y_d' and, exactly from its state, y_d''; explicit Euler y_d += dt y_d';
6. the inversion (flexible or rigid) -> desired actuator positions and velocities.

Units SI, EE velocities [m/s, m/s, rad/s] in the inertial frame. Nothing here allocates much
or blocks; every output the console shows comes out in :class:`PipelineOutput`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller.control import _avoid as KA
from controller.control import _pipeline as KP
from controller.control import feasibility as FE
from controller.control import shaper as SH
from controller.control import windup as WU
from controller.control.avoidance import Avoidance, AvoidanceParams
from controller.control.braking import SPLINE_FRACTION, braking_parameters, braking_product
from controller.control.filters import LowPass2, ReturnHighPass
from controller.control.inversion import FlexibleInversion, Inversion, make_inversion
from controller.control.weights import RedefinitionWeights
from controller.control.zero_dynamics import exact_zero_dynamics
from rigsim.config import RigConfig
from rigsim.errors import ConfigError
from rigsim.numerics.flat import FlatBuffer

SOURCES = ("gamepad", "mouse", "script")
FILTERED_SOURCES = ("gamepad", "mouse")  # a person's input: through the 1.4 Hz operator filter


@dataclass(frozen=True)
class FilterParams:
    gamepad_cutoff_hz: float = 1.4
    desired_cutoff_hz: float = 30.0
    distance_cutoff_hz: float = 12.0
    return_a_f_per_s: float = -1.2


@dataclass
class PipelineOutput:
    """Everything one period produced (for the state message, logs and plots)."""

    y_d: np.ndarray
    yd_d: np.ndarray
    ydd_d: np.ndarray
    yd_user: np.ndarray  # y_i' after the gamepad filter
    yd_unbraked: np.ndarray  # y_i' + y_f
    y_f: np.ndarray  # avoidance velocity after the return high-pass
    b_pi: float
    braking: np.ndarray  # per-actuator factors
    q_a: np.ndarray  # desired actuator positions
    qd_a: np.ndarray
    y_model: np.ndarray
    critical_distance_m: float
    critical_distance_filtered_m: float
    critical_pair: tuple[int, int]
    control_points: np.ndarray = field(repr=False)


class Pipeline:
    """Braking + avoidance + filters + inversion, stepped once per control period.

    Two ways to step, on the same state (they may be mixed): :meth:`step`, block by block with
    an allocated :class:`PipelineOutput` (reference, tools, tests), and :meth:`step_into`, the
    fused compiled period of :mod:`controller.control._pipeline` that returns a status code and leaves
    its outputs in preallocated views (:attr:`out`, :meth:`output`): the 1 kHz loops use it.
    """

    def __init__(
        self,
        cfg: RigConfig,
        avoidance: AvoidanceParams,
        weights: RedefinitionWeights,
        *,
        inversion: str = "flexible",
        filters: FilterParams | None = None,
        braking: bool = True,
        avoid: bool = True,
        feasibility: bool = True,
        feasibility_mode: str = "closest",
    ) -> None:
        self.cfg = cfg
        self.dt = cfg.servo_period_s
        self.filters = filters or FilterParams()
        f = self.filters
        self._buf = FlatBuffer(KP.pipe_shapes())
        b = self._buf
        self._y_d, self._yd_prev, self._q_a, self._u = b["y_d"], b["yd_prev"], b["q_a"], b["u"]
        self._y_user = b["y_user"]
        self._flags = b["flags"]
        self.out = b["out"]  # the fused step's outputs (controller.control._pipeline OUT_* layout)
        self._gamepad = LowPass2(f.gamepad_cutoff_hz, self.dt)
        self._desired = LowPass2(f.desired_cutoff_hz, self.dt)
        self._return = ReturnHighPass(f.return_a_f_per_s, self.dt)
        b.set("ret", [self._return.a_f, self._return.ad, self._return.bd])
        h, r, delta = braking_parameters(cfg)
        b.set("brake", np.vstack([h, r, delta]))
        self._h, self._r, self._delta = b["brake"][0], b["brake"][1], b["brake"][2]
        self._factors = np.ones(3)
        self.inversion: Inversion = make_inversion(inversion, cfg, weights)
        self.weights = weights
        self.avoidance = Avoidance(cfg, avoidance, self.inversion.model, cutoff_hz=f.distance_cutoff_hz)
        self.braking_on = braking
        self.avoidance_on = avoid
        self._feas_prm, self._feas_state, self._obst = b["feas_prm"], b["feas_state"], b["obst"]
        self._feas_ji, self._feas_j = b["feas_ji"], b["feas_j"]
        self._feas_out = self.out[KP.OUT_FEAS : KP.OUT_FEAS + FE.OUT_SIZE]
        self._shp_prm, self._shp_ring, self._shp_state = b["shp_prm"], b["shp_ring"], b["shp_state"]
        self._feas_prm[FE.PRM_MODE] = float(FE.MODES.index(feasibility_mode)) if feasibility_mode in FE.MODES else 0.0
        self._set_feasibility(feasibility)
        self.feasibility_mode = feasibility_mode  # validated (ConfigError)
        self._bind()
        self.reset(np.zeros(3))
        self.step_into(np.zeros(3), "gamepad", np.zeros((0, 3)))  # compile (or load) before any loop
        self.reset(np.zeros(3))

    # --- switches (kept in the buffer the fused step reads) ------------------------------------
    @property
    def braking_on(self) -> bool:
        return bool(self._flags[0] > 0)

    @braking_on.setter
    def braking_on(self, on: bool) -> None:
        self._flags[0] = 1.0 if on else 0.0

    @property
    def avoidance_on(self) -> bool:
        return bool(self._flags[1] > 0)

    @avoidance_on.setter
    def avoidance_on(self, on: bool) -> None:
        self._flags[1] = 1.0 if on else 0.0

    @property
    def feasibility_on(self) -> bool:
        return bool(self._feas_prm[FE.PRM_ON] != 0.0)

    @feasibility_on.setter
    def feasibility_on(self, on: bool) -> None:
        self._feas_prm[FE.PRM_ON] = 1.0 if on else 0.0

    @property
    def feasibility_mode(self) -> str:
        """The feasibility stage's step 1 (:mod:`controller.control.feasibility`): "scale" (one
        factor on the whole command) or "closest" (the closest feasible command); live."""
        return FE.MODES[int(self._feas_prm[FE.PRM_MODE])]

    @feasibility_mode.setter
    def feasibility_mode(self, mode: str) -> None:
        if mode not in FE.MODES:
            raise ConfigError("feasibility.mode", f"must be one of {', '.join(FE.MODES)}, got {mode!r}")
        self._feas_prm[FE.PRM_MODE] = float(FE.MODES.index(mode))

    def _set_feasibility(self, on: bool) -> None:
        """The feasibility stage's limits from the rig (``[feasibility]``, ``[limits]``) for the
        current inversion and 30 Hz filter: the flexible inversion's allowance divides speed and
        acceleration (the rigid inversion has no internal dynamics: allowance 1)."""
        fz, lim = self.cfg.feasibility, self.cfg.limits
        allow = fz.flexible_allowance if self.inversion.mode == "flexible" else 1.0
        s, r = lim.slider_speed_max_m_per_s, lim.rotary_speed_max_rad_per_s
        v_lim = fz.speed_fraction * np.array([s, s, r]) / allow
        a = fz.slider_accel_max_m_per_s2
        a_lim = np.array([a, a, fz.rotary_accel_max_rad_per_s2]) / allow
        hi = np.array(self.cfg.actuators.ranges) * (1.0 - lim.range_margin - fz.position_guard_fraction)
        args = self.avoidance.kernel_args
        if not KA.rigid_ee_jacobian(np.zeros(3), args[0], args[1], *args[4:], self._feas_j):
            raise ConfigError("geometry", "the rigid loop does not close at the middle pose")
        det0 = float(np.linalg.det(self._feas_j))
        jac = np.zeros((3, 3))

        def r_of_c(c: float) -> float:  # r at a = c / 2, b = -c / 2 (gamma 0)
            ok = KA.rigid_ee_jacobian(np.array([0.5 * c, -0.5 * c, 0.0]), args[0], args[1], *args[4:], jac)
            return float(np.linalg.det(jac)) / det0 if ok else 0.0

        ee = np.array([fz.ee_accel_max_m_per_s2, fz.ee_accel_max_m_per_s2, fz.ee_angular_accel_max_rad_per_s2])
        ee = ee if self.inversion.mode == "flexible" else np.full(3, np.inf)  # the internal dynamics' limit
        mode = self.feasibility_mode  # kept across a rebuild
        self._feas_prm[:] = FE.feasibility_row(
            v_lim, a_lim, hi, self._desired.Ad, self.dt, on, det0, ee, FE.stretch_limit(r_of_c), mode
        )
        self._obst[:] = [0.0, fz.obstacle_stop_clearance_m, fz.obstacle_resume_clearance_m,
                         fz.obstacle_approach_speed_m_per_s]  # fmt: skip
        self._shp_prm[:] = self._shaper_row()

    def _shaper_row(self) -> np.ndarray:
        """The input shaper (:mod:`controller.control.shaper`) for the current inversion: ZV at
        the flexible inversion's zero-dynamics modes at the middle pose (they hardly depend on
        the pose, module doc there), the identity for the rigid inversion. Raises ConfigError
        for modes it cannot shape (too slow for its ring)."""
        if not isinstance(self.inversion, FlexibleInversion):
            return SH.shaper_row([], self.dt)
        modes = SH.modes_of(exact_zero_dynamics(self.inversion).eigenvalues)
        try:
            return SH.shaper_row(modes, self.dt)
        except ValueError as exc:
            raise ConfigError("redefinition.weights", f"the input shaper: {exc}") from exc

    def set_weights(self, weights: RedefinitionWeights) -> None:
        """New redefinition weights (the caller makes sure the robot is at rest), and the input
        shaper for the zero dynamics they give; raises ConfigError with nothing changed if the
        shaper cannot follow them."""
        if not isinstance(self.inversion, FlexibleInversion):
            self.weights = weights
            return
        old = self.inversion.weights
        self.inversion.set_weights(weights)
        try:
            row = self._shaper_row()
        except ConfigError:
            self.inversion.set_weights(old)
            raise
        self.weights = weights
        self._shp_prm[:] = row

    def _bind(self) -> None:
        """The fused kernel and its fixed arguments for the current inversion and avoidance."""
        b, gp, ds, inv = self._buf, self._gamepad, self._desired, self.inversion
        filters = (gp.Ad, gp.Bd, gp.x, ds.Ad, ds.Bd, ds.x, self._return.x)
        self._fixed = (b.buf, b.layout, filters, self.avoidance.kernel_args, self.dt, (*inv.kernel_args,
                       *inv.kernel_tail))
        self._fused = KP.step_flexible if inv.mode == "flexible" else KP.step_rigid
        self._max_hands = self.avoidance.max_hands

    def reset(self, q_a: np.ndarray) -> np.ndarray:
        """Rest at actuator positions q_a; returns the output there (the first y_d)."""
        self._gamepad.reset(0.0)
        self._desired.reset(0.0)
        self._return.reset()
        self.avoidance.reset()
        y0 = self.inversion.reset(np.asarray(q_a, dtype=float))
        self._y_d[:] = y0
        self._y_user[:] = y0
        self._yd_prev[:] = 0.0
        self._feas_state[FE.ST_V : FE.ST_V + 3] = 0.0
        self._feas_state[FE.ST_Q : FE.ST_Q + 3] = np.asarray(q_a, dtype=float)
        self._obst[FE.OBST_STOPPED] = 0.0
        for name in ("shp_ring", "shp_state", "shp_user_ring", "shp_user_state"):
            self._buf[name][...] = 0.0
        self._q_a[:] = np.asarray(q_a, dtype=float)
        self._last_source = "gamepad"
        return y0.copy()

    def start_input_ramp(self, last_velocity: np.ndarray) -> None:
        """The operator input went stale: from now on zero input enters through the 1.4 Hz filter.
        Started at the velocity in effect (the filter's own state if the input was a gamepad),
        so the desired velocity ramps to zero without a jump."""
        if self._last_source not in FILTERED_SOURCES:
            self._gamepad.reset(np.asarray(last_velocity, dtype=float))

    def set_inversion(self, mode: str) -> None:
        """Switch flexible/rigid (the caller ensures rest); restarts at the current actuators."""
        q_a = self._q_a.copy()
        self.inversion = make_inversion(mode, self.cfg, self.weights)
        self.avoidance = Avoidance(
            self.cfg, self.avoidance.params, self.inversion.model, cutoff_hz=self.filters.distance_cutoff_hz
        )
        self._set_feasibility(self.feasibility_on)
        self._bind()
        self.reset(q_a)
        self.step_into(np.zeros(3), "gamepad", np.zeros((0, 3)))  # compile (or load) the new kernel
        self.reset(q_a)

    def set_filters(self, filters: FilterParams) -> None:
        """New cut-offs / a_f, live, without a jump: each low-pass keeps its state (output and
        derivative) and the return filter keeps a_f x, and with it y_f (:meth:`LowPass2.retune`,
        :meth:`ReturnHighPass.retune`). The coefficients change in place, in the arrays the
        fused step is bound to. Raises ConfigError, with nothing changed, for an invalid value."""
        for hz in (filters.gamepad_cutoff_hz, filters.desired_cutoff_hz):
            LowPass2(hz, self.dt)  # validate everything before changing anything
        LowPass2(filters.distance_cutoff_hz, self.dt, channels=1)
        ReturnHighPass(filters.return_a_f_per_s, self.dt)
        self._gamepad.retune(filters.gamepad_cutoff_hz)
        self._desired.retune(filters.desired_cutoff_hz)
        self._return.retune(filters.return_a_f_per_s)
        self._buf.set("ret", [self._return.a_f, self._return.ad, self._return.bd])
        self.avoidance.set_cutoff(filters.distance_cutoff_hz)
        self._feas_prm[FE.PRM_PEND : FE.PRM_PEND + 2] = FE.pending_row(self._desired.Ad, self.dt)
        self.filters = filters

    @property
    def braking_hr(self) -> tuple[np.ndarray, np.ndarray]:
        """Braking h and r per actuator (a [m, 1/m], b [m, 1/m], gamma [rad, 1/rad])."""
        return self._h.copy(), self._r.copy()

    def set_braking(self, h: np.ndarray, r: np.ndarray) -> None:
        """New braking parameters of eq. (1); the spline width follows h (0.1 h). Written in
        place into the buffer the fused step reads."""
        h = np.asarray(h, dtype=float)
        r = np.asarray(r, dtype=float)
        if h.shape != (3,) or r.shape != (3,) or not (np.all(np.isfinite(h)) and np.all(np.isfinite(r))):
            raise ConfigError("braking", f"need finite h and r for a, b, gamma, got {h!r}, {r!r}")
        if np.any(h <= 0) or np.any(r <= 0):
            raise ConfigError("braking", "h and r must be positive")
        self._h[:], self._r[:], self._delta[:] = h, r, SPLINE_FRACTION * h

    # --- the fused period -----------------------------------------------------------------------
    @property
    def fused_args(self) -> tuple:
        """The fused step's arguments before (source code, hands, hand count): for compiled loops
        that call :func:`controller.control._pipeline.step_flexible` (or ``step_rigid`` by
        ``inversion.mode``) themselves, on this pipeline's state (see :mod:`controller.offline._lockstep`)."""
        return self._fixed

    def source_code(self, source: str, n_hands: int) -> int:
        """The fused step's code of ``source``; raises like :meth:`step_into` for an unknown
        source or more than ``avoidance.max_hands`` hands. Remembers the source, as a step does."""
        src = KP.SOURCE_CODES.get(source)
        if src is None:
            raise ConfigError("source", f"must be one of {SOURCES}, got {source!r}")
        if n_hands > self._max_hands:
            raise ConfigError("hands", f"at most {self._max_hands} hands, got {n_hands}")
        self._last_source = source
        return src

    def step_into(self, yd_operator, source: str, hands: np.ndarray) -> int:
        """One control period in one compiled call; returns 0 (ok) or raises like :meth:`step`.

        ``hands``: a float64 C-contiguous (m, 3) array (x, y, radius); the outputs are in
        :attr:`out` (views below, :meth:`output` for a copy) until the next period.
        """
        if (
            not isinstance(hands, np.ndarray)
            or hands.dtype != np.float64
            or hands.ndim != 2
            or not hands.flags.c_contiguous
            or hands.shape[1] != 3
        ):
            hands = np.ascontiguousarray(np.asarray(hands, dtype=float).reshape(-1, 3))
        m = hands.shape[0]
        src = self.source_code(source, m)
        self._u[:] = yd_operator
        status = self._fused(*self._fixed, src, hands, m)
        if status != KP.PIPE_OK:
            self.raise_for(status)
        return status

    def raise_for(self, status: int) -> None:
        """The error of a fused step that returned ``status`` (what :meth:`step_into` raises)."""
        if status == KP.PIPE_AVOIDANCE_FAILED:
            raise ConfigError("q_a", f"no rigid pose closes the loop at actuator positions {self._q_a.copy()!r}")
        o = self.out
        y_d, yd_d, ydd_d = (o[i : i + 3].copy() for i in (KP.OUT_Y_D, KP.OUT_YD_D, KP.OUT_YDD_D))
        self.inversion.raise_for(status - KP.PIPE_INVERSION, y_d, yd_d, ydd_d)

    @property
    def y_user(self) -> np.ndarray:
        """(3,) the operator's path without avoidance [m, m, rad] after the last period: the Euler
        of the operator's share of the applied command (:mod:`controller.control.windup`; b_Pi
        y_i' with the stage off), through the input shaper as y_d is (a copy)."""
        return self._y_user.copy()

    @property
    def control_points(self) -> np.ndarray:
        """(n_cp, 2) control points [m] of the last period (a view)."""
        return self.avoidance._a["cp_pos"]

    def output(self, row: np.ndarray | None = None) -> PipelineOutput:
        """A :class:`PipelineOutput` (copies) of the last :meth:`step_into`, or of ``row``, a
        copy of :attr:`out` kept from an earlier period (the control points are the last ones)."""
        o = self.out if row is None else row
        return PipelineOutput(
            o[KP.OUT_Y_D : KP.OUT_Y_D + 3].copy(),
            o[KP.OUT_YD_D : KP.OUT_YD_D + 3].copy(),
            o[KP.OUT_YDD_D : KP.OUT_YDD_D + 3].copy(),
            o[KP.OUT_YD_USER : KP.OUT_YD_USER + 3].copy(),
            o[KP.OUT_UNBRAKED : KP.OUT_UNBRAKED + 3].copy(),
            o[KP.OUT_Y_F : KP.OUT_Y_F + 3].copy(),
            float(o[KP.OUT_B_PI]),
            o[KP.OUT_BRAKING : KP.OUT_BRAKING + 3].copy(),
            o[KP.OUT_Q_A : KP.OUT_Q_A + 3].copy(),
            o[KP.OUT_QD_A : KP.OUT_QD_A + 3].copy(),
            o[KP.OUT_Y_MODEL : KP.OUT_Y_MODEL + 3].copy(),
            float(o[KP.OUT_D_CRIT]),
            float(o[KP.OUT_D_FILT]),
            (int(o[KP.OUT_CP]), int(o[KP.OUT_OBS])),
            self.control_points.copy(),
        )

    # --- the block-by-block period (reference) --------------------------------------------------
    def step(self, yd_operator: np.ndarray, source: str, hands: np.ndarray) -> PipelineOutput:
        """One control period: operator EE velocity (3,), its source, hands (m, 3): x, y, radius."""
        if source not in SOURCES:
            raise ConfigError("source", f"must be one of {SOURCES}, got {source!r}")
        u = np.asarray(yd_operator, dtype=float)
        yd_user = self._gamepad.step(u)[0] if source in FILTERED_SOURCES else u.copy()
        self._last_source = source
        inv = self.inversion
        av = self.avoidance.step(inv.q, self._q_a, hands)
        y_f = self._return.step(av.v_piv) if self.avoidance_on else np.zeros(3)
        # eq. (1) on the stage's rigid estimate while the stage is on (controller.control._pipeline)
        q_brake = self._feas_state[FE.ST_Q : FE.ST_Q + 3] if self.feasibility_on else self._q_a
        self._factors[:] = 1.0
        b_pi = braking_product(q_brake, self._h, self._r, self._delta, self._factors) if self.braking_on else 1.0
        unbraked = yd_user + y_f
        closest = self.feasibility_on and self.feasibility_mode == "closest"
        b_cmd = 1.0 if closest else b_pi  # as the fused step
        t_u, t_f = b_cmd * yd_user, b_pi * y_f  # the stage's two parts (controller.control.windup)
        cmd = t_u + t_f if closest else b_cmd * unbraked
        m = np.asarray(hands).reshape(-1, 3).shape[0]
        a = self.avoidance
        n_seen = m if self.avoidance_on and self.feasibility_on and not closest else 0  # as the fused step
        if FE.obstacle_hold(self._obst, n_seen, av.critical_distance_filtered_m, a._a["lp"][1, 0]):
            cmd[:] = 0.0
            t_u[:] = 0.0
            t_f[:] = 0.0
        self.out[KP.OUT_OBSTACLE_STOP] = self._obst[FE.OBST_STOPPED]
        r_ahead = np.inf
        if self.feasibility_on:
            args, q_r = a.kernel_args, self._feas_state[FE.ST_Q : FE.ST_Q + 3]
            if not KA.rigid_ee_jacobian(q_r, args[0], args[1], *args[4:], self._feas_j):
                raise ConfigError("q_a", f"no rigid pose closes the loop at actuator positions {q_r!r}")
            qp, jp = self._buf["feas_qp"], self._buf["feas_jp"]
            if FE.probe_point(self._feas_j, cmd, self._feas_prm, self._feas_state, self._feas_ji, qp):
                ok = KA.rigid_ee_jacobian(qp, args[0], args[1], *args[4:], jp)
                r_ahead = FE.det3(jp) / self._feas_prm[FE.PRM_DET0] if ok else 0.0
        held = self._buf["shp_pend"]
        if self.feasibility_on:  # as the fused step
            SH.shaper_pending(self._shp_ring, self._shp_prm, self._shp_state, self.dt, held)
        stopped = self._obst[FE.OBST_STOPPED] > 0.0
        FE.feasible_command(self._feas_j, self._q_a, cmd, self._desired.x, self._feas_prm, self._feas_state,
                            self._feas_ji, self._feas_out, r_ahead, held, self._factors, t_f if stopped else y_f,
                            0.0 if stopped else b_pi, a._a["out"][KA.OUT_GRAD : KA.OUT_GRAD + 3])  # fmt: skip
        user, a_f = t_u, np.zeros(3)  # y_user and eq. (15)'s state as the fused step
        if self.feasibility_on:
            user = np.empty(3)
            if closest:
                fo = self._feas_out
                WU.applied_parts(fo[FE.OUT_PART : FE.OUT_PART + 3], cmd, fo[FE.OUT_PASSED], user, a_f)
            else:
                WU.applied_shares(t_u, t_f, cmd, user, a_f)
            if self.avoidance_on:
                WU.unwind_return(self._return.x, y_f, a_f, self.dt)
        SH.shape_command(self._buf["shp_user_ring"], self._shp_prm, self._buf["shp_user_state"], user,
                         self.feasibility_on)  # fmt: skip
        self._y_user[:] = self._y_user + self.dt * user
        SH.shape_command(self._shp_ring, self._shp_prm, self._shp_state, cmd, self.feasibility_on)
        yd_d, ydd_d = self._desired.step(cmd)
        self._y_d[:] = self._y_d + self.dt * self._yd_prev  # explicit Euler (paper Fig. 4)
        self._yd_prev[:] = yd_d
        out = inv.step(self._y_d, yd_d, ydd_d)
        self._q_a[:] = out.q_a
        return PipelineOutput(
            self._y_d.copy(),
            yd_d,
            ydd_d,
            yd_user,
            unbraked,
            y_f,
            float(b_pi),
            self._factors.copy() if self.braking_on else np.ones(3),
            out.q_a,
            out.qd_a,
            out.y_model,
            av.critical_distance_m,
            av.critical_distance_filtered_m,
            av.pair,
            av.control_points,
        )
