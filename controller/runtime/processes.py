"""Child processes of a launcher (``flexteleop up``): started so that they die with it, ended
with SIGTERM, then SIGKILL for any still alive after the grace."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(then: Callable[[], None] | None = None) -> Callable[[], None] | None:
    """A ``subprocess.Popen(preexec_fn=...)`` that makes the child die (SIGKILL) when this
    process does, even by ``kill -9``, then runs ``then`` (e.g. a CPU placement); ``then`` alone
    where this is not Linux.

    Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG)``) fires when the *thread* that
    forked the child ends, so call ``Popen`` from a thread that lives as long as the launcher
    (its main thread). The parent may die between the fork and the ``prctl``: the child then
    checks that its parent is still the one that forked it, and exits if not. SIGKILL, not
    SIGTERM: nobody is left to send a SIGKILL to a child that hangs in its shutdown, and every
    child survives being killed (the rig holds without setpoints, a recording keeps all but its
    last 0.1 s)."""
    if not sys.platform.startswith("linux"):
        return then
    prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before the fork, not in the child
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent:  # the launcher died before the prctl: nobody would stop us
            os._exit(1)
        if then is not None:
            then()

    return preexec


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
