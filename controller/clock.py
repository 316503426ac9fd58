"""A fixed-period wall clock for the 1 kHz loops, and step-time statistics.

:class:`PeriodicClock` sleeps until shortly before each deadline and spins the rest (Linux sleep
overshoots by ~60-100 us), so a period ends within a few microseconds of its deadline (the spin
yields the GIL on every turn, so that the parameter queryable's thread is never held up by it); a step
that ends after its deadline is an overrun, and the schedule then skips ahead instead of
bursting to catch up. Deadlines use ``perf_counter_ns``.
"""

from __future__ import annotations

import gc
import sys
import time

import numpy as np

SPIN_NS = 200_000  # the last 0.2 ms before a deadline is spun, not slept
SWITCH_INTERVAL_S = 2e-4  # a thread waiting for the GIL gets it after at most ~0.2 ms


def realtime_setup() -> None:
    """Process settings for a 1 kHz loop, called once its warm-up is done.

    - the GIL switch interval from 5 ms to 0.2 ms: the one other Python thread (a parameter
      request on the queryable) can then hold up the loop by at most that;
    - ``gc.freeze()``: everything allocated so far (numba, scipy, the model) leaves the garbage
      collector's generations, so that a full collection walks only what the loop allocates
      (milliseconds otherwise, an overrun each time).
    """
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()


class PeriodicClock:
    def __init__(self, period_s: float) -> None:
        self.period_ns = int(round(period_s * 1e9))
        self.next_ns = time.perf_counter_ns() + self.period_ns
        self.overruns = 0

    def wait(self) -> int:
        """Block until the next deadline; returns the lateness [ns] of the wake-up (>= 0)."""
        now = time.perf_counter_ns()
        if now > self.next_ns:
            self.overruns += 1
            missed = (now - self.next_ns) // self.period_ns + 1
            self.next_ns += missed * self.period_ns
        remaining = self.next_ns - time.perf_counter_ns()
        if remaining > SPIN_NS:
            time.sleep((remaining - SPIN_NS) * 1e-9)
        while time.perf_counter_ns() < self.next_ns:
            time.sleep(0)  # spin, but hand the GIL to the bus threads on every turn
        late = time.perf_counter_ns() - self.next_ns
        self.next_ns += self.period_ns
        return late


class StepStats:
    """Ring buffer of recent step durations [us] with percentiles."""

    def __init__(self, size: int = 2048) -> None:
        self.buf = np.zeros(size)
        self.n = 0

    def add(self, us: float) -> None:
        self.buf[self.n % self.buf.size] = us
        self.n += 1

    def summary(self) -> tuple[float, float, float]:
        """(p50, p99, max) [us] over the buffer."""
        if self.n == 0:
            return 0.0, 0.0, 0.0
        data = self.buf[: min(self.n, self.buf.size)]
        p50, p99 = np.percentile(data, (50, 99))
        return float(p50), float(p99), float(data.max())
