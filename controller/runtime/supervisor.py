"""The controller's supervisor: limit rule, watchdog, rig link, operator lease, e-stop latch and
reset at rest -- pure logic, no bus and no clock (every call takes ``now_ns``, monotonic [ns]).

The live controller (:mod:`controller.runtime.node`) asks it each period, in this order:

1. :meth:`Supervisor.rig_link`: is the rig connected (a measurement within ``rig_timeout_s``)?
   A rig that was seen and is lost latches ``rig_lost``;
2. :meth:`Supervisor.check_measured`: measured actuators beyond range x (1 - margin) or strains
   beyond ``strain_max`` latch (docs/rig.md's limit rule, :class:`Limits`);
3. :meth:`Supervisor.command_fresh`: the operator command counts while it is younger than
   ``watchdog_s`` and its sender still holds the lease (else: stale, the velocity ramps to 0);
4. :meth:`Supervisor.check_desired`: desired actuators beyond range x (1 - margin) or desired
   speeds beyond their limits latch; only a setpoint that passes is sent;
5. :meth:`Supervisor.take_reset`: a reset accepted from the lease holder clears the latch only
   with the robot *measured* at rest (:class:`RestMonitor`: the encoders' speeds below
   :data:`REST_SPEED_MEASURED` for :data:`REST_HOLD_S`), an e-stop latched for at least
   :data:`LATCH_MIN_S` and shown in a published state (:meth:`Supervisor.published`), and never
   in the period an e-stop arrived. What the controller *commands* says nothing here: while
   latched it commands zero itself.

:meth:`Supervisor.begin` starts each period (its time, the e-stops counted so far).

With each new measurement, :meth:`Supervisor.check_rig` compares what the rig reports with
what this controller commanded -- no silent divergence: a rig that obeys another controller
(``rig_claimed``), dropped setpoints of another sender (``foreign_setpoints``), holds after
refusing a setpoint (``rig_holding``), or whose encoders stay beyond :data:`DIVERGENCE` of the
setpoint for :data:`DIVERGENCE_S` of the rig's time (``rig_diverged``) latches the e-stop with that reason. A rig
that holds because it lost its controller (``controller_lost``: this one stalled or has just
started, or its setpoints are late on a loaded machine) is not a fault -- the next setpoint
claims it again -- unless the commanded motion moves on without it: then it departs
(``rig_diverged``).

E-stops from any sender latch through :meth:`Supervisor.accept_estop`. Latching is idempotent,
so no e-stop is ever dropped as a repeat: a message's ``sender`` and ``seq`` are labels that
anybody may write, and nothing in them changes how this or a later e-stop is treated. Once
latched, the reason stays the first one until a reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.runtime.authority import OperatorLease, SignalDeduplicator
from rigsim.config import RigConfig
from rigsim.plant import RigStatus

NAMES = ("a", "b", "gamma")
DIVERGENCE = (0.01, 0.01, 0.1)  # [m, m, rad]: encoders this far from the setpoint ...
DIVERGENCE_S = 0.1  # [s] of rig time: ... for this long: the rig does not follow (servo lag ~1 mm per ms at 1 m/s)
STALL_S = 0.01  # [s]: a controller this late between two checks was stalled (the rig's report then restarts)
SAFETY_GROUPS = ("avoidance", "braking", "feasibility")  # only the lease holder may change these
# Measured rest (RestMonitor). The encoders are quantised (1 um; gamma 2^17 counts a turn, 48 urad):
# over REST_WINDOW_S a count is 0.02 mm/s on a slider and 1 mrad/s on gamma, and link 3's 2 Hz
# bending back-drives gamma by a few counts at rest (~3 mrad/s at 5 counts), so gamma's bound is
# 5x its count noise; the sliders' is the commanded rest speed of the live loop.
REST_WINDOW_S = 0.05  # [s] of rig time: the speed is the encoders' change over this window
REST_SPEED_MEASURED = (1e-3, 1e-3, 5e-3)  # [m/s, m/s, rad/s]: below these the robot is at rest ...
REST_HOLD_S = 0.2  # [s] ... for this long before a reset may clear an e-stop
LATCH_MIN_S = 0.1  # [s]: an e-stop holds at least this long (and until a state has shown it)


@dataclass(frozen=True)
class Limits:
    """docs/rig.md's limit rule in numbers: ``range`` is each actuator's range x (1 - margin) [m, m,
    rad] from its middle, ``full_range`` the range itself, ``speed_max`` [m/s, m/s, rad/s],
    ``strain_max`` [-]. :meth:`from_config` is the one place these are built from the rig."""

    range: tuple[float, float, float]
    full_range: tuple[float, float, float]
    speed_max: tuple[float, float, float]
    strain_max: float

    @staticmethod
    def from_config(cfg: RigConfig) -> Limits:
        act, lim = cfg.actuators, cfg.limits
        full = act.ranges
        s = lim.slider_speed_max_m_per_s
        keep = 1.0 - lim.range_margin
        return Limits(
            range=(full[0] * keep, full[1] * keep, full[2] * keep),
            full_range=full,
            speed_max=(s, s, lim.rotary_speed_max_rad_per_s),
            strain_max=lim.strain_max,
        )

    def range_array(self) -> np.ndarray:
        return np.array(self.range)

    def speed_array(self) -> np.ndarray:
        return np.array(self.speed_max)

    def position_trip(self, label: str, q) -> str | None:
        """The reason if an actuator position of ``q`` (a, b, gamma, ...) lies beyond range."""
        for j in range(3):
            if not abs(q[j]) <= self.range[j]:  # NaN trips too
                return f"limit: {label} {NAMES[j]} = {q[j]:.4f} beyond {self.range[j]:.4f}"
        return None

    def speed_trip(self, qd) -> str | None:
        for j in range(3):
            if not abs(qd[j]) <= self.speed_max[j]:
                return f"limit: desired actuator speed {NAMES[j]}' = {qd[j]:.3f} beyond {self.speed_max[j]:.3f}"
        return None

    def strain_trip(self, strains) -> str | None:
        for j, e in enumerate(strains):
            if not abs(e) <= self.strain_max:
                return f"limit: strain of link {j + 2} = {e:.6f} beyond {self.strain_max:.6f}"
        return None


class RestMonitor:
    """Is the robot at rest, by its encoders? Pure: fed each new measurement's rig time [s] and
    encoders (a [m], b [m], gamma [rad], ...).

    The speed of each actuator is its encoders' change over the last :data:`REST_WINDOW_S` of
    rig time (one estimate a window, from whole measurements); :meth:`rest_s` is how long every
    estimate has been below its bound. A window with a NaN, a rig time that goes back (a
    restarted rig) or a gap longer than two windows starts over: nothing is known then."""

    def __init__(self, bounds=REST_SPEED_MEASURED, window_s: float = REST_WINDOW_S) -> None:
        self.bounds = tuple(float(b) for b in bounds)
        self.window_s = window_s
        self.speed = (math.inf, math.inf, math.inf)  # the last estimate [m/s, m/s, rad/s]
        self._ref: tuple[float, float, float, float] | None = None  # (t, a, b, gamma) of the window's start
        self._rest_since = math.nan  # rig time [s] since which every estimate is below its bound
        self._t = math.nan  # the newest measurement's rig time [s]

    def add(self, t_s: float, encoders) -> None:
        q0, q1, q2 = float(encoders[0]), float(encoders[1]), float(encoders[2])
        ref = self._ref
        if ref is None or not t_s >= self._t or t_s - self._t > 2 * self.window_s:
            self._start(t_s, q0, q1, q2)
            return
        self._t = t_s
        dt = t_s - ref[0]
        if dt < self.window_s:
            return
        v = (abs(q0 - ref[1]) / dt, abs(q1 - ref[2]) / dt, abs(q2 - ref[3]) / dt)
        if not all(math.isfinite(x) for x in v):
            self._start(t_s, q0, q1, q2)
            return
        self.speed = v
        b = self.bounds
        if v[0] < b[0] and v[1] < b[1] and v[2] < b[2]:
            if math.isnan(self._rest_since):
                self._rest_since = ref[0]
        else:
            self._rest_since = math.nan
        self._ref = (t_s, q0, q1, q2)

    def _start(self, t_s: float, q0: float, q1: float, q2: float) -> None:
        self._ref = (t_s, q0, q1, q2) if all(math.isfinite(x) for x in (t_s, q0, q1, q2)) else None
        self._t = t_s if self._ref is not None else math.nan
        self.speed = (math.inf, math.inf, math.inf)
        self._rest_since = math.nan

    def rest_s(self) -> float:
        """[s] of rig time at rest up to the newest measurement; 0 when moving or not known."""
        return 0.0 if math.isnan(self._rest_since) else self._t - self._rest_since

    def moving_detail(self) -> str:
        """Which actuator moves, in words (for a refused reset)."""
        v, b = self.speed, self.bounds
        if not all(math.isfinite(x) for x in v):
            return "no speed measured yet"
        for j in range(3):
            if not v[j] < b[j]:
                return f"{NAMES[j]} moves at {_speed_words(j, v[j])}"
        return f"at rest for {self.rest_s():.2f} s of {REST_HOLD_S:g} s"


def _speed_words(j: int, v: float) -> str:
    return f"{v * 1e3:.1f} mm/s" if j < 2 else f"{v:.3f} rad/s"


class Supervisor:
    """See the module docstring. ``estop_reason`` is "" while no e-stop is latched."""

    def __init__(self, limits: Limits, *, watchdog_s: float, rig_timeout_s: float) -> None:
        if not (watchdog_s > 0 and rig_timeout_s > 0 and math.isfinite(watchdog_s + rig_timeout_s)):
            raise ValueError(f"watchdog_s and rig_timeout_s must be > 0, got {watchdog_s}, {rig_timeout_s}")
        self.limits = limits
        self.watchdog_ns = int(watchdog_s * 1e9)
        self.rig_timeout_ns = int(rig_timeout_s * 1e9)
        self.lease = OperatorLease()
        self._resets = SignalDeduplicator()
        self.estop_reason = ""
        self.estops_acted = 0  # e-stop messages that acted (a reset in the same period loses)
        self.estop_by = ""  # the sender label of the e-stop message that latched last
        self.rest = RestMonitor()
        self._now_ns = 0  # this period's time (begin)
        self._estops_before = 0  # estops_acted when this period began
        self._latched_ns = 0  # when the e-stop latched
        self._shown = False  # a published state has shown the latched e-stop
        self.rig_seen = False
        self._foreign = -1  # the rig's foreign-setpoint count last seen (-1: none yet)
        self._departed_us = -1  # rig time [us] since which the encoders are beyond DIVERGENCE (-1: they are not)
        self._checked_ns = 0  # this controller's time of the last check_rig
        self._rig_t_us = 0  # the rig's time in it [us]
        self._divergence_us = round(DIVERGENCE_S * 1e6)
        self._stall_ns = int(STALL_S * 1e9)
        self._stall_us = round(STALL_S * 1e6)

    # --- messages (each returns None when accepted, else the drop-counter reason) ------------
    def accept_lease(self, sender: str, token: str, action: str, duration_s: float, now_ns: int) -> str | None:
        if action == "release":
            return self.lease.release(sender, token, now_ns)
        return self.lease.take(sender, token, duration_s, now_ns)

    def authorize(self, sender: str, token: str, now_ns: int) -> str | None:
        """Commands, hands, parameter sets: only from the lease holder with its token."""
        return self.lease.authorize(sender, token, now_ns)

    def accept_estop(self, sender: str, seq: int, reason: str) -> str | None:
        """Every e-stop latches, from any sender, and none is dropped: latching is idempotent, so
        a repeat (or one while latched) only keeps the latch, and counts against a reset in the
        same period. ``sender`` and ``seq`` are not looked at (module docstring)."""
        self.estops_acted += 1
        if not self.estop_reason:
            self.estop_by = sender  # the label of the e-stop that latched (the event log's "who")
        self.latch(f"estop: {reason}")
        return None

    def accept_reset(self, sender: str, seq: int, token: str, now_ns: int) -> str | None:
        """A reset from the lease holder, once per message (acted on by :meth:`take_reset`)."""
        refused = self.lease.authorize(sender, token, now_ns)
        if refused is not None:
            return refused
        return None if self._resets.is_new(sender, seq) else "duplicate"

    def params_refusal(self, sender: str, token: str, names, now_ns: int) -> dict[str, str] | None:
        """Who may set parameters: the lease holder (with its token) at any time; while nobody
        holds the lease, anyone, but only outside the safety groups (avoidance, braking,
        feasibility: their switches and limits need the lease, so that nobody switches a safety
        function off, or a limit away, for the next operator). None when the set
        may go ahead, else the refusal per field (or ``request``). Safe from another thread:
        the lease state is read whole."""
        holder = self.lease.holder(now_ns)
        if holder:
            if self.lease.authorize(sender, token, now_ns) is None:
                return None
            return {"request": f"no_authority: {holder} holds the operator lease"}
        refused = {
            k: "needs the operator lease (take control first)" for k in names if k.split(".")[0] in SAFETY_GROUPS
        }
        return refused or None

    # --- the period -------------------------------------------------------------------------
    def begin(self, now_ns: int) -> None:
        """A period starts at ``now_ns``: what it latches is latched then, and an e-stop from
        now on wins over a reset in the same period."""
        self._now_ns = now_ns
        self._estops_before = self.estops_acted

    def latch(self, reason: str) -> None:
        if not self.estop_reason:
            self.estop_reason = reason
            self._latched_ns = self._now_ns
            self._shown = False

    def published(self, estop_shown: bool) -> None:
        """A state was published; ``estop_shown``: it showed the e-stop latched now."""
        if estop_shown and self.estop_reason:
            self._shown = True

    def measured(self, t_rig_s: float, encoders) -> None:
        """A new measurement at rig time ``t_rig_s`` [s]: the rest monitor's input."""
        self.rest.add(t_rig_s, encoders)

    def rig_link(self, has_measurement: bool, received_ns: int, now_ns: int) -> bool:
        """Connected: a measurement within ``rig_timeout_s``; losing a rig once seen latches."""
        connected = has_measurement and now_ns - received_ns < self.rig_timeout_ns
        if connected:
            self.rig_seen = True
        elif self.rig_seen:
            self.latch("rig_lost")
        return connected

    def check_measured(self, encoders, strains) -> None:
        reason = self.limits.position_trip("measured actuator", encoders) or self.limits.strain_trip(strains)
        if reason:
            self.latch(reason)

    def check_rig(self, status: RigStatus, me: str, encoders, setpoint, t_rig_s: float, now_ns: int) -> None:
        """The rig's report at its time ``t_rig_s`` [s] against this controller (``me``, its sender
        id) and the setpoint it sent last (a, b, gamma); latches the reasons of the module doc.
        ``status.controller`` "" is a rig without a claim (in this process, or between two
        controllers). The time departed is counted in the rig's time, so that a rig starved of
        the CPU is not taken for one that does not follow, and starts again when this controller
        itself was stalled (more than :data:`STALL_S` since its last check at ``now_ns``) or the
        rig's time leaps by more than that between two reports (the backlog of reports queued
        during a stall, drained a poll at a time): what the rig reports then is this
        controller's silence."""
        t_us = round(t_rig_s * 1e6)  # [us]: whole periods compare exactly
        # this controller stalled, a backlog of old reports drains (the rig's time leaps), or a new rig
        if now_ns - self._checked_ns > self._stall_ns or not 0 <= t_us - self._rig_t_us <= self._stall_us:
            self._departed_us = -1
        self._checked_ns, self._rig_t_us = now_ns, t_us
        n = status.foreign_setpoints
        if self._foreign < 0 or n < self._foreign:  # the first report, or a restarted rig
            self._foreign = n
        elif n > self._foreign:
            self.latch(f"foreign_setpoints: the rig dropped {n - self._foreign} setpoints of another sender")
            self._foreign = n
        if status.controller and status.controller != me:
            self.latch(f"rig_claimed: the rig obeys {status.controller}, not this controller")
        if status.holding and not status.reason.startswith("controller_lost"):
            self.latch(f"rig_holding: {status.reason}")
            self._departed_us = -1
            return
        b0, b1, b2 = DIVERGENCE  # (a rig waiting for setpoints that do not come departs once they move on)
        d0, d1, d2 = abs(encoders[0] - setpoint[0]), abs(encoders[1] - setpoint[1]), abs(encoders[2] - setpoint[2])
        if d0 <= b0 and d1 <= b1 and d2 <= b2:  # (NaN departs)
            self._departed_us = -1
        elif self._departed_us < 0:
            self._departed_us = t_us
        elif t_us - self._departed_us >= self._divergence_us:
            j = 0 if not d0 <= b0 else (1 if not d1 <= b1 else 2)
            scale, unit = (1e3, "mm") if j < 2 else (1.0, "rad")
            self.latch(
                f"rig_diverged: {NAMES[j]} {scale * (d0, d1, d2)[j]:.3g} {unit} from its setpoint for "
                f"{DIVERGENCE_S:g} s (bound {scale * DIVERGENCE[j]:g} {unit})"
            )

    def command_fresh(self, sender: str, token: str, received_ns: int, now_ns: int) -> bool:
        return now_ns - received_ns < self.watchdog_ns and self.lease.authorize(sender, token, now_ns) is None

    def check_desired(self, q_a, qd_a) -> bool:
        """True when the desired actuator state may be sent; else the e-stop is latched."""
        reason = self.limits.position_trip("desired actuator", q_a) or self.limits.speed_trip(qd_a)
        if reason:
            self.latch(reason)
            return False
        return True

    def take_reset(self, rig_connected: bool) -> tuple[str, str] | None:
        """Act on an accepted reset in this period: None when the latch was cleared, else
        ``(why, detail)``: ``estop_after_reset`` (an e-stop came in the same period),
        ``not_latched``, ``too_soon`` (latched less than :data:`LATCH_MIN_S`, or no state has
        shown it yet), ``no_rig`` (no measurement: rest cannot be measured), ``moving`` (not at
        rest for :data:`REST_HOLD_S` by the encoders)."""
        if self.estops_acted != self._estops_before:
            return "estop_after_reset", "an e-stop came in the same period"
        if not self.estop_reason:
            return "not_latched", "no e-stop is latched"
        held_s = (self._now_ns - self._latched_ns) * 1e-9
        if held_s < LATCH_MIN_S or not self._shown:
            return "too_soon", f"latched {held_s * 1e3:.0f} ms ago (holds at least {LATCH_MIN_S * 1e3:.0f} ms)"
        if not rig_connected:
            return "no_rig", "no rig measurement: rest cannot be measured"
        if self.rest.rest_s() < REST_HOLD_S:
            return "moving", self.rest.moving_detail()
        self.estop_reason = ""
        return None
