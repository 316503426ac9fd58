"""Recording the bus to MCAP: ``flexteleop record FILE``.

Every valid message on every key of the prefix, one MCAP channel per key, JSON-encoded with its
JSON Schema (from the protocol's types), so Foxglove opens the file. Reading a recording back
(``flexteleop replay``) is offline work: :mod:`controller.offline.replay`.

Crash safety: every ``flush_interval_s`` (0.1 s) the chunk in progress is closed, compressed and
written to the file (``mcap.Writer.flush``), so a recorder killed with ``kill -9`` loses at most
the messages of the last interval; the file then has no footer and is read by a stream walk
(:mod:`controller.offline.recording_file`). The kernel keeps what was written when the process
dies; no fsync: a power cut of the machine may lose more. Measured with a controller and a rig on
the bus (2 kHz of messages, 50 Hz states; three recorders side by side, 20 s, twice): killed, 6-87
ms lost (12 kills); the file 1.09 times as large as with 1 MB chunks (zstd compresses smaller
chunks less well; a 0.05 s interval: 1.23 times), the recorder's CPU the same within 3 % (0.22 of
a core, decoding and JSON).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import BinaryIO

import msgspec

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session

FLUSH_INTERVAL_S = 0.1  # [s]: at most this much of the recording is lost when the recorder is killed


class RecordingWriter:
    """The MCAP file of a recording, written to ``f`` (binary, from its start): one channel per
    key of :data:`controller.wire.protocol.KEYS` under ``prefix``, JSON messages. Not thread-safe:
    the recorder holds a lock around it. ``counts``: messages written per key name."""

    def __init__(self, f: BinaryIO, prefix: str) -> None:
        from mcap.writer import Writer

        self._writer = Writer(f)
        self._writer.start(profile="", library="flexteleop")
        self._channels = {}
        for name, cls in P.KEYS.items():
            schema = self._writer.register_schema(
                cls.__name__, "jsonschema", msgspec.json.encode(msgspec.json.schema(cls))
            )
            self._channels[name] = self._writer.register_channel(P.key(prefix, name), "json", schema)
        self.counts: dict[str, int] = {}
        self._writer.flush()  # the magic and the header in the file: killed from now on, it is still MCAP

    def add(self, name: str, msg: P.Message, log_time_ns: int) -> None:
        """One message of key ``name``, received at ``log_time_ns`` [ns, wall clock]."""
        n = self.counts.get(name, 0)
        self._writer.add_message(self._channels[name], log_time_ns, msgspec.json.encode(msg), log_time_ns, n)
        self.counts[name] = n + 1

    def flush(self) -> None:
        """The messages so far into the file, as one closed chunk (none without messages)."""
        self._writer.flush()

    def finish(self) -> None:
        """The last chunk, the indexes, the summary and the footer: the file is complete."""
        self._writer.finish()


def record(
    path: str | Path,
    opts: BusOptions,
    duration_s: float | None,
    stop: threading.Event | None = None,
    flush_interval_s: float = FLUSH_INTERVAL_S,
) -> dict:
    """Record until ``duration_s`` passes or ``stop`` is set, writing everything received to the
    file every ``flush_interval_s`` [s] (module doc); returns message counts per key."""
    if not flush_interval_s > 0:
        raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
    stop = stop or threading.Event()
    lock = threading.Lock()
    finished = False  # set (under lock) once the footer is written: later samples are not recorded
    with open(path, "wb") as f:
        writer = RecordingWriter(f, opts.prefix)
        session = open_session(opts, "tool")

        def make_cb(name: str):
            expected = P.KEYS[name]

            def cb(sample) -> None:
                try:
                    msg = P.decode(bytes(sample.payload.to_bytes()), expected)
                except P.ProtocolError:
                    return
                with lock:
                    if not finished:
                        writer.add(name, msg, time.time_ns())

            return cb

        subs = [session.declare_subscriber(P.key(opts.prefix, n), make_cb(n)) for n in P.KEYS]
        t_end = time.monotonic() + (duration_s if duration_s is not None else float("inf"))
        try:
            while not stop.is_set() and time.monotonic() < t_end:
                stop.wait(min(flush_interval_s, max(t_end - time.monotonic(), 0.0)))
                with lock:
                    writer.flush()
        finally:
            # the footer first: closing a session whose peers are stopping too (flexteleop up
            # stops them all at once) can take longer than up's grace before SIGKILL
            with lock:
                writer.finish()
                finished = True
            for s in subs:
                s.undeclare()
            session.close()
    return dict(writer.counts)
