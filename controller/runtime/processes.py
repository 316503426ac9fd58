"""Ending child processes: SIGTERM to each, then SIGKILL for any still alive after the grace."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterable


def stop_all(procs: Iterable[subprocess.Popen], grace_s: float = 5.0) -> None:
    """SIGTERM every live child, wait for all of them together up to ``grace_s`` [s], SIGKILL
    (and reap) the rest: nothing is left running or unreaped."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
