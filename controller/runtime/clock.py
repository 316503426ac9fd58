"""A fixed-period wall clock for the 1 kHz loops, and step-time statistics.

:class:`PeriodicClock` waits for each deadline in one of two ways:

- ``busy`` (the controller's default): it never sleeps, it spins until the deadline. On this
  VM (and on laptops with deep idle states) a sleeping core is given back to the host: waking it
  costs ~60-100 us typically and several milliseconds now and then, ~120 times a minute, and
  the first microseconds after it run with cold caches (the controller's step took 2-3x longer
  after a sleep). A bare loop that sleeps overruns ~120 times a minute; the same loop spinning,
  0 times in 20 s (``flexteleop bench --only runtime`` measures both floors). The price is one
  core at 100 %.
- ``sleep``: it sleeps until ``SPIN_NS`` before the deadline and spins the rest, for processes
  whose timing matters less than the core (the simulated rig on a 2-core machine).

The spin calls ``sched_yield`` on each turn, which hands the core to any runnable thread (the
Zenoh threads that carry the setpoint out: a spin that keeps the core starves them, and the
next ``put`` then waits for their locks, measured 270 us instead of 26 us per period) and costs
~1 us when there is none. ``time.sleep(0)``, which yields the GIL instead, costs ~60 us per call
here and made that the typical lateness; the loops have no other Python thread at 1 kHz
(:class:`controller.wire.bus.Inbox`), and the one that may wake (a parameter request) gets the GIL
after the switch interval of :func:`realtime_setup`. A step that ends after its deadline is an
overrun, and the schedule then skips ahead instead of bursting to catch up. Deadlines use
``perf_counter_ns``.
"""

from __future__ import annotations

import gc
import os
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


CLOCK_MODES = ("busy", "sleep")


class PeriodicClock:
    def __init__(self, period_s: float, mode: str = "busy") -> None:
        if mode not in CLOCK_MODES:
            raise ValueError(f"clock mode must be one of {CLOCK_MODES}, got {mode!r}")
        self.mode = mode
        self._spin_ns = SPIN_NS if mode == "sleep" else None  # None: spin the whole wait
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
        if self._spin_ns is not None and remaining > self._spin_ns:
            time.sleep((remaining - self._spin_ns) * 1e-9)
        deadline, clock, yield_cpu = self.next_ns, time.perf_counter_ns, os.sched_yield
        while clock() < deadline:
            yield_cpu()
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
        """(p50, p99, max) [us] over the buffer (nearest-rank, one partial sort: ~10x cheaper than
        ``np.percentile``, which matters on the 1 kHz thread)."""
        if self.n == 0:
            return 0.0, 0.0, 0.0
        data = self.buf[: min(self.n, self.buf.size)]
        last = data.size - 1
        i50, i99 = int(0.5 * last + 0.5), int(0.99 * last + 0.5)
        part = np.partition(data, (i50, i99, last))
        return float(part[i50]), float(part[i99]), float(part[last])


class LatenessHistogram:
    """Period-start lateness since the loop started, in 5 us bins up to 20 ms (one overflow bin):
    percentiles over the whole run at the bins' resolution, for runs of any length."""

    BIN_US = 5.0
    BINS = 4000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)
        self.n = 0
        self.max_us = 0.0

    def add(self, us: float) -> None:
        i = int(us / self.BIN_US)
        self.counts[i if i < self.BINS else self.BINS] += 1
        self.n += 1
        if us > self.max_us:
            self.max_us = us

    def percentile(self, q: float) -> float:
        """Upper edge [us] of the bin holding the q-th percentile (0 < q <= 100); 0 if empty."""
        if self.n == 0:
            return 0.0
        i = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.n))
        return self.max_us if i >= self.BINS else (i + 1) * self.BIN_US


def measure_floor(seconds: float, mode: str = "busy", period_s: float = 1e-3) -> dict[str, float]:
    """What this machine gives a 1 kHz loop that does nothing: :class:`PeriodicClock` in ``mode``
    alone for ``seconds`` (after :func:`realtime_setup`). A loop's period error and overruns can
    be no better than this floor, whatever its step costs."""
    realtime_setup()
    clock = PeriodicClock(period_s, mode)
    hist = LatenessHistogram()
    t_end = time.perf_counter_ns() + int(seconds * 1e9)
    while time.perf_counter_ns() < t_end:
        hist.add(clock.wait() * 1e-3)
    gc.unfreeze()
    return {
        "floor_period_error_us_p50": hist.percentile(50),
        "floor_period_error_us_p99": hist.percentile(99),
        "floor_period_error_us_max": hist.max_us,
        "floor_overruns": clock.overruns,
        "floor_overruns_per_minute": clock.overruns / seconds * 60.0,
        "floor_seconds": seconds,
    }
