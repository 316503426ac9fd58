"""Recording the bus to MCAP: ``flexteleop record FILE``.

Every valid message on every key of the prefix, one MCAP channel per key, JSON-encoded with its
JSON Schema (from the protocol's types), so Foxglove opens the file. Reading a recording back
(``flexteleop replay``) is offline work: :mod:`controller.offline.replay`.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import msgspec

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session


def record(path: str | Path, opts: BusOptions, duration_s: float | None, stop: threading.Event | None = None) -> dict:
    """Record until ``duration_s`` passes or ``stop`` is set; returns message counts per key."""
    from mcap.writer import Writer

    stop = stop or threading.Event()
    counts: dict[str, int] = {}
    lock = threading.Lock()
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="flexteleop")
        channels = {}
        for name, cls in P.KEYS.items():
            schema = writer.register_schema(cls.__name__, "jsonschema", msgspec.json.encode(msgspec.json.schema(cls)))
            channels[name] = writer.register_channel(P.key(opts.prefix, name), "json", schema)
        session = open_session(opts, listener=False)

        def make_cb(name: str):
            expected = P.KEYS[name]

            def cb(sample) -> None:
                try:
                    msg = P.decode(bytes(sample.payload.to_bytes()), expected)
                except P.ProtocolError:
                    return
                now = time.time_ns()
                with lock:
                    writer.add_message(channels[name], now, msgspec.json.encode(msg), now, counts.get(name, 0))
                    counts[name] = counts.get(name, 0) + 1

            return cb

        subs = [session.declare_subscriber(P.key(opts.prefix, n), make_cb(n)) for n in P.KEYS]
        t0 = time.monotonic()
        try:
            while not stop.is_set() and (duration_s is None or time.monotonic() - t0 < duration_s):
                time.sleep(0.05)
        finally:
            for s in subs:
                s.undeclare()
            session.close()
            with lock:
                writer.finish()
    return counts
