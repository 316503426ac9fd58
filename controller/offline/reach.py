"""What the robot could have done: the measuring side of issue 26 ("Never stuck").

Used by the stuck probe (:mod:`controller.offline.stuck`) and the random operator sessions
(:mod:`controller.offline.operator_sessions`) to judge a run after the fact; nothing here runs
in the controller. Four things:

* :class:`RigidLink3`: the rig's rigid kinematics (links straight, the loop closed in the
  configured elbow mode, as :func:`rigsim.exact_beam.rigid_pose`), vectorised over poses: link
  3's control points, the EE pose and their Jacobians with respect to the actuators (central
  differences; a test checks the EE Jacobian against the controller's
  :func:`controller.control._avoid.rigid_ee_jacobian`);
* :func:`stage_limits`: the feasibility stage's limits as the rig's config sets them today
  (``[limits]``, ``[feasibility]``; the flexible inversion's allowance divides speeds and
  accelerations, the EE acceleration limits apply to it alone) -- the same numbers as
  :meth:`controller.control.pipeline.Pipeline._set_feasibility` (test);
* :func:`closest_allowed`: the EE velocity closest to a command (weighted least squares) that
  pushes no actuator further into a hard bound it is at, nor c = a - b beyond the stretch
  limit: "a direction exists that the limits allow" when it keeps a share of the command;
* :func:`escape_speed`: the largest speed at which a point of link 3 can move along a
  direction within the actuator speed limits (and, with a time, what the acceleration limits
  let it reach from rest), optionally with the actuators at a bound held from moving outwards;
* :func:`without_ringing`: the true EE's motion without link 3's ringing (the rigid inversion
  leaves link 3's lowest mode, ~1.25 Hz at the middle pose, ringing at ~1 cm rms in the random
  sessions; the flexible inversion leaves ~0.02 mm).

Frame and units: the inertial frame (x along the rail, origin at slider a's middle position, y
into the workspace, angles counter-clockwise); actuators q = (a [m], b [m], gamma [rad]) from
their middle positions; EE pose (x [m], y [m], theta [rad]); velocities [m/s, m/s, rad/s].
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.signal import butter, sosfiltfilt

from controller.control import feasibility as FE
from rigsim.config import ASSETS_DIR, RigConfig

BOUND_TOL = np.array([2e-3, 2e-3, 0.01])  # an actuator this close to its hard bound is at it [m, m, rad]
C_TOL_M = 2e-3  # c = a - b this close to the stretch limit is at it [m]
FD_STEP = 1e-6  # central differences [m or rad]
RINGING_CUTOFF_HZ = 0.4  # without_ringing's low-pass


def full_stick() -> np.ndarray:
    """The gamepad's full deflection (``assets/gamepad.toml``): (v_max, v_max, omega_max)
    [m/s, m/s, rad/s]; the console clips the xy magnitude to v_max, omega to omega_max."""
    with open(ASSETS_DIR / "gamepad.toml", "rb") as f:
        d = tomllib.load(f)
    return np.array([d["v_max_m_per_s"], d["v_max_m_per_s"], d["omega_max_rad_per_s"]], dtype=float)


class RigidLink3:
    """Rigid kinematics of the rig ``cfg`` (module doc). Every method takes actuator positions
    ``q`` (..., 3) and works on any leading shape."""

    def __init__(self, cfg: RigConfig) -> None:
        g = cfg.geometry
        self.cfg = cfg
        self._o, self._l1, self._l21, self._l22 = (
            g.slider_b_offset_m,
            g.link1_length_m,
            g.link21_length_m,
            g.link22_length_m,
        )
        self._side = float(g.o2_side)
        self.l3 = g.link3_length_m
        self.xs = np.array(cfg.control_points.link3_positions_m, dtype=float)  # [m] from the motor, EE first

    def _motor_and_angle(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link 3's base (the motor point) (..., 2) [m] and its angle theta3 = beta + gamma [rad]
        (:func:`rigsim.model.passive_angles` in closed form; NaN where the loop cannot close)."""
        q = np.asarray(q, dtype=float)
        a, b, gamma = q[..., 0], q[..., 1], q[..., 2]
        d = self._o + b - a
        x_rel = (d * d + self._l1**2 - self._l21**2) / (2.0 * d)
        with np.errstate(invalid="ignore"):
            y = self._side * np.sqrt(self._l1**2 - x_rel * x_rel)
        beta = np.arctan2(-y, d - x_rel)
        motor = np.stack([self._o + b + self._l22 * np.cos(beta), self._l22 * np.sin(beta)], axis=-1)
        return motor, beta + gamma

    def points(self, q: np.ndarray, xs: np.ndarray | None = None) -> np.ndarray:
        """Points of link 3 at arc positions ``xs`` [m] from the motor (default: the control
        points, EE first): (..., len(xs), 2) [m]."""
        xs = self.xs if xs is None else np.asarray(xs, dtype=float)
        motor, th = self._motor_and_angle(q)
        e = np.stack([np.cos(th), np.sin(th)], axis=-1)
        return motor[..., None, :] + xs[:, None] * e[..., None, :]

    def ee_pose(self, q: np.ndarray) -> np.ndarray:
        """The EE pose (x, y, theta) (..., 3) [m, m, rad]: the gripper point and link 3's angle."""
        motor, th = self._motor_and_angle(q)
        return np.concatenate([motor + self.l3 * np.stack([np.cos(th), np.sin(th)], axis=-1), th[..., None]], -1)

    def _jacobian(self, f, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        cols = []
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = FD_STEP
            cols.append((f(q + dq) - f(q - dq)) / (2.0 * FD_STEP))
        return np.stack(cols, axis=-1)

    def ee_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J_ef (..., 3, 3): EE velocity (x', y', theta') per unit actuator velocity (eq. 8a, rigid)."""
        return self._jacobian(self.ee_pose, q)

    def point_jacobians(self, q: np.ndarray, xs: np.ndarray | None = None) -> np.ndarray:
        """(..., len(xs), 2, 3): each point's velocity [m/s] per unit actuator velocity."""
        return self._jacobian(lambda qq: self.points(qq, xs), q)


@dataclass(frozen=True)
class StageLimits:
    """The feasibility stage's limits for one inversion (:func:`stage_limits`)."""

    v_lim: np.ndarray  # (3,) actuator speed limits [m/s, m/s, rad/s]
    a_lim: np.ndarray  # (3,) actuator acceleration limits [m/s^2, m/s^2, rad/s^2]
    ee_a_lim: np.ndarray  # (3,) EE acceleration limits [m/s^2, m/s^2, rad/s^2] (inf: the rigid inversion)
    hi: np.ndarray  # (3,) hard bounds: |q_j| <= hi_j [m, m, rad]
    c_max: float  # the stretch limit of c = a - b [m] (the singularity as a range end)
    brake_h: np.ndarray  # (3,) eq. 1's h: the |q| where its factor is 1/2 [m, m, rad]


def stage_limits(cfg: RigConfig, inversion: str, kin: RigidLink3 | None = None) -> StageLimits:
    """The stage's limits on rig ``cfg`` for ``inversion`` ("flexible" | "rigid"), computed as
    the pipeline computes them; c_max by :func:`controller.control.feasibility.stretch_limit`
    on r = det J_ef / det J_ef(middle pose) of :class:`RigidLink3` (a loop that does not close
    counts as r = 0)."""
    if inversion not in ("flexible", "rigid"):
        raise ValueError(f"inversion must be flexible or rigid, got {inversion!r}")
    kin = kin or RigidLink3(cfg)
    fz, lim = cfg.feasibility, cfg.limits
    allow = fz.flexible_allowance if inversion == "flexible" else 1.0
    s, r = lim.slider_speed_max_m_per_s, lim.rotary_speed_max_rad_per_s
    v_lim = fz.speed_fraction * np.array([s, s, r]) / allow
    a = fz.slider_accel_max_m_per_s2
    a_lim = np.array([a, a, fz.rotary_accel_max_rad_per_s2]) / allow
    ee = np.array([fz.ee_accel_max_m_per_s2, fz.ee_accel_max_m_per_s2, fz.ee_angular_accel_max_rad_per_s2])
    ee = ee if inversion == "flexible" else np.full(3, np.inf)
    hi = np.array(cfg.actuators.ranges) * (1.0 - lim.range_margin - fz.position_guard_fraction)
    det0 = float(np.linalg.det(kin.ee_jacobian(np.zeros(3))))

    def r_of_c(c: float) -> float:
        with np.errstate(invalid="ignore"):
            det = float(np.linalg.det(kin.ee_jacobian(np.array([0.5 * c, -0.5 * c, 0.0]))))
        return det / det0 if math.isfinite(det) else 0.0

    acts = cfg.actuators
    h = np.array([acts.a.braking_h_m, acts.b.braking_h_m, acts.gamma.braking_h_rad])
    return StageLimits(v_lim, a_lim, ee, hi, FE.stretch_limit(r_of_c), h)


def active_bounds(q: np.ndarray, lim: StageLimits, zone: str = "hard") -> tuple[np.ndarray, bool]:
    """Which bounds the actuators ``q`` (3,) are at: (side (3,) of +1 / -1 for an actuator at its
    upper / lower end, 0 for none; c at the stretch limit). ``zone`` "hard": within
    :data:`BOUND_TOL` of the hard bound (c within :data:`C_TOL_M` of c_max); "braking": beyond
    eq. 1's h (where its factor is below 1/2), or at the hard bound (c beyond c_max - 1 cm)."""
    q = np.asarray(q, dtype=float)
    if zone == "hard":
        near = np.abs(q) >= lim.hi - BOUND_TOL
        c_at = q[0] - q[1] >= lim.c_max - C_TOL_M
    elif zone == "braking":
        near = (np.abs(q) >= lim.brake_h) | (np.abs(q) >= lim.hi - BOUND_TOL)
        c_at = q[0] - q[1] >= lim.c_max - 0.01
    else:
        raise ValueError(f"zone must be hard or braking, got {zone!r}")
    return np.where(near, np.sign(q), 0.0), bool(c_at)


def _constraint_rows(sides: np.ndarray, c_at: bool) -> np.ndarray:
    """Rows B of B w <= 0 on actuator velocities w: no outward motion at a bound, c not rising."""
    rows = [sides[j] * np.eye(3)[j] for j in range(3) if sides[j] != 0.0]
    if c_at:
        rows.append(np.array([1.0, -1.0, 0.0]))
    return np.array(rows, dtype=float).reshape(-1, 3)


def closest_allowed(u: np.ndarray, J: np.ndarray, sides: np.ndarray, c_at: bool, weight: np.ndarray) -> np.ndarray:
    """The EE velocity v (3,) closest to the command ``u`` (3,) in the norm |diag(weight) (v - u)|
    whose actuator velocities w = J^-1 v push no bound further (``sides``, ``c_at`` as
    :func:`active_bounds` gives them; J = J_ef (3, 3)): the projection onto a polyhedral cone,
    exact by enumerating the active sets (at most 4 constraints): the feasible candidate nearest
    to u is the projection."""
    u = np.asarray(u, dtype=float)
    B = _constraint_rows(np.asarray(sides, dtype=float), c_at)
    if B.shape[0] == 0:
        return u.copy()
    Winv = np.diag(1.0 / np.asarray(weight, dtype=float))
    A = B @ np.linalg.inv(J) @ Winv  # the constraints on z = W v
    z_u = u / Winv.diagonal()
    best, best_d = np.zeros(3), math.inf
    for k in range(B.shape[0] + 1):
        for S in itertools.combinations(range(B.shape[0]), k):
            As = A[list(S)]
            if k:
                G = As @ As.T
                if abs(np.linalg.det(G)) < 1e-12:
                    continue
                z = z_u - As.T @ np.linalg.solve(G, As @ z_u)
            else:
                z = z_u
            if np.all(A @ z <= 1e-9 * (1.0 + np.linalg.norm(z_u))):
                d = float(np.linalg.norm(z - z_u))
                if d < best_d:
                    best, best_d = z, d
    return Winv @ best


def _lp_max(g: np.ndarray, box: np.ndarray, sides: np.ndarray, c_at: bool) -> float:
    """max g . w over |w_j| <= box_j with the outward motion of the actuators at a bound
    (``sides``) and c rising (``c_at``) excluded; >= 0 (w = 0 is allowed)."""
    lo, hi = -box.copy(), box.copy()
    for j in range(3):
        if sides[j] > 0:
            hi[j] = 0.0
        elif sides[j] < 0:
            lo[j] = 0.0
    if not c_at:  # a box: the closed form
        return float(np.sum(np.maximum(g * lo, g * hi)))
    res = linprog(-g, A_ub=np.array([[1.0, -1.0, 0.0]]), b_ub=[0.0], bounds=list(zip(lo, hi, strict=True)),
                  method="highs")  # fmt: skip
    return -float(res.fun) if res.status == 0 and res.fun is not None else 0.0


def escape_speed(
    n: np.ndarray,
    Jp: np.ndarray,
    Jef: np.ndarray,
    lim: StageLimits,
    *,
    sides: np.ndarray | None = None,
    c_at: bool = False,
    tau_s: float = math.inf,
) -> float:
    """The largest speed [m/s] of a link-3 point along the unit direction ``n`` (2,): within the
    actuator speed limits, max n . Jp w over |w_j| <= v_lim_j; with ``tau_s`` [s] at most what
    the acceleration limits reach from rest in that time, tau_s times the largest acceleration
    of the point along n within the actuator limits (and the EE limits, mapped through
    J_ef^-1: the smaller of the two maxima, an upper bound of their joint one). ``sides``,
    ``c_at``: bounds whose outward motion is excluded (:func:`active_bounds`). ``Jp`` (2, 3)
    the point's Jacobian, ``Jef`` (3, 3) the EE's."""
    sides = np.zeros(3) if sides is None else np.asarray(sides, dtype=float)
    g = np.asarray(n, dtype=float) @ Jp  # the point's speed along n per unit actuator velocity
    v = _lp_max(g, lim.v_lim, sides, c_at)
    if math.isfinite(tau_s):
        acc = _lp_max(g, lim.a_lim, sides, c_at)
        if np.all(np.isfinite(lim.ee_a_lim)):
            # through the EE accelerations: the point's acceleration per unit EE acceleration is
            # Jp J_ef^-1; the bound's exclusions do not apply to this box (an upper bound)
            acc = min(acc, float(np.sum(np.abs(g @ np.linalg.inv(Jef)) * lim.ee_a_lim)))
        v = min(v, acc * max(tau_s, 0.0))
    return v


def without_ringing(x: np.ndarray, dt: float) -> np.ndarray:
    """``x`` (n, k) sampled every ``dt`` [s] through a zero-phase low-pass (a 2nd-order Butterworth
    at 0.4 Hz run forward and backward: amplitude response 1 / (1 + (f / 0.4 Hz)^4), link 3's
    ringing at 1.25 Hz ~100x smaller; no lag, and a ramp passes unchanged): the motion an
    operator follows by eye."""
    sos = butter(2, RINGING_CUTOFF_HZ, fs=1.0 / dt, output="sos")
    return sosfiltfilt(sos, np.asarray(x, dtype=float), axis=0)
