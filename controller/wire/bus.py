"""Zenoh sessions and key expressions for the flexteleop processes (the transport of the protocol).

Embedded default (``make run``): every process opens a *peer* session on loopback with multicast
scouting off; the controller listens on ``tcp/127.0.0.1:7447`` and the others connect to it, so
no router is needed. Every process listens on loopback only unless told otherwise (``--listen``
or a config file): a Zenoh peer's own default is to listen on every interface, where any host
could join the bus. ``--connect``/``--listen`` endpoints or a Zenoh JSON5 config file make the
same processes run across machines or through a zenohd router. With a config file, the file is
the base and ``--listen``/``--connect`` replace its endpoint lists; a file that names no listener
gets the loopback listener above (Zenoh's own default would be every interface).

``--secure DIR`` opens the secure bus instead (mutual TLS, access control per role:
:mod:`controller.wire.secure`); it builds the whole configuration, so it refuses a config file.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from controller.wire import protocol as P
from controller.wire.certs import ROLES as BUS_ROLES
from rigsim.errors import ConfigError, FlexTeleopError

if TYPE_CHECKING:
    import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"  # the others' listener: loopback, a free port
# a process started with (or before) the controller dials it again every 0.1 s at first, backing
# off to 1 s; the same after a lost link. Zenoh's own default waits 1 s, then 2 s: measured, a
# controller and a rig started together had their first state after 3.0 s with it, 2.1 s with this
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 1.5}


@dataclass(frozen=True)
class BusOptions:
    prefix: str = P.DEFAULT_PREFIX
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    mode: str = "peer"
    secure: str | None = None  # a certificate directory (controller.wire.certs): the secure bus

    @staticmethod
    def add_arguments(p: argparse.ArgumentParser) -> None:
        p.add_argument("--prefix", default=P.DEFAULT_PREFIX, help="key-expression prefix (default %(default)s)")
        p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
        p.add_argument(
            "--connect", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to connect to"
        )
        p.add_argument(
            "--zenoh-config",
            default=None,
            metavar="FILE",
            help="a Zenoh JSON5 configuration file (--listen/--connect replace its endpoints)",
        )
        p.add_argument("--mode", choices=("peer", "client"), default="peer", help="Zenoh session mode")
        p.add_argument(
            "--secure",
            default=None,
            metavar="DIR",
            help="the secure bus: mutual TLS with the certificates in DIR ('flexteleop certs DIR') and "
            "access control per role (controller/wire/secure.py)",
        )

    @staticmethod
    def from_args(args: argparse.Namespace) -> BusOptions:
        opts = BusOptions(
            args.prefix, tuple(args.listen), tuple(args.connect), args.zenoh_config, args.mode, args.secure
        )
        opts.check()
        return opts

    def check(self) -> None:
        """Refuse a combination that cannot mean what it says (a clear error, nothing opened)."""
        if self.secure and self.config_file:
            raise ConfigError(
                "--secure", "builds the whole Zenoh configuration (TLS, access control); leave out --zenoh-config"
            )
        if self.secure and self.mode != "peer":
            raise ConfigError("--mode", "the secure bus sets the mode itself (the controller is its hub)")


class BusError(FlexTeleopError, ConnectionError):
    """A session that cannot open (no hub to reach, a refused certificate)."""


def session_config(opts: BusOptions, role: str, wait_s: float | None = None):
    """The Zenoh configuration of one process (module doc). The ``controller`` listens on the
    default endpoint when no endpoint is given; the others connect to it and listen on a free
    loopback port."""
    import zenoh

    if role not in BUS_ROLES:
        raise ConfigError("role", f"must be one of {BUS_ROLES}, got {role!r}")
    opts.check()
    if opts.secure:
        from controller.wire.secure import session_config as secure_config

        secure = secure_config(opts.secure, role, opts.prefix, opts.listen, opts.connect, wait_s)
        return zenoh.Config.from_json5(json.dumps(secure))
    listener = role == "controller"
    default_listen = [DEFAULT_ENDPOINT if listener else LOOPBACK_ANY_PORT]
    default_connect = [] if listener else [DEFAULT_ENDPOINT]
    if opts.config_file:
        try:
            conf = zenoh.Config.from_file(opts.config_file)
        except Exception as exc:  # zenoh raises its own ZError for a missing or malformed file
            raise ConfigError("--zenoh-config", f"{opts.config_file}: {exc}") from None
        file_names_no_listener = conf.get_json("listen/endpoints") == zenoh.Config().get_json("listen/endpoints")
        listen = list(opts.listen) or (default_listen if file_names_no_listener else None)
        connect = list(opts.connect) or None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(opts.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        listen = list(opts.listen) or default_listen
        connect = list(opts.connect) or default_connect
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
        if not opts.config_file:  # a file's own retry policy stands
            conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
    return conf


def open_session(opts: BusOptions, role: str, wait_s: float | None = None):
    """A Zenoh session of ``role`` (one of :data:`BUS_ROLES`) with :func:`session_config`. On the
    secure bus a client's session opens once it reaches the controller (up to ``wait_s`` [s],
    None: as long as it takes); :class:`BusError` says when it cannot."""
    import zenoh

    conf = session_config(opts, role, wait_s)
    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh.ZError: its message names the endpoints it tried
        where = ", ".join(opts.connect or opts.listen) or "the default endpoint"
        hint = " (is the controller running, with certificates of the same 'flexteleop certs'?)" if opts.secure else ""
        raise BusError(f"the {role}'s bus session did not open on {where}{hint}: {exc}") from None


def new_sender_id(role: str) -> str:
    return f"{role}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


RING_CAPACITY = 4096  # samples kept per key between two polls (4 s of a 1 kHz key)
POLL_BUDGET = 32  # samples taken per key and period (the rest wait for the next period)


class Inbox:
    """The subscriptions a 1 kHz loop polls: the latest valid message per key, drop counters by
    reason.

    Samples wait in a Zenoh ring channel per key (on the Rust side) until the loop calls
    :meth:`poll`, which decodes them on the loop's own thread. Nothing runs on Zenoh's threads, so
    the receive path never takes the GIL from the loop: with Python callbacks, every rig
    measurement (1 kHz) and every command took the GIL for its decode and handed it back only
    after the interpreter's switch interval, which was most of the controller's step time and of
    its overruns (see bench/README.md). A ring drops its oldest samples when full, which at
    ``POLL_BUDGET`` per period takes a burst of more than ``RING_CAPACITY`` samples between two
    polls. ``dropped`` may be read from other threads under ``lock``.
    """

    def __init__(self) -> None:
        self.latest: dict[str, P.Message] = {}
        self.received_ns: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.lock = threading.Lock()
        self._subs: list[
            tuple[
                str,
                zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
                type[P.Message],
                Callable[[P.Message], str | None] | None,
            ]
        ] = []

    def subscribe(
        self,
        session,
        opts: BusOptions,
        name: str,
        accept: Callable[[P.Message], str | None] | None = None,
        capacity: int = RING_CAPACITY,
    ) -> None:
        """Subscribe ``name`` (a key of :data:`controller.wire.protocol.KEYS`); ``accept`` may return a
        drop reason (a semantic refusal, e.g. no authority) for a well-formed message."""
        import zenoh

        sub = session.declare_subscriber(P.key(opts.prefix, name), zenoh.handlers.RingChannel(capacity))
        self._subs.append((name, sub, P.KEYS[name], accept))

    def poll(self, now_ns: int, budget: int = POLL_BUDGET) -> None:
        """Take up to ``budget`` waiting samples per key: decode, accept, keep the newest valid one
        (received at ``now_ns``), count the others by reason."""
        decode, ProtocolError = P.decode, P.ProtocolError
        for name, sub, expected, accept in self._subs:
            for _ in range(budget):
                sample = sub.try_recv()
                if sample is None:
                    break
                try:
                    msg = decode(sample.payload.to_bytes(), expected)
                except ProtocolError as exc:
                    self.drop(exc.reason)
                    continue
                reason = accept(msg) if accept is not None else None
                if reason is not None:
                    self.drop(reason)
                    continue
                self.latest[name] = msg
                self.received_ns[name] = now_ns

    def drop(self, reason: str) -> None:
        with self.lock:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def close(self) -> None:
        for _, sub, _, _ in self._subs:
            sub.undeclare()
        self._subs.clear()
