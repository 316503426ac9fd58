"""The controller's event log: what an operator should be able to look up afterwards.

Each event is a :class:`controller.wire.protocol.ControllerEvent` on ``controller/events`` (the
console's event log; recordings keep it like every key) and the same line through Python
``logging`` (logger ``flexteleop.events``, on stderr at ``--log-level``).

Most events are *transitions* of the published state, found by :class:`StateEvents` comparing
each state with the one before (pure, at the state rate: the loop pays nothing in its other
periods): an e-stop latched (who, why) or cleared, the lease taken or ended, the rig connected
or lost, an obstacle stop begun or ended, the command slowed at a limit (at most one such event
every :data:`LIMIT_EVERY_S`, as the braking near a range end comes and goes). A reset's verdict
and a parameter change (who, old -> new) are said where they happen (:meth:`EventLog.emit`).
"""

from __future__ import annotations

import logging
import logging.handlers
import queue
import threading
import time
from collections.abc import Callable

from controller.wire import protocol as P

LOG = logging.getLogger("flexteleop.events")
LIMIT_EVERY_S = 2.0  # [s] between two "command slowed at a limit" events
LIMITED = ("position_limited", "velocity_scaled", "avoidance_saturated")
LOG_QUEUE = 1000  # log records waiting for stderr at most (then dropped, counted)


class EventLog:
    """Publishes events (``put``: a Zenoh publisher's put, or None for none) and logs them; safe
    from several threads (the loop, the parameter queryable)."""

    def __init__(self, sender: str, put: Callable[[bytes], object] | None) -> None:
        self.sender = sender
        self._put = put
        self._seq = 0
        self._lock = threading.Lock()

    def attach(self, put: Callable[[bytes], object] | None) -> None:
        """Publish from now on with ``put`` (None: log only)."""
        with self._lock:
            self._put = put

    def emit(self, kind: P.EventKind, text: str) -> P.ControllerEvent:
        with self._lock:
            ev = P.ControllerEvent(
                sender=self.sender,
                seq=self._seq,
                stamp_ns=time.monotonic_ns(),
                kind=kind,
                text=text[:512],
                wall_time_s=time.time(),
            )
            self._seq += 1
            if self._put is not None:
                self._put(P.encode(ev))
        LOG.info("%s: %s", kind, ev.text)
        return ev


def who(sender: str) -> str:
    """A sender id in words: ``console-4242-a1b2c3`` -> ``console (pid 4242)``."""
    kind, _, rest = sender.partition("-")
    pid = rest.split("-")[0]
    return f"{kind} (pid {pid})" if pid.isdigit() else sender


class StateEvents:
    """The transitions between consecutive states (module doc), as (kind, text) pairs."""

    def __init__(self) -> None:
        self._prev: P.ControllerState | None = None
        self._limit_t = -float("inf")

    def observe(self, s: P.ControllerState, now_s: float, estop_by: str = "") -> list[tuple[P.EventKind, str]]:
        """The events of ``s`` against the state before it; ``now_s`` [s] (monotonic) for the
        limit events' spacing; ``estop_by``: the sender label of the e-stop message that latched,
        if one did."""
        p = self._prev
        out: list[tuple[P.EventKind, str]] = []
        self._prev = s
        if p is None:
            return [("controller", f"controller started: {s.mode} inversion, rig {_rig(s.rig_connected)}")]
        if s.estop and not p.estop:
            by = f" by {who(estop_by)}" if estop_by and s.estop_reason.startswith("estop:") else ""
            out.append(("estop", f"E-STOP latched{by}: {s.estop_reason}"))
        elif p.estop and not s.estop:
            out.append(("estop", "e-stop cleared: the robot follows commands again"))
        if s.authority != p.authority:
            if s.authority:
                out.append(("lease", f"{who(s.authority)} operates"))
            else:
                out.append(("lease", f"{who(p.authority)} no longer operates (released, or silent for 1 s)"))
        if s.rig_connected != p.rig_connected:
            out.append(("rig", f"rig {_rig(s.rig_connected)}"))
        stop, was = s.status == "stopped_for_obstacle", p.status == "stopped_for_obstacle"
        if stop and not was:
            out.append(("obstacle_stop", f"stopped for a hand it cannot escape ({s.status_detail})"))
        elif was and not stop:
            out.append(("obstacle_stop", "obstacle stop ended: the hand moved away"))
        if s.status in LIMITED and s.status != p.status and now_s - self._limit_t >= LIMIT_EVERY_S:
            self._limit_t = now_s
            out.append(("limit", f"command slowed ({s.status.replace('_', ' ')}): {s.status_detail}"))
        return out


def _rig(connected: bool) -> str:
    return "connected" if connected else "lost"


class _DroppingQueueHandler(logging.handlers.QueueHandler):
    """Enqueues a record for the writer thread, or drops it (counted) when the queue is full:
    the 1 kHz loop never waits for stderr (a terminal that scrolls slowly, a pipe nobody reads)."""

    dropped = 0

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            self.queue.put_nowait(record)
        except queue.Full:
            type(self).dropped += 1


def configure_logging(level: str) -> logging.handlers.QueueListener:
    """Events (and warnings) on stderr at ``level`` (DEBUG, INFO, WARNING, ERROR), written by a
    thread of their own from a bounded queue (:class:`_DroppingQueueHandler`); the listener
    (already started)."""
    out = logging.StreamHandler()
    out.setFormatter(logging.Formatter("%(asctime)s flexteleop %(levelname)s %(message)s", "%H:%M:%S"))
    q: queue.Queue[logging.LogRecord] = queue.Queue(maxsize=LOG_QUEUE)
    root = logging.getLogger("flexteleop")
    root.handlers[:] = [_DroppingQueueHandler(q)]
    root.setLevel(level.upper())
    root.propagate = False
    listener = logging.handlers.QueueListener(q, out)
    listener.start()
    return listener
