"""A rig on the bus as a :class:`rigsim.plant.Plant`: a rig process or a real rig adapter.

:meth:`ZenohPlant.send` publishes an ``actuator_setpoint`` on ``controller/setpoint``;
:meth:`ZenohPlant.receive` returns the newest valid ``rig_measurement`` the loop's
:class:`~controller.wire.bus.Inbox` took in its last poll (malformed ones are dropped and counted
there, by reason, with every other key of the controller). The wire messages and the plant's data
types are converted here and in :func:`measurement_message`, in one place for both directions.
Units SI, actuator order (a, b, gamma).
"""

from __future__ import annotations

import secrets
import time

import numpy as np

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, Inbox
from rigsim.plant import CameraFrame, Measurement, RigStatus, Setpoint

MEASUREMENT_KEY = "rig/measurement"


def measurement_message(
    meas: Measurement, sender: str, seq: int, controller: str = "", foreign_setpoints: int = 0, lost: str = ""
) -> P.RigMeasurement:
    """The wire form of a plant measurement (the rig process publishes it), with the rig's
    claim: its ``controller``, the ``foreign_setpoints`` it dropped and, when it lost its
    controller, the ``lost`` reason (it then holds)."""
    camera = None
    if meas.camera is not None:
        c = meas.camera
        camera = P.CameraSample(
            t_capture_s=float(c.t_capture_s),
            ee_pose=tuple(c.ee_pose.tolist()),
            markers=[P.Marker(hand_id=int(k), position=(float(p[0]), float(p[1]))) for k, p in c.hands.items()],
        )
    return P.RigMeasurement(
        sender=sender,
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        t_s=float(meas.t_s),
        encoders=tuple(meas.encoders.tolist()),
        strains=tuple(meas.strains.tolist()),
        currents=tuple(meas.currents.tolist()),
        camera=camera,
        holding=meas.status.holding or bool(lost),
        reason=(meas.status.reason or lost)[:512],
        controller=controller,
        foreign_setpoints=foreign_setpoints,
    )


def measurement_from_message(msg: P.RigMeasurement) -> Measurement:
    """The plant form of a wire measurement (validated by the protocol's decode: finite, in range)."""
    camera = None
    if msg.camera is not None:
        c = msg.camera
        camera = CameraFrame(c.t_capture_s, np.array(c.ee_pose), {m.hand_id: np.array(m.position) for m in c.markers})
    status = RigStatus(
        ok=not msg.holding,
        holding=msg.holding,
        reason=msg.reason,
        controller=msg.controller,
        foreign_setpoints=msg.foreign_setpoints,
    )
    return Measurement(msg.t_s, np.array(msg.encoders), np.array(msg.strains), np.array(msg.currents), camera, status)


class ZenohPlant:
    """The bus rig (module doc). ``inbox`` is the loop's: it must be polled before :meth:`receive`.

    It listens to one rig: the first sender of measurements, and another one only after that one
    fell silent for ``rig_timeout_s`` (a restarted rig); measurements of any other sender are
    dropped as ``foreign_measurement``. Its setpoints carry a claim token of its own (the rig
    obeys one controller: :mod:`controller.runtime.rig_claim`)."""

    def __init__(
        self, session, bus: BusOptions, inbox: Inbox, sender: str, period_s: float, rig_timeout_s: float = 0.1
    ) -> None:
        self.period_s = period_s
        self._inbox = inbox
        self._sender = sender
        self._token = secrets.token_hex(16)  # the rig's claim: never published but in the setpoints
        self.rig = ""  # the sender id of the rig listened to
        self._rig_ns = 0  # when its last measurement was taken in [ns, monotonic]
        self._switch_ns = int(rig_timeout_s * 1e9)
        inbox.subscribe(session, bus, MEASUREMENT_KEY, self._accept)
        self._pub = session.declare_publisher(P.key(bus.prefix, "controller/setpoint"))
        self._last: object = None
        self._seq = 0

    def _accept(self, msg: P.Message) -> str | None:
        """One rig's measurements only (class doc); runs in the loop's poll."""
        now = time.monotonic_ns()
        if msg.sender != self.rig:
            if self.rig and now - self._rig_ns <= self._switch_ns:
                return "foreign_measurement"
            self.rig = msg.sender  # the first rig, or a new one after the last fell silent
        self._rig_ns = now
        return None

    def receive(self) -> Measurement | None:
        msg = self._inbox.latest.get(MEASUREMENT_KEY)
        if msg is self._last:
            return None
        self._last = msg
        assert isinstance(msg, P.RigMeasurement)
        return measurement_from_message(msg)

    def send(self, setpoint: Setpoint) -> None:
        p, v = setpoint.position, setpoint.velocity
        msg = P.ActuatorSetpoint(
            sender=self._sender,
            seq=self._seq,
            stamp_ns=time.monotonic_ns(),
            position=(float(p[0]), float(p[1]), float(p[2])),
            velocity=(float(v[0]), float(v[1]), float(v[2])),
            token=self._token,
        )
        self._pub.put(P.encode(msg))
        self._seq += 1

    def close(self) -> None:
        self._pub.undeclare()
