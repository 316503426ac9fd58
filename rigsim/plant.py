"""The one seam between the controller and a rig: :class:`Plant` and the data it exchanges.

Implementations: :class:`rigsim.simulator.RigSim` (in-process, lockstep), a Zenoh client of a
rig process, and scripted plants in tests. Units SI; actuator order is always (a, b, gamma):
sliders [m] from their middle positions, rotary [rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Desired actuator positions q_a,d [m, m, rad] and velocities [m/s, m/s, rad/s]."""

    position: np.ndarray
    velocity: np.ndarray

    @staticmethod
    def hold(position: np.ndarray) -> Setpoint:
        return Setpoint(np.array(position, dtype=float), np.zeros(3))


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One infrared-camera frame: EE pose [x, y, theta] and hand markers, captured at ``t_capture_s``."""

    t_capture_s: float
    ee_pose: np.ndarray  # (3,) [m, m, rad], inertial frame
    hands: dict[int, np.ndarray]  # hand id -> (2,) marker position [m]


@dataclass(frozen=True)
class RigStatus:
    """Health of the rig: ``holding`` after a refused setpoint, with the reason and a counter."""

    ok: bool = True
    holding: bool = False
    reason: str = ""
    rejected_setpoints: int = 0


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the rig reports after each servo period (1 kHz), at rig time ``t_s``."""

    t_s: float
    encoders: np.ndarray  # (4,) a [m], b [m], gamma [rad], alpha [rad]; quantised
    strains: np.ndarray  # (2,) surface strain at the gauges of link 2 and link 3 [-]
    currents: np.ndarray  # (3,) motor currents [A] applied during the last period
    camera: CameraFrame | None  # the newest frame delivered in this period, if any
    status: RigStatus = field(default_factory=RigStatus)


class Plant(Protocol):
    """A rig the controller can drive: the same calls for simulation, bus and scripts."""

    period_s: float

    def reset(self, q_a: np.ndarray | None = None) -> Measurement:
        """Bring the rig to rest at actuator positions ``q_a`` (default: middle pose)."""
        ...

    def step(self, setpoint: Setpoint) -> Measurement:
        """Apply ``setpoint`` for one servo period and return the measurements after it."""
        ...

    def close(self) -> None:
        """Release the rig (stop a process, close a session)."""
        ...
