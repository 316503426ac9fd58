"""``flexteleop up`` leaves nothing behind and hides nothing (issue 25): ``kill -9`` of up takes
its children with it; a second up on busy ports says which and starts nothing (the console never
moves to another port); the rig process's death is published as ``rig_lost`` (and recorded)
before up stops the others."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from processes import Bus, free_port, wait_for_page
from up_helpers import Up, alive, cmdline, kind

from controller.offline.recording_file import open_recording
from controller.runtime import up as U
from controller.runtime.node import RIG_TIMEOUT_S

pytestmark = pytest.mark.slow

START_S = 120.0  # [s]: a controller's first start compiles nothing once `flexteleop warmup` ran


def _listening(port: int) -> bool:
    return U.port_in_use(socket.SOCK_STREAM, "127.0.0.1", port)


def _running(up: Up, port: int, prefix: str, web: int, n_children: int) -> tuple[Bus, list[int]]:
    """This test's bus session once ``up``'s rig is connected and its page served, and up's
    ``n_children`` child pids (the session is closed again if that does not happen)."""
    bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
    try:
        bus.wait_for(lambda s: s.rig_connected, timeout=START_S)
        wait_for_page(web, 60.0)
        return bus, up.children(n_children, timeout=10.0)
    except BaseException:
        bus.close()
        raise


def test_kill_9_of_up_takes_every_child_with_it_and_frees_the_ports(tmp_path):
    """Controller, rig process, recorder and console under up; ``kill -9`` of up: all four gone
    within 2 s (they die with it: PR_SET_PDEATHSIG), the bus and web ports free again."""
    port, web = free_port(), free_port()
    prefix = f"flexteleop/upkill{port}"
    up = Up(port, prefix, "--rig-process", "--record", str(tmp_path / "r.mcap"), "--port", str(web))
    bus = None
    try:
        bus, kids = _running(up, port, prefix, web, 4)
        assert sorted(kind(p) for p in kids) == ["console", "controller", "record", "rigsim"], [
            cmdline(p) for p in kids
        ]
        bus.close()
        bus = None
        os.kill(up.proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        up.proc.wait()
        while any(alive(p) for p in kids) and time.monotonic() - t_kill < 5.0:
            time.sleep(0.01)
        gone_s = time.monotonic() - t_kill
        # a process shows as dead (a zombie) once its main thread is; its other threads, and the
        # sockets they hold, go a few tens of ms later
        while (_listening(port) or _listening(web)) and time.monotonic() - t_kill < 5.0:
            time.sleep(0.01)
        free_s = time.monotonic() - t_kill
        print(f"kill -9 of up: children gone after {gone_s * 1e3:.0f} ms, their ports free after {free_s * 1e3:.0f} ms")
        assert not [cmdline(p) for p in kids if alive(p)]
        assert not _listening(port) and not _listening(web)  # a new up can start
        assert free_s < 2.0
        assert up.eof.wait(2.0)  # nobody holds up's stderr any more
    finally:
        if bus is not None:
            bus.close()
        up.close()


def test_a_second_up_on_busy_ports_names_them_starts_nothing_and_the_first_keeps_running():
    port, web = free_port(), free_port()
    prefix = f"flexteleop/upbusy{port}"
    first = Up(port, prefix, "--port", str(web))
    bus = None
    try:
        bus, kids = _running(first, port, prefix, web, 2)
        second = subprocess.run(
            [sys.executable, "-m", "controller.cli", "up", "--no-pin", "--prefix", prefix,
             "--listen", f"tcp/127.0.0.1:{port}", "--port", str(web)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        t_after = time.monotonic()
        assert second.returncode == 2, second
        err = second.stderr
        assert err.startswith("flexteleop up: error: ports in use: "), err
        assert f"{port} (tcp/127.0.0.1:{port}: the controller's bus listener" in err
        assert f"{web} (tcp/127.0.0.1:{web}: the console's web page, --port)" in err
        assert "nothing was started" in err and "Traceback" not in err
        assert second.stdout == ""  # not even the start line
        time.sleep(0.3)  # states at 50 Hz
        with bus.lock:
            assert any(t > t_after for t, _ in bus.states)  # the first one's controller still runs
        assert first.proc.poll() is None and all(alive(p) for p in kids)
        wait_for_page(web, 5.0)  # its console too, on its own port
        assert not bus.latest().estop
    finally:
        if bus is not None:
            bus.close()
        first.close()


def test_a_console_whose_port_is_busy_says_so_instead_of_moving_to_another():
    """viser serves on the next free port when its own is taken; the console refuses."""
    with socket.create_server(("127.0.0.1", 0)) as taken:
        web = taken.getsockname()[1]
        out = subprocess.run(
            [sys.executable, "-m", "console", "--port", str(web), "--prefix", "flexteleop/busyweb",
             "--connect", f"tcp/127.0.0.1:{free_port()}", "--no-gamepad", "--duration", "10"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert out.returncode == 2, out
    assert f"flexteleop console: error: the web port {web} on 127.0.0.1 is in use" in out.stderr, out.stderr
    assert "flexteleop console: open" not in out.stdout and "Traceback" not in out.stderr


def test_the_rig_process_killed_under_up_is_published_and_recorded_as_rig_lost_before_up_stops(tmp_path):
    """``kill -9`` of the rig process: the controller's state says ``rig_lost`` while the
    controller and the recorder still run, the recording holds it, and then up stops them and
    exits 1 naming the rig."""
    assert U.RIG_LOST_GRACE_S >= RIG_TIMEOUT_S + 0.2  # the controller's timeout, a state, a flush
    port = free_port()
    prefix = f"flexteleop/uprig{port}"
    path = tmp_path / "rig_lost.mcap"
    up = Up(port, prefix, "--no-console", "--rig-process", "--record", str(path))
    bus = None
    try:
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        bus.wait_for(lambda s: s.rig_connected and not s.estop, timeout=START_S)
        kids = up.children(3, timeout=10.0)
        (rig,) = [p for p in kids if kind(p) == "rigsim"]
        others = [p for p in kids if p != rig]
        time.sleep(0.5)  # a few recorder flushes
        os.kill(rig, signal.SIGKILL)
        t_kill = time.monotonic()
        lost = bus.wait_for(lambda s: s.estop, timeout=3.0)
        t_lost = time.monotonic()
        still = [p for p in others if alive(p)]
        assert lost.estop_reason == "rig_lost", lost.estop_reason
        assert still == others  # nothing stopped yet: controller and recorder both saw it
        print(f"rig_lost published {1e3 * (t_lost - t_kill):.0f} ms after the kill")
        up.proc.wait(timeout=10.0)
        assert up.proc.returncode == 1
        assert f"the simulated rig (pid {rig}) was killed by SIGKILL; stopping the others" in up.stderr()
        assert not any(alive(p) for p in others)
    finally:
        if bus is not None:
            bus.close()
        up.close()
    rec = open_recording(path)
    assert rec.complete, rec.warning  # the recorder was stopped cleanly: the file has its footer
    reasons = [json.loads(d)["estop_reason"] for n, _, d in rec.messages() if n == "controller/state"]
    assert "rig_lost" in reasons and reasons[0] == ""


def test_ports_in_use_are_found_before_anything_starts():
    """The check itself (no process): a listener found busy, its port free once it is closed."""
    s = socket.create_server(("127.0.0.1", 0))
    port = s.getsockname()[1]
    assert U.port_in_use(socket.SOCK_STREAM, "127.0.0.1", port)
    args = argparse.Namespace(listen=[f"tcp/127.0.0.1:{port}#iface=lo"], secure=None, no_console=True, port=0)
    assert U.busy_ports(args) == [f"{port} (tcp/127.0.0.1:{port}#iface=lo: the controller's bus listener, --listen)"]
    s.close()
    assert not U.port_in_use(socket.SOCK_STREAM, "127.0.0.1", port) and U.busy_ports(args) == []
    assert U._tcp_or_udp("unixsock-stream//tmp/z.sock") is None and U._tcp_or_udp("tcp/127.0.0.1:0") is None
