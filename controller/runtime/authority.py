"""Who may command the robot, and which safety signals are new: pure logic, no bus, no clock.

**Operator lease.** One sender at a time holds the lease: it takes it with a ``lease`` message
that carries a *token* of its own choosing (a secret of at least :data:`TOKEN_MIN_CHARS`
characters), renews it before ``duration_s`` runs out, and puts the same token in every
command, hands message, reset and parameter set; a lease lapses :data:`MAX_LEASE_S` after the
holder's last renewal at the latest. The controller publishes only the holder's
*sender id* (``controller_state.authority``), never the token, so a process that reads the state
and sends with the holder's id is refused. On the plain bus a process that subscribes to
``console/*`` can still read the token; the secure bus (mTLS with Zenoh access control) is what
keeps those keys between the console and the controller.

**Deduplicated resets.** Reset messages are repeated by their senders (the command line sends
each three times) and must act once: a message acts when its ``seq`` is above the last one seen
*from that sender*; only the lease holder's resets count, so nobody else can use up its
sequence numbers. E-stops are not deduplicated at all: latching is idempotent
(:meth:`controller.runtime.supervisor.Supervisor.accept_estop`). Sender ids carry the process
id and a random part (:func:`controller.wire.bus.new_sender_id`), so a new console, a new
command-line call or a restarted process starts a fresh sequence.
"""

from __future__ import annotations

import hmac
from collections import OrderedDict
from dataclasses import dataclass

TOKEN_MIN_CHARS = 16  # a lease token shorter than this is refused (weak_token)
# A lease lapses at most this long after its holder's last take [s]: a holder that dies (a
# killed console, a lost link) blocks nobody for longer, whatever duration it asked for.
MAX_LEASE_S = 1.0


@dataclass(frozen=True)
class LeaseState:
    """The lease at one instant (immutable: another thread may read it whole)."""

    holder: str = ""  # sender id, "" when nobody holds it
    token: str = ""
    until_ns: int = 0  # monotonic [ns]

    def valid(self, now_ns: int) -> bool:
        return bool(self.holder) and now_ns <= self.until_ns


class OperatorLease:
    """The controller's operator lease (see the module docstring).

    Every method returns ``None`` when the message is accepted, else the drop-counter reason:
    ``no_authority`` (someone else holds the lease, or the message's sender or token is not the
    holder's), ``weak_token`` (a take with a token shorter than :data:`TOKEN_MIN_CHARS`).
    """

    def __init__(self) -> None:
        self.state = LeaseState()

    def take(self, sender: str, token: str, duration_s: float, now_ns: int) -> str | None:
        """Take or renew the lease for ``duration_s`` [s] (at most :data:`MAX_LEASE_S`) from ``now_ns``."""
        if len(token) < TOKEN_MIN_CHARS:
            return "weak_token"
        s = self.state
        if s.valid(now_ns) and not self._is_holder(s, sender, token):
            return "no_authority"
        self.state = LeaseState(sender, token, now_ns + int(min(duration_s, MAX_LEASE_S) * 1e9))
        return None

    def release(self, sender: str, token: str, now_ns: int) -> str | None:
        s = self.state
        if not s.holder:
            return None
        if not self._is_holder(s, sender, token):
            return "no_authority"
        self.state = LeaseState()
        return None

    def authorize(self, sender: str, token: str, now_ns: int) -> str | None:
        """May this message (a command, hands, a reset, a parameter set) act now?"""
        s = self.state
        if not s.valid(now_ns) or not self._is_holder(s, sender, token):
            return "no_authority"
        return None

    def holder(self, now_ns: int) -> str:
        """The holder's sender id, "" when nobody holds a valid lease (what the state publishes)."""
        s = self.state
        return s.holder if s.valid(now_ns) else ""

    @staticmethod
    def _is_holder(s: LeaseState, sender: str, token: str) -> bool:
        return sender == s.holder and hmac.compare_digest(token.encode(), s.token.encode())


class SignalDeduplicator:
    """Per-sender sequence numbers of one signal (the holder's resets): :meth:`is_new` is True for
    the first message of a sender and for every later one with a higher ``seq``.

    At most ``capacity`` senders are remembered (the oldest seen is forgotten first): a flood of
    invented sender ids can only make a forgotten sender's repeat act once more, never make a
    new message be taken for a repeat.
    """

    def __init__(self, capacity: int = 1024) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._last: OrderedDict[str, int] = OrderedDict()

    def is_new(self, sender: str, seq: int) -> bool:
        last = self._last.get(sender)
        if last is not None and seq <= last:
            return False
        self._last[sender] = seq
        self._last.move_to_end(sender)
        while len(self._last) > self.capacity:
            self._last.popitem(last=False)
        return True
