"""A recording never stops control and is never lost silently (issue 25): a recorder that cannot
write says so (one line on stderr, exit 2, ``failed`` on ``recorder/status``) and keeps what it
wrote readable; ``up`` keeps the controller running and reports the recording as failed; a bad
``--record`` path is refused before anything starts. A full disk is a file size limit
(RLIMIT_FSIZE: the kernel fails the write with EFBIG, as with ENOSPC, wherever the test runs)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import Bus, controller_and_rig, free_port
from up_helpers import Up, alive, kind

from controller.offline.recording_file import open_recording
from controller.wire import protocol as P

pytestmark = pytest.mark.slow

REPORT_S = 1.0  # [s]: a failed write is reported within this


class _Statuses:
    """The recorder statuses on the bus, with their arrival times."""

    def __init__(self, bus: Bus) -> None:
        self.got: list[tuple[float, P.RecorderStatus]] = []
        self._sub = bus.session.declare_subscriber(P.key(bus.opts.prefix, "recorder/status"), self._on)

    def _on(self, sample) -> None:
        self.got.append((time.monotonic(), P.decode(bytes(sample.payload.to_bytes()), P.RecorderStatus)))

    def first(self, state: str, timeout: float) -> tuple[float, P.RecorderStatus]:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            hit = next(((t, s) for t, s in list(self.got) if s.state == state), None)
            if hit is not None:
                return hit
            time.sleep(0.005)
        raise AssertionError(f"no {state!r} recorder status within {timeout} s: {self.got}")

    def close(self) -> None:
        self._sub.undeclare()


def _wait_size(path: Path, at_least: int, timeout: float) -> int:
    t_end = time.monotonic() + timeout
    while (size := path.stat().st_size if path.exists() else 0) < at_least:
        assert time.monotonic() < t_end, f"{path} reached {size} bytes only"
        time.sleep(0.01)
    return size


def _readable_part(path: Path) -> dict[str, int]:
    """Messages per key of a recording cut by a failed write, read with the repo's reader."""
    rec = open_recording(path)
    assert not rec.complete and "has no footer" in rec.warning
    counts: dict[str, int] = {}
    for name, _, _ in rec.messages():
        counts[name] = counts.get(name, 0) + 1
    return counts


def test_the_recorder_on_a_full_disk_stops_says_why_and_keeps_what_it_wrote(tmp_path):
    """``flexteleop record`` with a 64 kB file size limit, beside a controller and a rig at 1 kHz."""
    limit = 64 * 1024  # [bytes]
    path = tmp_path / "full.mcap"

    def full_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    with controller_and_rig() as (port, prefix):
        endpoint = f"tcp/127.0.0.1:{port}"
        bus = Bus(endpoint, prefix)
        statuses = _Statuses(bus)
        recorder = None
        try:
            bus.wait_for(lambda s: s.rig_connected, timeout=120.0)
            recorder = subprocess.Popen(
                [sys.executable, "-m", "controller.cli", "record", str(path),
                 "--prefix", prefix, "--connect", endpoint],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=full_disk,
            )  # fmt: skip
            _wait_size(path, limit, timeout=30.0)
            t_full = time.monotonic()
            t_failed, failed = statuses.first("failed", timeout=5.0)
            out, err = recorder.communicate(timeout=10.0)
            t_exit = time.monotonic()
            print(f"full disk: failed status {1e3 * (t_failed - t_full):.0f} ms, exit {1e3 * (t_exit - t_full):.0f} ms")
            assert t_failed - t_full < REPORT_S
            assert recorder.returncode == 2, err
            assert "Traceback" not in err and err.count("\n") == 1, err
            assert err.startswith(f"flexteleop record: error: cannot write {path}: the file size limit is reached")
            assert "readable, without a footer" in err and out == ""
            assert failed.file == str(path) and failed.bytes_written == limit and "File too large" in failed.error
            assert not bus.latest().estop and bus.wait_for(lambda s: s.rig_connected, timeout=1.0)
        finally:
            statuses.close()
            bus.close()
            if recorder is not None and recorder.poll() is None:
                recorder.kill()
                recorder.wait()
    assert path.stat().st_size == limit
    counts = _readable_part(path)
    assert counts["rig/measurement"] > 100 and counts["controller/state"] > 0, counts


def test_up_keeps_control_running_when_its_recorder_cannot_write_and_reports_it(tmp_path):
    """Under ``up``, the recorder's file size limit is lowered to what it has written (prlimit):
    its next write fails. Reported within 1 s on the bus and on up's stderr; the controller's
    states keep coming, no e-stop; up exits 1 at the end, saying the recording failed."""
    port = free_port()
    prefix = f"flexteleop/uprec{port}"
    path = tmp_path / "up.mcap"
    up = Up(port, prefix, "--no-console", "--record", str(path))
    bus = None
    statuses = None
    try:
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        statuses = _Statuses(bus)
        bus.wait_for(lambda s: s.rig_connected, timeout=120.0)
        kids = up.children(2, timeout=10.0)
        (recorder,) = [p for p in kids if kind(p) == "record"]
        (controller,) = [p for p in kids if kind(p) == "controller"]
        size = _wait_size(path, 20_000, timeout=30.0)  # a few chunks of states
        resource.prlimit(recorder, resource.RLIMIT_FSIZE, (size, size))
        t_full = time.monotonic()
        t_status, failed = statuses.first("failed", timeout=5.0)
        t_line = up.wait_line("flexteleop up: the recorder", timeout=5.0)
        print(f"under up: failed status {1e3 * (t_status - t_full):.0f} ms, up's line {1e3 * (t_line - t_full):.0f} ms")
        assert t_status - t_full < REPORT_S and t_line - t_full < REPORT_S
        assert f"flexteleop up: the recorder (pid {recorder}) exited with code 2: the recording {path} failed; " \
            "the controller keeps running" in up.stderr()  # fmt: skip
        assert "the file size limit is reached" in failed.error
        time.sleep(1.0)
        with bus.lock:
            after = [s for t, s in bus.states if t > t_line]
        assert len(after) > 30 and not any(s.estop for s in after)  # 50 Hz states: control goes on
        assert up.proc.poll() is None and alive(controller) and not alive(recorder)
        up.proc.send_signal(signal.SIGTERM)
        up.proc.wait(timeout=10.0)
        assert up.proc.returncode == 1
        assert f"stopped; the recording {path} failed (above)" in up.stderr()
        assert "Traceback" not in up.stderr()
    finally:
        if statuses is not None:
            statuses.close()
        if bus is not None:
            bus.close()
        up.close()
    counts = _readable_part(path)
    assert counts["controller/state"] > 10, counts


def _unwritable_dir(tmp_path: Path) -> Path:
    """A directory this process may not create files in: read-only to a user, sysfs to root."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir(mode=0o555)
        return d
    if not Path("/sys/kernel").is_dir():
        pytest.skip("no sysfs: no directory that root cannot write")
    return Path("/sys/kernel")


@pytest.mark.parametrize(
    ("where", "says"),
    [
        ("unwritable", "cannot write {path}: "),
        ("missing dir", "cannot write {path}: its directory {parent} does not exist"),
        ("a directory", "{path} is a directory: name a file in it"),
    ],
)
@pytest.mark.parametrize("command", ["up", "record"])
def test_a_bad_recording_path_is_refused_before_anything_starts(tmp_path, where, says, command):
    if where == "unwritable":
        path = _unwritable_dir(tmp_path) / "x.mcap"
    elif where == "missing dir":
        path = tmp_path / "nope" / "x.mcap"
    else:
        path = tmp_path
    port = free_port()
    bus = ["--prefix", f"flexteleop/badrec{port}"]
    if command == "up":
        argv = ["up", "--no-console", "--no-pin", "--record", str(path), "--listen", f"tcp/127.0.0.1:{port}", *bus]
    else:
        argv = ["record", str(path), "--connect", f"tcp/127.0.0.1:{port}", *bus]
    out = subprocess.run([sys.executable, "-m", "controller.cli", *argv], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    err = out.stderr
    prefix = "flexteleop up: error: --record: " if command == "up" else "flexteleop record: error: "
    assert err.startswith(prefix + says.format(path=path, parent=path.parent)), err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    if where == "unwritable":
        assert "no permission" in err or "the filesystem is read-only" in err, err
    if command == "up":
        assert err.rstrip().endswith("; nothing was started") and out.stdout == ""  # not even the start line
    assert not path.is_file()  # the check leaves nothing behind
