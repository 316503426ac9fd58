"""Operator inputs of the console as pure functions: gamepad mapping, mouse law, authority.

Nothing here talks to a device, a browser or the bus, so every rule is unit-tested as is. The
1.4 Hz smoothing (docs/algorithms.md) lives in the controller (one place): the console sends the
mapped velocity with its source, and the controller filters gamepad input.

Frames and units: velocities are end-effector velocities in the inertial frame of docs/rig.md
(x along the rail, y into the workspace, counter-clockwise positive), [m/s, m/s, rad/s].
"""

from __future__ import annotations

import math
import threading
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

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


# SDL's standard game controller layout (SDL_GameControllerGetStringForAxis/Button: the names of
# SDL's mapping strings), in SDL's enum order: index i of these is SDL_CONTROLLER_AXIS/BUTTON i
AXIS_NAMES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
BUTTON_NAMES = (
    "a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick", "leftshoulder", "rightshoulder",
    "dpup", "dpdown", "dpleft", "dpright",
)  # fmt: skip
# the words the panel uses for them (Xbox labels; PlayStation: A cross, B circle, X square, Y triangle)
_LABELS = {
    "leftx": "left stick x", "lefty": "left stick y", "rightx": "right stick x", "righty": "right stick y",
    "lefttrigger": "LT", "righttrigger": "RT", "a": "A", "b": "B", "x": "X", "y": "Y", "back": "Back",
    "guide": "Guide", "start": "Start", "leftstick": "left stick click", "rightstick": "right stick click",
    "leftshoulder": "LB", "rightshoulder": "RB", "dpup": "d-pad up", "dpdown": "d-pad down",
    "dpleft": "d-pad left", "dpright": "d-pad right",
}  # fmt: skip
# the direction in which an axis reads positive (SDL: right and down; a trigger pressed)
_POSITIVE = {"leftx": ("right", "left"), "lefty": ("down", "up"), "rightx": ("right", "left"),
             "righty": ("down", "up"), "lefttrigger": ("pressed", "released"),
             "righttrigger": ("pressed", "released")}  # fmt: skip
_COMPONENT_WORDS = {"vx": "+x", "vy": "+y", "omega": "counter-clockwise"}


def label(name: str) -> str:
    """An axis or button of the standard layout in the panel's words (``leftshoulder`` -> ``LB``)."""
    return _LABELS.get(name, name)


@dataclass(frozen=True)
class AxisMap:
    axis: str  # one of AXIS_NAMES
    scale: float


@dataclass(frozen=True)
class GamepadReading:
    """One reading of a pad in the standard layout's names: axes in [-1, 1] (triggers 0..1),
    buttons pressed or not. ``controller``: SDL knows the device as a game controller (its
    own mapping gave the names); False: a raw joystick read through ``[raw_joystick]``."""

    name: str
    axes: dict[str, float]
    buttons: dict[str, bool]
    controller: bool = True


def _name(field: str, v: object, names: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in names:
        raise InputConfigError(field, f"must be one of {', '.join(names)}; got {v!r}")
    return v


def _index_table(field: str, d: object, names: tuple[str, ...]) -> dict[str, int]:
    if not isinstance(d, dict):
        raise InputConfigError(field, f"must be a table name = index, got {d!r}")
    out = {}
    for k, v in d.items():
        _name(f"{field}.{k}", k, names)
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < 64:
            raise InputConfigError(f"{field}.{k}", f"must be an index 0..63, got {v!r}")
        out[k] = v
    return out


# a device SDL does not know as a game controller: where the standard layout's inputs usually
# are on Linux (the xpad/xinput order), unless assets/gamepad.toml's [raw_joystick] says otherwise
RAW_AXES = {"leftx": 0, "lefty": 1, "lefttrigger": 2, "rightx": 3, "righty": 4, "righttrigger": 5}
RAW_BUTTONS = {"a": 0, "b": 1, "x": 2, "y": 3, "leftshoulder": 4, "rightshoulder": 5, "back": 6, "start": 7,
               "guide": 8, "leftstick": 9, "rightstick": 10}  # fmt: skip


@dataclass(frozen=True)
class GamepadMapping:
    """Named axes and buttons of SDL's standard layout -> EE velocity (see ``assets/gamepad.toml``).

    Held ``deadman``: the sticks move the EE, full deflection ``v_max_m_per_s`` (the xy
    magnitude clipped, the direction kept) and ``omega_max_rad_per_s``; ``turbo`` held as
    well scales both by ``turbo_scale`` (teleop_twist_joy's ``enable_turbo_button``; here it
    only modifies, the deadman alone enables). Released deadman: zero. ``estop`` latches the
    controller's e-stop (from any state of the console)."""

    axes: dict[str, AxisMap]
    deadzone: float
    deadman: str
    turbo: str
    turbo_scale: float
    estop: str
    v_max_m_per_s: float
    omega_max_rad_per_s: float
    raw_axes: dict[str, int] = field(default_factory=lambda: dict(RAW_AXES))
    raw_buttons: dict[str, int] = field(default_factory=lambda: dict(RAW_BUTTONS))

    KEYS = ("deadzone", "deadman", "turbo", "turbo_scale", "estop", "v_max_m_per_s", "omega_max_rad_per_s",
            "axes", "raw_joystick")  # fmt: skip

    @staticmethod
    def from_dict(d: dict) -> GamepadMapping:
        for k in d:
            if k not in GamepadMapping.KEYS:
                raise InputConfigError(k, f"unknown key (known: {', '.join(sorted(GamepadMapping.KEYS))})")
        axes_d = d.get("axes", {})
        if not isinstance(axes_d, dict) or set(axes_d) != set(COMPONENTS):
            raise InputConfigError("axes", f"needs exactly {COMPONENTS}, got {sorted(axes_d)}")
        axes = {}
        for c in COMPONENTS:
            a = axes_d[c]
            if not isinstance(a, dict):
                raise InputConfigError(f"axes.{c}", f"must be {{ axis = NAME, scale = s }}, got {a!r}")
            name = _name(f"axes.{c}.axis", a.get("axis"), AXIS_NAMES)
            s = a.get("scale", 1.0)
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not 0 < abs(s) <= 1:
                raise InputConfigError(f"axes.{c}.scale", f"must be in [-1, 0) or (0, 1], got {s!r}")
            axes[c] = AxisMap(name, float(s))
        dz = d.get("deadzone", 0.08)
        if isinstance(dz, bool) or not isinstance(dz, (int, float)) or not 0 <= dz < 0.9:
            raise InputConfigError("deadzone", f"must be in [0, 0.9), got {dz!r}")
        buttons = {k: _name(k, d.get(k), BUTTON_NAMES) for k in ("deadman", "turbo", "estop")}
        if len(set(buttons.values())) < 3:
            raise InputConfigError("estop", f"deadman, turbo and estop must be three buttons, got {buttons}")
        v_max = _positive("v_max_m_per_s", d.get("v_max_m_per_s"), 1.0)
        om_max = _positive("omega_max_rad_per_s", d.get("omega_max_rad_per_s"), 6.0)
        k = _positive("turbo_scale", d.get("turbo_scale", 1.0), 3.0)
        if v_max * k > 1.0 or om_max * k > 6.0:
            raise InputConfigError("turbo_scale", f"x{k:g} takes v_max or omega_max beyond 1 m/s, 6 rad/s")
        raw = d.get("raw_joystick", {})
        if not isinstance(raw, dict) or set(raw) - {"axes", "buttons"}:
            raise InputConfigError("raw_joystick", f"has the tables axes and buttons only, got {raw!r}")
        return GamepadMapping(
            axes, float(dz), buttons["deadman"], buttons["turbo"], k, buttons["estop"], v_max, om_max,
            {**RAW_AXES, **_index_table("raw_joystick.axes", raw.get("axes", {}), AXIS_NAMES)},
            {**RAW_BUTTONS, **_index_table("raw_joystick.buttons", raw.get("buttons", {}), BUTTON_NAMES)},
        )  # fmt: skip

    @staticmethod
    def load(path: str | Path | None = None) -> GamepadMapping:
        p = Path(path) if path else ASSETS / "gamepad.toml"
        try:
            with open(p, "rb") as f:
                return GamepadMapping.from_dict(tomllib.load(f))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise InputConfigError(str(p), str(exc)) from exc

    def _axis(self, axes: Mapping[str, float], name: str) -> float:
        v = axes.get(name, 0.0)
        v = v if math.isfinite(v) else 0.0
        v = max(-1.0, min(1.0, v))
        mag = abs(v)
        if mag <= self.deadzone:
            return 0.0
        return math.copysign((mag - self.deadzone) / (1.0 - self.deadzone), v)

    def command(
        self, axes: Mapping[str, float], buttons: Mapping[str, bool]
    ) -> tuple[tuple[float, float, float], bool]:
        """(velocity, deadman) for one reading. A missing axis/button counts as 0/released; a
        non-finite axis as 0. Without the deadman the velocity is zero."""
        deadman = bool(buttons.get(self.deadman, False))
        if not deadman:
            return (0.0, 0.0, 0.0), False
        vx, vy, om = (self._axis(axes, self.axes[c].axis) * self.axes[c].scale for c in COMPONENTS)
        k = self.turbo_scale if buttons.get(self.turbo, False) else 1.0
        # the stick's xy deflection is a direction and a magnitude: clip the magnitude, not each axis
        lin = math.hypot(vx, vy)
        kv = k * self.v_max_m_per_s / max(1.0, lin)
        return (vx * kv, vy * kv, om * k * self.omega_max_rad_per_s), True

    def pressed_estop(self, buttons: Mapping[str, bool]) -> bool:
        return bool(buttons.get(self.estop, False))

    def turbo_words(self) -> str:
        return f"precision x{self.turbo_scale:g}" if self.turbo_scale < 1.0 else f"turbo x{self.turbo_scale:g}"

    def describe(self) -> str:
        """The mapping in one short markdown line for the panel."""
        moves = []
        for c in COMPONENTS:
            a = self.axes[c]
            pos, neg = _POSITIVE[a.axis]
            stick = label(a.axis).removesuffix(" x").removesuffix(" y")
            moves.append(f"{stick} {pos if a.scale > 0 else neg} = {_COMPONENT_WORDS[c]}")
        return (
            f"gamepad: hold **{label(self.deadman)}** (deadman) to move · {' · '.join(moves)} · "
            f"{label(self.turbo)} held: {self.turbo_words()} · **{label(self.estop)}: E-STOP**"
        )


@dataclass(frozen=True)
class PadStep:
    """What one tick of the gamepad gives the console: the command (zero unless the deadman is
    held and armed), whether the deadman counts as held, and an e-stop to send (a press)."""

    velocity: tuple[float, float, float]
    deadman: bool
    estop: bool


class GamepadInput:
    """The gamepad as the operator's input, tick by tick (pure: the device is
    :class:`console.gamepad.Gamepad`, which gives the readings).

    - The e-stop button acts on its press (one e-stop per press), whatever the input source,
      whoever operates: a stop is never the wrong thing.
    - The deadman arms only once it is seen released: after the pad (re)appears and after the
      input is switched to "gamepad", a deadman already held moves nothing until it is let go
      and pressed again (a pad plugged in with LB taped down, or a stick held over from
      before, does not start the robot).
    - No reading (no pad, or the pad was lost): zero, deadman released; the controller ramps
      to rest.
    - :meth:`choose`: "gamepad" without a pad is refused; the input stays "mouse" and the
      panel says so.
    - :meth:`panel`: the notice and a live indicator line (the mapped axes, deadman, turbo) at
      most :data:`INDICATOR_HZ` a second, and only when its text changed.
    """

    INDICATOR_HZ = 5.0

    def __init__(self, mapping: GamepadMapping) -> None:
        self.mapping = mapping
        self.note = ""  # a refused switch, said until a pad appears or the switch succeeds
        self._armed = False
        self._estop_held = False
        self._active = False
        self._live = ""
        self._shown: str | None = None
        self._shown_at = -math.inf

    def choose(self, wanted: str, connected: bool, why: str = "no gamepad found") -> Literal["mouse", "gamepad"]:
        """The input source the console takes when ``wanted`` is asked for."""
        if wanted == "gamepad" and not connected:
            self.note = f"**{why}: staying on mouse**"
            return "mouse"
        if wanted == "gamepad":
            self.note = ""
        return "gamepad" if wanted == "gamepad" else "mouse"

    def step(self, reading: GamepadReading | None, active: bool) -> PadStep:
        """One reading (None: no pad); ``active``: the console's input is the gamepad."""
        if active and not self._active:
            self._armed = False  # switched to the gamepad: the deadman must be let go first
        self._active = active
        if reading is None:
            self._armed = self._estop_held = False
            self._live = ""
            return PadStep((0.0, 0.0, 0.0), False, False)
        self.note = ""
        m = self.mapping
        pressed = m.pressed_estop(reading.buttons)
        estop, self._estop_held = pressed and not self._estop_held, pressed
        v, deadman = m.command(reading.axes, reading.buttons)
        if not deadman:
            self._armed = True
        held = deadman and self._armed
        if not held:
            v = (0.0, 0.0, 0.0)
        self._live = self._indicator(reading, deadman, held, v)
        return PadStep(v, held, estop)

    def _indicator(self, r: GamepadReading, deadman: bool, held: bool, v: tuple[float, float, float]) -> str:
        m = self.mapping
        sticks = " · ".join(
            f"{label(m.axes[c].axis)} {max(-1.0, min(1.0, r.axes.get(m.axes[c].axis, 0.0))):+.2f}" for c in COMPONENTS
        )
        if held:
            dm = f"**{label(m.deadman)} held** → {math.hypot(v[0], v[1]):.3f} m/s, {v[2]:+.2f} rad/s"
        elif deadman:
            dm = f"**{label(m.deadman)} held before: release it, then press again**"
        else:
            dm = f"{label(m.deadman)} released: stopped"
        turbo = f" · {m.turbo_words()}" if r.buttons.get(m.turbo, False) else ""
        estop = f" · **{label(m.estop)} pressed**" if self._estop_held else ""
        return f"{sticks} · {dm}{turbo}{estop}"

    def panel(self, notice: str, now: float) -> str | None:
        """The input notice's markdown when it is due (at most INDICATOR_HZ) and changed, else None."""
        if now - self._shown_at < 1.0 / self.INDICATOR_HZ:
            return None
        text = "  \n".join(t for t in (self.note, notice, self._live) if t)
        if text == self._shown:
            return None
        self._shown, self._shown_at = text, now
        return text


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
