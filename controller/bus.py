"""Zenoh sessions and key expressions for the flexteleop processes (the transport of the protocol).

Embedded default (``make run``): every process opens a *peer* session on loopback with multicast
scouting off; the controller listens on ``tcp/127.0.0.1:7447`` and the others connect to it, so
no router is needed. ``--connect``/``--listen`` endpoints or a Zenoh JSON5 config file make the
same processes run across machines or through a zenohd router.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from controller import protocol as P

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class BusOptions:
    prefix: str = P.DEFAULT_PREFIX
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    mode: str = "peer"

    @staticmethod
    def add_arguments(p: argparse.ArgumentParser) -> None:
        p.add_argument("--prefix", default=P.DEFAULT_PREFIX, help="key-expression prefix (default %(default)s)")
        p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
        p.add_argument(
            "--connect", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to connect to"
        )
        p.add_argument("--zenoh-config", default=None, metavar="FILE", help="a Zenoh JSON5 configuration file")
        p.add_argument("--mode", choices=("peer", "client"), default="peer", help="Zenoh session mode")

    @staticmethod
    def from_args(args: argparse.Namespace) -> BusOptions:
        return BusOptions(args.prefix, tuple(args.listen), tuple(args.connect), args.zenoh_config, args.mode)


def open_session(opts: BusOptions, *, listener: bool):
    """A Zenoh session: ``listener`` processes (the controller) listen on the default endpoint
    when no endpoint is given; the others connect to it."""
    import zenoh

    conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    if not opts.config_file:
        conf.insert_json5("mode", json.dumps(opts.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        listen = list(opts.listen) or ([DEFAULT_ENDPOINT] if listener else [])
        connect = list(opts.connect) or ([] if listener else [DEFAULT_ENDPOINT])
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(listen))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(conf)


def new_sender_id(role: str) -> str:
    return f"{role}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


@dataclass
class Inbox:
    """The latest valid message per key, plus drop counters by reason (thread-safe)."""

    latest: dict[str, P.Message] = field(default_factory=dict)
    received_ns: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def drop(self, reason: str) -> None:
        with self.lock:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1


def subscribe(
    session,
    opts: BusOptions,
    name: str,
    inbox: Inbox,
    clock: Callable[[], int],
    accept: Callable[[P.Message], str | None] | None = None,
):
    """Subscribe ``name``; valid messages land in ``inbox.latest[name]``. ``accept`` may return a
    drop reason (semantic refusal) instead of None."""
    expected = P.KEYS[name]

    def on_sample(sample) -> None:
        try:
            msg = P.decode(bytes(sample.payload.to_bytes()), expected)
        except P.ProtocolError as exc:
            inbox.drop(exc.reason)
            return
        reason = accept(msg) if accept is not None else None
        if reason is not None:
            inbox.drop(reason)
            return
        with inbox.lock:
            inbox.latest[name] = msg
            inbox.received_ns[name] = clock()

    return session.declare_subscriber(P.key(opts.prefix, name), on_sample)
