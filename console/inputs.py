"""Operator inputs of the console as pure functions: gamepad mapping, mouse law, authority.

Nothing here talks to a device, a browser or the bus, so every rule is unit-tested as is. The
1.4 Hz smoothing of ALGORITHMS.md §1 lives in the controller (one place): the console sends the
mapped velocity with its source, and the controller filters gamepad input.

Frames and units: velocities are end-effector velocities in the inertial frame of RIG.md
(x along the rail, y into the workspace, counter-clockwise positive), [m/s, m/s, rad/s].
"""

from __future__ import annotations

import math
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
    """Which browser tabs gave the console's operator token (a console served beyond loopback).

    ``token`` None: no token is asked for (the page is served on loopback only: whoever reaches
    it is on this machine) and every tab is trusted. Otherwise a tab may take control, e-stop or
    act only after :meth:`offer` of the right token; until then it only watches.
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


class Authority:
    """Which browser client operates this console: one at a time, every other one watches.

    ``take`` succeeds when nobody operates or the caller already does; ``release`` and a lost
    client free it. The console process then holds the controller's lease only while some
    client operates here.
    """

    def __init__(self) -> None:
        self.operator: int | None = None

    def take(self, client: int) -> bool:
        if self.operator is None or self.operator == client:
            self.operator = client
            return True
        return False

    def release(self, client: int) -> bool:
        if self.operator == client:
            self.operator = None
            return True
        return False

    def lost(self, client: int) -> None:
        self.release(client)

    def may_operate(self, client: int | None) -> bool:
        return client is not None and client == self.operator
