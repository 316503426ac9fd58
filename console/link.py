"""The console's side of the bus: state in; commands, hands, lease, e-stop, reset and
parameter queries out. Speaks only :mod:`controller.wire.protocol` over :mod:`controller.wire.bus`
(the protocol layer; the console imports nothing that computes control).

A sender thread publishes, at ``cmd_hz``, the operator command (while this console holds
authority) and renews the controller's lease; hands go out at ``hands_hz``. Everything the
UI sets is a value the thread reads, so a slow browser never delays the bus.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Literal

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, new_sender_id, open_session

LEASE_S = 0.5  # lease duration; renewed every command period, so a dead console loses it fast
STALE_VIEW_S = 0.25  # [s] without a fresh state: the view is stale and the commands go out as zero
EVENTS_KEPT = 200  # the controller's events the console keeps for its event log


@dataclass
class Command:
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: P.CommandSource = "mouse"
    deadman: bool = False


class ConsoleLink:
    def __init__(self, bus: BusOptions, *, cmd_hz: float = 100.0, hands_hz: float = 50.0) -> None:
        self.bus = bus
        self.sender = new_sender_id("console")
        # the lease's secret: only the lease message, commands, hands, resets and parameter sets
        # of this console carry it; the controller publishes the sender id, never the token
        self._token = secrets.token_hex(16)
        self.session = open_session(bus, "console")
        self._lock = threading.Lock()
        self.state: P.ControllerState | None = None
        self.state_received = 0.0  # monotonic [s] of the last state
        self.state_times: deque[float] = deque(maxlen=200)
        self.state_count = 0  # valid states received so far
        self.dropped = 0
        self.command = Command()
        self.operating = False  # some client operates here: hold and renew the lease
        self.hands: list[P.Hand] = []
        self._seq: dict[str, int] = {}
        self._pubs = {
            name: self.session.declare_publisher(P.key(bus.prefix, name))
            for name in ("console/cmd", "console/hands", "console/lease", "controller/estop", "controller/reset")
        }
        self._sub = self.session.declare_subscriber(P.key(bus.prefix, "controller/state"), self._on_state)
        self.events: deque[P.ControllerEvent] = deque(maxlen=EVENTS_KEPT)  # the controller's, newest last
        self.events_seen = 0  # events received so far (the panel redraws when it grows)
        self._sub_events = self.session.declare_subscriber(P.key(bus.prefix, "controller/events"), self._on_event)
        self.view_stale = False  # no fresh state for STALE_VIEW_S: commands go out as zero (no deadman)
        self._stop = threading.Event()
        self._cmd_dt, self._hands_dt = 1.0 / cmd_hz, 1.0 / hands_hz
        self._thread = threading.Thread(target=self._run, name="console-link", daemon=True)
        self._thread.start()

    # --- in ---------------------------------------------------------------------------------
    def _decoded(self, sample, kind):
        """The sample's message of type ``kind``, or None (counted in ``dropped``) if malformed."""
        try:
            return P.decode(bytes(sample.payload.to_bytes()), kind)
        except P.ProtocolError:
            self.dropped += 1
            return None

    def _on_state(self, sample) -> None:
        msg = self._decoded(sample, P.ControllerState)
        if msg is None:
            return
        now = time.monotonic()
        with self._lock:
            self.state = msg
            self.state_received = now
            self.state_times.append(now)
            self.state_count += 1

    def _on_event(self, sample) -> None:
        msg = self._decoded(sample, P.ControllerEvent)
        if msg is None:
            return
        with self._lock:
            self.events.append(msg)
            self.events_seen += 1

    def events_snapshot(self) -> tuple[list[P.ControllerEvent], int]:
        """The kept events (oldest first) and how many arrived so far."""
        with self._lock:
            return list(self.events), self.events_seen

    def latest(self) -> tuple[P.ControllerState | None, float]:
        """The newest state and its age [s] (inf before the first)."""
        with self._lock:
            age = time.monotonic() - self.state_received if self.state is not None else float("inf")
            return self.state, age

    def state_rate_hz(self) -> float:
        with self._lock:
            t = list(self.state_times)
        if len(t) < 2 or time.monotonic() - t[-1] > 1.0:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    # --- out --------------------------------------------------------------------------------
    def _header(self, name: str) -> dict:
        seq = self._seq.get(name, 0)
        self._seq[name] = seq + 1
        return {"sender": self.sender, "seq": seq, "stamp_ns": time.monotonic_ns()}

    def _put(self, name: str, msg: P.Message) -> None:
        self._pubs[name].put(P.encode(msg))

    def set_command(self, velocity: tuple[float, float, float], source: P.CommandSource, deadman: bool) -> None:
        with self._lock:
            self.command = Command((float(velocity[0]), float(velocity[1]), float(velocity[2])), source, bool(deadman))

    def set_hands(self, hands: list[tuple[int, tuple[float, float], float]]) -> None:
        """(id, (x, y) [m], radius [m]) of every hand the console shows."""
        with self._lock:
            self.hands = [
                P.Hand(hand_id=i, position=(float(x), float(y)), velocity=(0.0, 0.0), radius=float(r))
                for i, (x, y), r in hands
            ]

    def set_operating(self, on: bool, *, release: bool = True) -> None:
        """Hold and renew the lease (and send the command) while ``on``. Turned off, the
        command is zeroed and a release is sent, unless ``release`` is False (another holds
        the lease: a release of this console would be refused and counted as ``no_authority``)."""
        with self._lock:
            was, self.operating = self.operating, on
            if was and not on:
                self.command = Command()
        if was and not on and release:
            with self._lock:
                self._put(
                    "console/lease",
                    P.Lease(**self._header("console/lease"), action="release", duration_s=0.0, token=self._token),
                )

    def estop(self, reason: str) -> None:
        with self._lock:
            self._put("controller/estop", P.EStop(**self._header("controller/estop"), reason=reason[:512]))

    def reset(self) -> int:
        """Ask the controller to clear its e-stop; the reset's ``seq``, by which the controller's
        answer is found in the state (``reset_verdict``)."""
        with self._lock:
            msg = P.Reset(**self._header("controller/reset"), token=self._token)
            self._put("controller/reset", msg)
            return msg.seq

    def params(
        self,
        op: Literal["get", "set", "check"],
        values: dict | None = None,
        force: bool = False,
        timeout_s: float = 2.0,
    ):
        """One query of the parameter queryable -> :class:`protocol.ParamsReply` (None if no
        controller answered within ``timeout_s``)."""
        with self._lock:
            req = P.ParamsRequest(
                **self._header("controller/params"), op=op, values=values or {}, force=force, token=self._token
            )
        replies = self.session.get(
            P.key(self.bus.prefix, "controller/params"), payload=P.encode(req), timeout=timeout_s
        )
        for r in replies:
            if r.ok is not None:
                try:
                    return P.decode(bytes(r.ok.payload.to_bytes()), P.ParamsReply)
                except P.ProtocolError:
                    return None
        return None

    def _run(self) -> None:
        next_cmd = next_hands = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_cmd:
                next_cmd += self._cmd_dt
                with self._lock:
                    # nobody steers on a frozen picture: without a fresh state the command is zero
                    self.view_stale = self.state is None or now - self.state_received > STALE_VIEW_S
                    if self.operating:
                        c = Command(source=self.command.source) if self.view_stale else self.command
                        lease = P.Lease(
                            **self._header("console/lease"), action="take", duration_s=LEASE_S, token=self._token
                        )
                        self._put("console/lease", lease)
                        cmd = P.OperatorCommand(
                            **self._header("console/cmd"),
                            velocity=c.velocity,
                            source=c.source,
                            deadman=c.deadman,
                            token=self._token,
                        )
                        self._put("console/cmd", cmd)
            if now >= next_hands:
                next_hands += self._hands_dt
                with self._lock:
                    if self.operating:  # hands act only from the lease holder (the controller keeps the last)
                        hands = P.Hands(**self._header("console/hands"), hands=list(self.hands), token=self._token)
                        self._put("console/hands", hands)
            if now - next_cmd > 1.0:  # after a stall, do not burst: start over
                next_cmd = next_hands = now
            time.sleep(max(0.0, min(next_cmd, next_hands) - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        try:
            self.set_operating(False)
            self._sub.undeclare()
            self._sub_events.undeclare()
            for p in self._pubs.values():
                p.undeclare()
            self.session.close()
        except Exception:  # noqa: BLE001 - closing a session whose router is gone
            pass
