"""Where the processes of one machine run: the controller gets a CPU to itself.

On a machine with two or more CPUs (those this process may use), ``flexteleop up`` and the
runtime benchmark start the controller on the last one and every other process (rig, console,
recorder, the benchmark's observer) on the others. Measured on this 2-vCPU VM with the
controller spinning (session 3), 120 s each: 37-86 overruns a minute unpinned, 3-4.5 pinned.
Unpinned, the scheduler now and then runs another process's thread on the controller's core in
the middle of its step. With the sleeping clock and real-time priority (the defaults since
session 6) the controller preempts normal processes wherever it runs; pinning still keeps its
caches warm. The affinity is set in the child before it starts (``preexec_fn``), so every
thread it makes inherits it. Nothing is pinned on one CPU or where affinity cannot be set.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Placement:
    controller: frozenset[int] | None  # CPUs of the controller process (None: leave it to the OS)
    others: frozenset[int] | None  # CPUs of every other process

    def preexec(self, role: str) -> Callable[[], None] | None:
        """A ``subprocess.Popen(preexec_fn=...)`` that pins a child of ``role`` ("controller" or
        anything else), or None when nothing is pinned."""
        cpus = self.controller if role == "controller" else self.others
        if cpus is None:
            return None
        return lambda: os.sched_setaffinity(0, cpus)


def plan(enabled: bool = True) -> Placement:
    """The controller on the last usable CPU, the rest on the others (see the module doc)."""
    if not enabled or not hasattr(os, "sched_getaffinity"):
        return Placement(None, None)
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return Placement(None, None)
    return Placement(frozenset(cpus[-1:]), frozenset(cpus[:-1]))
