"""Real processes on a real Zenoh bus for the tests: a free port, a controller (listening) and a
simulated rig (connecting), stopped with SIGTERM and killed if they hang."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys

from controller.processes import stop_all


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(kind: str, port: int, prefix: str, *extra: str) -> subprocess.Popen:
    """``flexteleop <kind>`` on ``tcp/127.0.0.1:<port>``: the controller listens, others connect."""
    bus = ["--prefix", prefix] + (
        ["--listen", f"tcp/127.0.0.1:{port}"] if kind == "controller" else ["--connect", f"tcp/127.0.0.1:{port}"]
    )
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", kind, *bus, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


stop = stop_all  # the tests end their processes as flexteleop does


@contextlib.contextmanager
def controller_and_rig(*controller_args: str):
    """(port, prefix) of a running controller + simulated rig pair."""
    port = free_port()
    prefix = f"flexteleop/test{port}"
    procs = [spawn("controller", port, prefix, *controller_args), spawn("rigsim", port, prefix)]
    try:
        yield port, prefix
    finally:
        stop(procs)
