"""What the operating system can do for a 1 kHz loop, asked for once its warm-up is done.

:func:`realtime_setup` (called by the controller and rig loops right before their first
period) sets, each where the OS allows it and otherwise says why in one line:

- the **timer slack** of this thread to 1 ns (``prctl(PR_SET_TIMERSLACK)``; Linux's default of
  50 us lets every ``sleep`` wake up to 50 us late, measured here: the sleeping clock's median
  lateness 90 us with the default, 40 us with 1 ns);
- **real-time priority** ``SCHED_FIFO`` (``sched_setscheduler``) for this thread, one below for
  the process's other threads (Zenoh's, which carry setpoints and measurements; they block on
  I/O, they do not spin): a browser or a CPU hog at normal priority can then delay the loop and
  its bus only by the kernel's own latency, not by its time slices. Zenoh opens a link's ``rx``
  and ``tx`` threads when a peer connects, after the loop has started: the loops call
  :func:`promote_new_threads` once a second, which gives those the same priority (measured
  before: the controller's ``rx`` threads at normal priority, and with a CPU hog the rig's
  measurements stopped for up to 123 ms: ``rig_lost``). It needs root or ``CAP_SYS_NICE`` (or an
  ``rtprio`` limit); without, the loop runs at normal priority and the line says so. A sleeping
  loop at FIFO priority takes only its step time from the other processes; the kernel's
  real-time throttling (95 % per second by default) bounds even a loop gone wrong;
- **locked memory** ``mlockall(MCL_CURRENT)``: the pages the loop has touched (its arrays, the
  compiled kernels) cannot be paged out (no ``MCL_FUTURE``: later allocations, e.g. of Zenoh,
  never fail for a low ``memlock`` limit);
- the GIL switch interval from 5 ms to 0.2 ms: the one other Python thread that may wake (a
  parameter request on the queryable) can then hold up the loop by at most that;
- ``gc.freeze()``: everything allocated so far (numba, scipy, the model) leaves the garbage
  collector's generations, so a full collection walks only what the loop allocates
  (milliseconds otherwise, an overrun each time).

The priority comes last: the locking and the collection take 30-40 ms of CPU here, and at
SCHED_FIFO they would stall any other real-time loop on that CPU (measured, session 11: the
system benchmark's loaded floor, started beside the running controller, made the controller
wake 33-40 ms late, ~45 overruns of catch-up counted against it).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import sys
import threading

SWITCH_INTERVAL_S = 2e-4  # a thread waiting for the GIL gets it after at most ~0.2 ms
PR_SET_TIMERSLACK = 29
MCL_CURRENT = 1
RT_PRIORITY = 10  # SCHED_FIFO priority: above every normal process, below the kernel's own threads (50)
PROMOTE_EVERY = 1000  # periods between two promote_new_threads calls of a 1 kHz loop


def _libc():
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def set_timer_slack(ns: int = 1) -> str:
    libc = _libc()
    if libc is None or not sys.platform.startswith("linux"):
        return "timer slack: default (not Linux)"
    if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
        return f"timer slack: default ({os.strerror(ctypes.get_errno())})"
    return f"timer slack {ns} ns"


# a child process (a job, a test's subprocess) starts at normal priority, not at the loop's
_FIFO = getattr(os, "SCHED_FIFO", 1) | getattr(os, "SCHED_RESET_ON_FORK", 0)


def _other_threads() -> list[int]:
    """The thread ids of this process except the calling thread's (Linux: /proc/self/task)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []
    me = threading.get_native_id()
    return [t for t in tids if t != me]


_promoted = {"priority": 0}  # the bus threads' FIFO priority while the loop has its own (0: none)


def promote_new_threads() -> int:
    """Every thread of the process still at normal priority (started since
    :func:`set_realtime_priority`) to the bus threads' SCHED_FIFO priority, if the loop got its
    own; returns how many. One ``listdir`` and a syscall per thread (~20 us): once a second."""
    priority = _promoted["priority"]
    if not priority:
        return 0
    reset = getattr(os, "SCHED_RESET_ON_FORK", 0)
    n = 0
    for tid in _other_threads():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            if os.sched_getscheduler(tid) & ~reset == os.SCHED_OTHER:
                os.sched_setscheduler(tid, _FIFO, os.sched_param(priority))
                n += 1
    return n


def set_realtime_priority(priority: int = RT_PRIORITY) -> str:
    """SCHED_FIFO ``priority`` for the calling thread, one below for every other thread of the
    process (the bus's I/O threads that carry its setpoints and measurements: at normal priority
    a CPU hog could starve them, and the loop would lose its rig), one line saying what was set."""
    if not hasattr(os, "sched_setscheduler"):
        return "priority: normal (no sched_setscheduler on this OS)"
    try:
        os.sched_setscheduler(0, _FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return (
            f"priority: normal ({exc.strerror or exc}; SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio limit: "
            "a busy browser can then delay the loop)"
        )
    others = 0
    for tid in _other_threads():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setscheduler(tid, _FIFO, os.sched_param(priority - 1))
            others += 1
    _promoted["priority"] = priority - 1
    return f"SCHED_FIFO priority {priority} ({others} bus threads at {priority - 1}, later ones too)"


def lock_memory() -> str:
    libc = _libc()
    if libc is None or not sys.platform.startswith("linux"):
        return "memory: not locked (not Linux)"
    if libc.mlockall(MCL_CURRENT) != 0:
        return f"memory: not locked ({os.strerror(ctypes.get_errno())})"
    return "memory locked"


def realtime_setup(priority: bool = True, spinning: bool = False, rt_priority: int = RT_PRIORITY) -> str:
    """Settings for a 1 kHz loop (module doc), called once on the loop's thread after its
    warm-up, at SCHED_FIFO ``rt_priority``; returns what was granted, one line for the process's
    start message. A ``spinning``
    loop (the busy clock) stays at normal priority: its ``sched_yield`` hands the core only to
    threads of its own priority, so at FIFO it would starve the Zenoh threads of its process."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    said = [set_timer_slack()]
    realtime = priority and not spinning
    # the setup's own work first, at normal priority: locking ~0.5 GB and a full collection take
    # 30-40 ms of CPU here, which at SCHED_FIFO would stall another loop of this machine on the
    # same CPU (measured: the controller's wake 33-40 ms late when a floor beside it started)
    if realtime:
        said.append(lock_memory())
    gc.collect()
    gc.freeze()
    if priority and spinning:
        said.append("priority: normal (a spinning loop at SCHED_FIFO would starve the bus threads)")
    elif realtime:
        said.insert(1, set_realtime_priority(rt_priority))
    return ", ".join(said)


def realtime_teardown() -> None:
    """Every thread of this process back at normal priority, memory unlocked, the collector's
    generations back: for a loop that ran inside a longer-lived process (a test, a benchmark)."""
    _promoted["priority"] = 0
    if hasattr(os, "sched_setscheduler"):
        for tid in [threading.get_native_id(), *_other_threads()]:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    libc = _libc()
    if libc is not None and sys.platform.startswith("linux"):
        libc.munlockall()
    gc.unfreeze()
