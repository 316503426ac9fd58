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

Never lost silently: a file that cannot be written is refused before anything starts
(:func:`check_writable`: a directory, a missing directory, no permission, a read-only or full
filesystem), and a write that fails while recording (a full disk, a quota, a file size limit)
ends the recording at once: the file keeps what was written (readable like a killed recorder's,
without a footer) and :func:`record` raises :class:`RecordingError`, one line saying why, which
``flexteleop record`` prints and exits 2 with. The recorder's health is on the bus
(``recorder/status``, :class:`controller.wire.protocol.RecorderStatus`): ``recording`` every
``STATUS_INTERVAL_S`` (1 s) with the bytes and messages so far, then ``stopped`` or ``failed``
(with the error) once.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from pathlib import Path
from typing import BinaryIO, Literal

import msgspec

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, new_sender_id, open_session
from rigsim.errors import FlexTeleopError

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


class RecordingError(FlexTeleopError):
    """A recording that cannot be written (the message says which file, why, and what it kept)."""


_WHY = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is used up",
    errno.EFBIG: "the file size limit is reached",
    errno.EROFS: "the filesystem is read-only",
    errno.EACCES: "no permission",
    errno.EPERM: "no permission",
}
MIN_FREE_BYTES = 1 << 20  # [bytes]: a filesystem with less free is refused as full before recording


def _why(exc: OSError) -> str:
    text = exc.strerror or str(exc)
    lead = _WHY.get(exc.errno or 0)
    return f"{lead} ({text})" if lead else text


def check_writable(path: str | Path) -> Path:
    """``path`` as a file a recording can be written to, or :class:`RecordingError` saying why
    not: a directory, a missing or non-directory parent, not a regular file, no permission, a
    read-only filesystem, less than :data:`MIN_FREE_BYTES` free. The check opens the file for
    writing (an existing file is not truncated; a new one is created and removed again)."""
    p = Path(path)
    if str(path) == "":
        raise RecordingError("no file named for the recording")
    if p.is_dir():
        raise RecordingError(f"{p} is a directory: name a file in it, e.g. {p / 'session.mcap'}")
    parent = p.parent
    if not parent.exists():
        raise RecordingError(f"cannot write {p}: its directory {parent} does not exist")
    if not parent.is_dir():
        raise RecordingError(f"cannot write {p}: {parent} is not a directory")
    if p.exists() and not p.is_file():
        raise RecordingError(f"cannot write {p}: it exists and is not a regular file")
    try:
        if p.exists():
            os.close(os.open(p, os.O_WRONLY))
        else:
            os.close(os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            p.unlink()
    except OSError as exc:
        raise RecordingError(f"cannot write {p}: {_why(exc)}") from None
    st = os.statvfs(parent)
    free = (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize
    if free < MIN_FREE_BYTES:
        raise RecordingError(f"cannot write {p}: the disk is full ({free // 1024} kB free in {parent})")
    return p


def record(
    path: str | Path,
    opts: BusOptions,
    duration_s: float | None,
    stop: threading.Event | None = None,
    flush_interval_s: float = FLUSH_INTERVAL_S,
) -> dict:
    """Record until ``duration_s`` [s] passes or ``stop`` is set, writing everything received
    to the file every ``flush_interval_s`` [s] (module doc); returns message counts per key.
    Raises :class:`RecordingError` when the file cannot be written, before recording (nothing
    opened) or while recording (within ``flush_interval_s`` of the failed write; the file keeps
    what was written before it)."""
    if not flush_interval_s > 0:
        raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
    path = check_writable(path)
    stop = stop or threading.Event()
    lock = threading.Lock()
    finished = False  # set (under lock) once the footer is written: later samples are not recorded
    failure: list[OSError] = []  # the first failed write (under lock): nothing is written after it
    try:
        f = open(path, "wb")  # closed below, also after a failed write
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {_why(exc)}") from None
    try:
        try:
            writer = RecordingWriter(f, opts.prefix)
        except OSError as exc:
            raise _failed(path, f, exc, {}) from None
        session = open_session(opts, "tool")
        status = _Status(session, opts.prefix, path)

        def make_cb(name: str):
            expected = P.KEYS[name]

            def cb(sample) -> None:
                try:
                    msg = P.decode(bytes(sample.payload.to_bytes()), expected)
                except P.ProtocolError:
                    return
                with lock:
                    if not finished and not failure:
                        try:
                            writer.add(name, msg, time.time_ns())
                        except OSError as exc:  # a chunk full before its flush: written here
                            failure.append(exc)

            return cb

        subs = [session.declare_subscriber(P.key(opts.prefix, n), make_cb(n)) for n in P.KEYS]
        t_end = time.monotonic() + (duration_s if duration_s is not None else float("inf"))
        try:
            status.put("recording", f, writer.counts)
            while not stop.is_set() and time.monotonic() < t_end:
                stop.wait(min(flush_interval_s, max(t_end - time.monotonic(), 0.0)))
                with lock:
                    if failure:
                        break
                    try:
                        writer.flush()
                    except OSError as exc:
                        failure.append(exc)
                        break
                    counts = dict(writer.counts)
                status.tick(f, counts)
        finally:
            # the footer first: closing a session whose peers are stopping too (flexteleop up
            # stops them all at once) can take longer than up's grace before SIGKILL
            with lock:
                if not failure:
                    try:
                        writer.finish()
                        f.flush()
                    except OSError as exc:
                        failure.append(exc)
                finished = True
            for s in subs:
                s.undeclare()
            error = _failed(path, f, failure[0], writer.counts) if failure else None
            status.put("failed" if error else "stopped", f, writer.counts, str(error or ""))
            status.close(linger_s=0.05)  # the last status leaves before the session closes
            session.close()
        if error is not None:
            raise error
    finally:
        with contextlib.suppress(OSError):  # after a failed write, the buffer cannot be written either
            f.close()
    return dict(writer.counts)


def _failed(path: Path, f: BinaryIO, exc: OSError, counts: dict[str, int]) -> RecordingError:
    """The one-line error of a write that failed: why, and what the file kept."""
    kept = _size(f)
    return RecordingError(
        f"cannot write {path}: {_why(exc)}; recording stopped after {sum(counts.values())} messages, "
        f"the file keeps its first {kept} bytes (readable, without a footer)"
    )


def _size(f: BinaryIO) -> int:
    """The bytes of ``f`` on disk [bytes] (not the writer's position: a failed write is short)."""
    try:
        return os.fstat(f.fileno()).st_size
    except OSError:
        return 0


STATUS_INTERVAL_S = 1.0  # [s]: the recorder's status while it records


class _Status:
    """The recorder's :class:`controller.wire.protocol.RecorderStatus` on ``recorder/status``."""

    def __init__(self, session, prefix: str, path: Path) -> None:
        self._pub = session.declare_publisher(P.key(prefix, "recorder/status"))
        self._sender = new_sender_id("recorder")
        self._file = str(path)[-512:]
        self._seq = 0
        self._last = time.monotonic()

    def put(
        self, state: Literal["recording", "stopped", "failed"], f: BinaryIO, counts: dict[str, int], error: str = ""
    ) -> None:
        msg = P.RecorderStatus(
            sender=self._sender, seq=self._seq, stamp_ns=time.monotonic_ns(), state=state, file=self._file,
            bytes_written=_size(f), messages=sum(counts.values()), error=error[:512],
        )  # fmt: skip
        self._seq += 1
        self._last = time.monotonic()
        self._pub.put(P.encode(msg))

    def tick(self, f: BinaryIO, counts: dict[str, int]) -> None:
        """A ``recording`` status when the last one is :data:`STATUS_INTERVAL_S` old."""
        if time.monotonic() - self._last >= STATUS_INTERVAL_S:
            self.put("recording", f, counts)

    def close(self, linger_s: float) -> None:
        time.sleep(linger_s)
        self._pub.undeclare()
