"""Operator inputs of the console as pure functions: gamepad mapping, mouse law, authority.

Nothing here talks to a device, a browser or the bus, so every rule is unit-tested as is. The
1.4 Hz smoothing of ALGORITHMS.md §1 lives in the controller (one place): the console sends the
mapped velocity with its source, and the controller filters gamepad input.

Frames and units: velocities are end-effector velocities in the inertial frame of RIG.md
(x along the rail, y into the workspace, counter-clockwise positive), [m/s, m/s, rad/s].
"""

from __future__ import annotations

import math
import threading
import tomllib
from dataclasses import dataclass
from pathlib import Path

from rigsim.errors import ConfigError

ASSETS = Path(__file__).resolve().parents[1] / "assets"
COMPONENTS = ("vx", "vy", "omega")


class InputConfigError(ConfigError):
    """A mapping or mouse-law parameter that cannot work; names the field and why."""

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        super().__init__(field, reason)


def _positive(field: str, v: object, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= hi:
        raise InputConfigError(field, f"must be a number in (0, {hi:g}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class AxisMap:
    axis: int
    scale: float


@dataclass(frozen=True)
class GamepadMapping:
    """Axes -> EE velocity (see ``assets/gamepad.toml``)."""

    axes: dict[str, AxisMap]
    deadzone: float
    deadman_button: int
    estop_button: int
    v_max_m_per_s: float
    omega_max_rad_per_s: float

    @staticmethod
    def from_dict(d: dict) -> GamepadMapping:
        known = {"deadzone", "deadman_button", "estop_button", "v_max_m_per_s", "omega_max_rad_per_s", "axes"}
        for k in d:
            if k not in known:
                raise InputConfigError(k, f"unknown key (known: {', '.join(sorted(known))})")
        axes_d = d.get("axes", {})
        if set(axes_d) != set(COMPONENTS):
            raise InputConfigError("axes", f"needs exactly {COMPONENTS}, got {sorted(axes_d)}")
        axes = {}
        for c in COMPONENTS:
            a = axes_d[c]
            if not isinstance(a.get("axis"), int) or isinstance(a.get("axis"), bool) or not 0 <= a["axis"] < 32:
                raise InputConfigError(f"axes.{c}.axis", f"must be an axis number 0..31, got {a.get('axis')!r}")
            s = a.get("scale", 1.0)
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not 0 < abs(s) <= 1:
                raise InputConfigError(f"axes.{c}.scale", f"must be in [-1, 0) or (0, 1], got {s!r}")
            axes[c] = AxisMap(a["axis"], float(s))
        dz = d.get("deadzone", 0.08)
        if isinstance(dz, bool) or not isinstance(dz, (int, float)) or not 0 <= dz < 0.9:
            raise InputConfigError("deadzone", f"must be in [0, 0.9), got {dz!r}")
        buttons = {}
        for k in ("deadman_button", "estop_button"):
            b = d.get(k)
            if not isinstance(b, int) or isinstance(b, bool) or not 0 <= b < 64:
                raise InputConfigError(k, f"must be a button number 0..63, got {b!r}")
            buttons[k] = b
        return GamepadMapping(
            axes,
            float(dz),
            buttons["deadman_button"],
            buttons["estop_button"],
            _positive("v_max_m_per_s", d.get("v_max_m_per_s"), 1.0),
            _positive("omega_max_rad_per_s", d.get("omega_max_rad_per_s"), 6.0),
        )

    @staticmethod
    def load(path: str | Path | None = None) -> GamepadMapping:
        p = Path(path) if path else ASSETS / "gamepad.toml"
        try:
            with open(p, "rb") as f:
                return GamepadMapping.from_dict(tomllib.load(f))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise InputConfigError(str(p), str(exc)) from exc

    def command(self, axes: list[float], buttons: list[bool]) -> tuple[tuple[float, float, float], bool]:
        """(velocity, deadman) for one reading. A missing axis/button counts as 0/released; a
        non-finite axis as 0. Without the deadman the velocity is zero."""

        def axis(i: int) -> float:
            v = axes[i] if i < len(axes) else 0.0
            v = v if math.isfinite(v) else 0.0
            v = max(-1.0, min(1.0, v))
            mag = abs(v)
            if mag <= self.deadzone:
                return 0.0
            return math.copysign((mag - self.deadzone) / (1.0 - self.deadzone), v)

        deadman = self.deadman_button < len(buttons) and bool(buttons[self.deadman_button])
        if not deadman:
            return (0.0, 0.0, 0.0), False
        vx, vy, om = (axis(self.axes[c].axis) * self.axes[c].scale for c in COMPONENTS)
        # the stick's xy deflection is a direction and a magnitude: clip the magnitude, not each axis
        lin = math.hypot(vx, vy)
        k = self.v_max_m_per_s / max(1.0, lin)
        return (vx * k, vy * k, om * self.omega_max_rad_per_s), True

    def estop(self, buttons: list[bool]) -> bool:
        return self.estop_button < len(buttons) and bool(buttons[self.estop_button])


@dataclass(frozen=True)
class MouseLaw:
    """Target handle -> bounded EE velocity.

    With e the handle's offset from the desired EE position [m] and dtheta its rotation [rad]:

        v     = v_max     * tanh(|e| / e_sat)        * e / |e|
        omega = omega_max * tanh(dtheta / theta_sat)

    Linear near the target (gain v_max / e_sat [1/s]), never faster than v_max, smooth
    everywhere (v -> 0 as e -> 0, no division by zero). The EE follows the handle like a first
    order lag of time constant e_sat / v_max and stops at it. Releasing the handle snaps it to
    the desired EE, so the command falls to zero; the controller's filters make that a smooth
    stop.
    """

    v_max_m_per_s: float = 0.10
    e_sat_m: float = 0.05
    omega_max_rad_per_s: float = 0.5
    theta_sat_rad: float = 0.3

    def __post_init__(self) -> None:
        _positive("v_max_m_per_s", self.v_max_m_per_s, 1.0)
        _positive("e_sat_m", self.e_sat_m, 1.0)
        _positive("omega_max_rad_per_s", self.omega_max_rad_per_s, 6.0)
        _positive("theta_sat_rad", self.theta_sat_rad, 3.2)

    def velocity(self, offset: tuple[float, float], dtheta: float = 0.0) -> tuple[float, float, float]:
        ex, ey = offset
        if not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(dtheta)):
            return (0.0, 0.0, 0.0)
        e = math.hypot(ex, ey)
        # tanh(e/s)/e -> 1/s as e -> 0: use the series below 1e-9 m
        k = self.v_max_m_per_s * (math.tanh(e / self.e_sat_m) / e if e > 1e-9 else 1.0 / self.e_sat_m)
        om = self.omega_max_rad_per_s * math.tanh(dtheta / self.theta_sat_rad)
        return (k * ex, k * ey, om)


OPERATOR_TOKEN_MIN_CHARS = 16  # a shorter operator token is refused at start


class TabTokens:
    """Which browser tabs gave the console's operator token.

    ``token`` None: no token is asked for and every tab is trusted (a page served on loopback
    of a console on the plain bus, or one started with ``--trust-loopback``: whoever reaches it
    is on this machine). Otherwise (the secure bus, or a page served beyond loopback) a tab may
    take control, and through it drag the target or the hands, reset the e-stop or change
    parameters, only after :meth:`offer` of the right token; until then it only watches. The
    E-STOP is not gated: every tab's press acts.
    """

    def __init__(self, token: str | None) -> None:
        if token is not None and len(token) < OPERATOR_TOKEN_MIN_CHARS:
            raise InputConfigError("operator token", f"must have at least {OPERATOR_TOKEN_MIN_CHARS} characters")
        self._token = token
        self._trusted: set[int] = set()

    @property
    def required(self) -> bool:
        return self._token is not None

    def offer(self, client: int, text: str) -> bool:
        """The tab typed ``text``: True (and trusted from now on) when it is the token."""
        import hmac

        if self._token is None:
            return True
        if hmac.compare_digest(text.strip().encode(), self._token.encode()):
            self._trusted.add(client)
            return True
        return False

    def trusted(self, client: int | None) -> bool:
        return self._token is None or (client is not None and client in self._trusted)

    def forget(self, client: int) -> None:
        self._trusted.discard(client)


_ROLE_NAMES = {"console": "another console", "drive": "flexteleop drive", "reset": "flexteleop reset"}


def holder_name(sender: str, me: str = "") -> str:
    """``controller_state.authority`` (a sender id, :func:`controller.wire.bus.new_sender_id`:
    ``<role>-<pid>-<6 hex>``) in words for the operator: ``another console (pid 4242, a1b2c3)``,
    ``flexteleop drive (pid 4242, ...)``, ``this console`` for ``me``, ``nobody`` for "". Any
    other id is shown as is, cut to the characters a sender id has (it comes from the bus: on
    the plain bus anybody chooses it, and it lands in the panel's markdown)."""
    if not sender:
        return "nobody"
    if sender == me:
        return "this console"
    role, _, rest = sender.partition("-")
    pid, _, tag = rest.partition("-")
    if role in _ROLE_NAMES and pid.isdigit() and tag.isalnum():
        return f"{_ROLE_NAMES[role]} (pid {pid}, {tag[:12]})"
    clean = "".join(c for c in sender if c.isascii() and (c.isalnum() or c in "-_.:"))[:64]
    return f"sender {clean or '?'}"


class Authority:
    """Which browser client operates this console, and whether the controller agrees.

    One tab at a time: ``take`` by another tab of this console is refused (``"other_tab"``).
    Across consoles the controller's lease decides, and this console never takes it from under
    another holder, now or later:

    - a press while the controller's newest state names another holder is refused
      (``"held"``: the tab is told "<who> operates — ask them to release") and leaves nothing
      pending: when the holder releases, nobody here takes over until a tab presses Take
      control again. (Not a queue: an operator who pressed a minute ago and walked away must
      not find the robot moving under a console nobody watches; and a refusal that says who
      operates is what the operator can act on.)
    - a press while nobody holds the lease is ``"taking"``: the console asks for the lease and
      the tab operates (:meth:`may_operate`) only once a state shows this console (``me``) as
      the holder (:meth:`observe` says ``"granted"``: then, and only then, "You operate").
      A state that names someone else first (two consoles pressed at once, the other won)
      ends the attempt (``"lost"``), as does no grant within :data:`GRANT_S` (``"not_granted"``).
    - while granted, a state that names another holder (this console's lease ran out, e.g.
      the link was down longer than the lease, and someone else took it) ends this console's
      control (``"lost"``): it does not fight for the lease. A state that names nobody (the
      lease ran out and nobody else took it) keeps it: the console's renewals take it back.

    ``holder`` is ``controller_state.authority`` of a fresh state, ``None`` without one (no
    controller, or the link is down). Thread safe: viser's callbacks and the UI loop call it.
    """

    GRANT_S = 2.0  # a take the controller has not granted by then is given up

    def __init__(self, me: str = "") -> None:
        self.me = me  # this console's sender id (what the controller names as the holder)
        self.operator: int | None = None  # the tab that operates here, or is taking control
        self.granted = False  # the controller's state has shown this console holding the lease
        self._since = 0.0
        self._lock = threading.Lock()

    def take(self, client: int, holder: str | None, now: float) -> str:
        """A tab pressed Take control: ``"operating"``, ``"taking"``, ``"other_tab"``,
        ``"held"`` (another holds the lease: nothing pending) or ``"no_controller"``."""
        with self._lock:
            if self.operator is not None and self.operator != client:
                return "other_tab"
            if self.operator == client:
                return "operating" if self.granted else "taking"
            if holder is None:
                return "no_controller"
            if holder and holder != self.me:
                return "held"
            self.operator, self.granted, self._since = client, holder == self.me, now
            return "operating" if self.granted else "taking"

    def observe(self, holder: str | None, now: float) -> tuple[str, int] | None:
        """The newest state's holder, every UI tick: ``("granted" | "lost" | "not_granted",
        tab)`` when this console's control changes, else None."""
        with self._lock:
            op = self.operator
            if op is None:
                return None
            if holder == self.me:
                if not self.granted:
                    self.granted = True
                    return ("granted", op)
                return None
            if holder:  # someone else holds the lease
                self.operator, self.granted = None, False
                return ("lost", op)
            if not self.granted and now - self._since > self.GRANT_S:
                self.operator = None
                return ("not_granted", op)
            return None

    def release(self, client: int) -> bool:
        with self._lock:
            if self.operator == client:
                self.operator, self.granted = None, False
                return True
            return False

    def lost(self, client: int) -> bool:
        """The tab closed: True when it was the operator (its control ends)."""
        return self.release(client)

    def may_operate(self, client: int | None) -> bool:
        """The tab operates: it took control and the controller granted this console the lease."""
        return client is not None and client == self.operator and self.granted
