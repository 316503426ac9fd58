"""The one exception hierarchy of flexteleop.

Every error the project raises on purpose derives from :class:`FlexTeleopError`; each
subclass also inherits the matching built-in so callers may catch either.
"""

from __future__ import annotations


class FlexTeleopError(Exception):
    """Base of every deliberate flexteleop error."""


class ConfigError(FlexTeleopError, ValueError):
    """A configuration file or parameter set is missing a key or holds an invalid value.

    ``key`` is the dotted key path (``actuators.a.range_m``), ``reason`` says what is wrong.
    """

    def __init__(self, key: str, reason: str, source: str = "") -> None:
        self.key = key
        self.reason = reason
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {reason}")


class RigError(FlexTeleopError, RuntimeError):
    """The (simulated) rig cannot do what was asked."""


class PhysicsError(RigError):
    """The simulation diverged: non-finite state or constraint drift beyond tolerance."""


class AssemblyError(RigError, ValueError):
    """The loop constraint c(q) = 0 has no solution for the given actuator positions."""


class SetpointRejected(RigError, ValueError):
    """A setpoint was refused (non-finite, out of range, or a jump); the rig holds."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"setpoint rejected ({reason}): {detail}")
