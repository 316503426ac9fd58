"""Real-time priority for a loop's process (controller.runtime.scheduling), in a child process
of its own (the test runner stays at normal priority): a thread started after the setup -- as
Zenoh starts a link's rx/tx threads when a peer connects -- is promoted to the bus threads'
priority by promote_new_threads, and the teardown puts every thread back."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

CHILD = r"""
import json, os, threading, time
from controller.runtime import scheduling as S

def policy(tid):
    return os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_getparam(tid).sched_priority

said = S.set_realtime_priority()
out = {"said": said, "granted": said.startswith("SCHED_FIFO")}
if out["granted"]:
    started = threading.Event()
    tid = {}
    def later():
        tid["t"] = threading.get_native_id()
        started.set()
        time.sleep(2.0)
    th = threading.Thread(target=later, daemon=True)
    th.start()
    started.wait()
    out["before"] = policy(tid["t"])
    out["promoted"] = S.promote_new_threads()
    out["after"] = policy(tid["t"])
    out["again"] = S.promote_new_threads()
    S.realtime_teardown()
    out["torn_down"] = policy(tid["t"])
    out["promoted_after_teardown"] = S.promote_new_threads()
out["fifo"], out["other"] = os.SCHED_FIFO, os.SCHED_OTHER
print(json.dumps(out))
"""


def test_threads_started_after_the_setup_get_the_bus_priority():
    res = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60, check=True)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if not out["granted"]:
        pytest.skip(f"no real-time priority here: {out['said']}")
    fifo, other = out["fifo"], out["other"]
    assert out["before"] == [other, 0]
    assert out["promoted"] >= 1
    assert out["after"] == [fifo, 9]  # the bus threads' priority, one below the loop's 10
    assert out["again"] == 0  # nothing left to promote
    assert out["torn_down"] == [other, 0]
    assert out["promoted_after_teardown"] == 0  # no loop at real-time priority: nothing promoted


SETUP_CHILD = r"""
import gc, json, os
from controller.runtime import scheduling as S

def policy():
    return os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)

seen = {}
lock, collect = S.lock_memory, gc.collect
def lock_memory():
    seen["lock"] = policy()
    return lock()
def gc_collect(*a):
    seen.setdefault("collect", policy())
    return collect(*a)
S.lock_memory, gc.collect = lock_memory, gc_collect
said = S.realtime_setup()
seen["after"] = policy()
S.realtime_teardown()
print(json.dumps({"said": said, "seen": seen, "fifo": os.SCHED_FIFO, "other": os.SCHED_OTHER}))
"""


def test_the_setup_locks_and_collects_before_it_takes_the_real_time_priority():
    """Locking the memory and a full collection take tens of ms of CPU; at SCHED_FIFO they would
    stall another real-time loop on the same CPU (scheduling module doc): they run first."""
    res = subprocess.run([sys.executable, "-c", SETUP_CHILD], capture_output=True, text=True, timeout=60, check=True)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if "SCHED_FIFO" not in out["said"]:
        pytest.skip(f"no real-time priority here: {out['said']}")
    assert out["seen"] == {"lock": out["other"], "collect": out["other"], "after": out["fifo"]}
