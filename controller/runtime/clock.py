"""A fixed-period wall clock for the 1 kHz loops, and step-time statistics.

:class:`PeriodicClock` waits for each deadline in one of two ways:

- ``sleep`` (the default): it sleeps until ``SPIN_NS`` (50 us) before the deadline and spins
  the rest. With the timer slack at 1 ns (:func:`controller.runtime.scheduling.realtime_setup`)
  a bare loop costs ~5 % of a core here and wakes 5 us late (median; p99 35 us). On this VM a
  sleeping core is given back to the host, so now and then (~2 a second) a wake-up comes more
  than a period late: that is the floor the benchmarks measure in the same run.
- ``busy``: it never sleeps, it spins until the deadline: ~10x fewer late wake-ups, but a whole
  core at 100 %. Only for a machine that can give the loop a core of its own (``--clock busy``).

The spin calls ``sched_yield`` on each turn, which hands the core to any runnable thread (the
Zenoh threads that carry the setpoint out) and costs ~1 us when there is none.

**Time stays true under overruns.** A step that ends after its deadline is an overrun; the
periods whose deadlines passed are then *caught up*, not skipped: :meth:`PeriodicClock.wait`
returns at once (or, with ``burst_spacing_s``, at that spacing) until the schedule is back on
time, so the loop runs every period of the wall time and commanded motion is not lost. A
backlog longer than ``max_backlog_s`` (a stall, a suspended process) is dropped and counted in
``lost_periods``: the loop then resumes from now instead of racing through seconds. A plant in
the same process steps with each caught-up period; a rig on the bus sees only its newest
setpoint per period, so the controller there catches up at ``burst_spacing_s`` = half a period
(each setpoint at most two periods of motion from the last: within the rig's jump check).
Deadlines use ``perf_counter_ns``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np

from controller.runtime.scheduling import RT_PRIORITY, realtime_setup, realtime_teardown

SPIN_NS = 50_000  # the last 50 us before a deadline are spun, not slept (sleep mode)
MAX_BACKLOG_S = 0.1  # periods behind beyond this are dropped and counted, not caught up

CLOCK_MODES = ("sleep", "busy")


class PeriodicClock:
    """Deadlines every ``period_s`` on the wall clock (module doc). ``overruns``: waits entered
    after their deadline; ``caught_up``: periods run late to catch up; ``lost_periods``:
    periods dropped beyond ``max_backlog_s``."""

    def __init__(
        self,
        period_s: float,
        mode: str = "sleep",
        *,
        max_backlog_s: float = MAX_BACKLOG_S,
        burst_spacing_s: float = 0.0,
    ) -> None:
        if mode not in CLOCK_MODES:
            raise ValueError(f"clock mode must be one of {CLOCK_MODES}, got {mode!r}")
        if not 0.0 <= burst_spacing_s < period_s:
            raise ValueError(f"burst_spacing_s must be in [0, period_s), got {burst_spacing_s!r}")
        self.mode = mode
        self._spin_ns = SPIN_NS if mode == "sleep" else None  # None: spin the whole wait
        self.period_ns = int(round(period_s * 1e9))
        self._max_backlog_ns = int(max_backlog_s * 1e9)
        self._burst_ns = int(burst_spacing_s * 1e9)
        self.next_ns = time.perf_counter_ns() + self.period_ns
        self._last_wake = 0
        self.overruns = 0
        self.caught_up = 0
        self.lost_periods = 0

    def wait(self) -> int:
        """Block until the next period is due; returns its lateness [ns] (>= 0)."""
        now = time.perf_counter_ns()
        if now > self.next_ns:  # behind: this period is due already
            self.overruns += 1
            behind = now - self.next_ns
            if behind > self._max_backlog_ns:  # too far behind: drop the excess, keep on time
                lost = (behind - self._max_backlog_ns) // self.period_ns + 1
                self.lost_periods += lost
                self.next_ns += lost * self.period_ns
            self.caught_up += 1
            if self._burst_ns:  # at most one period per spacing; slept, not spun: a spin at
                # real-time priority would keep this process's bus threads off the core
                gap = self._last_wake + self._burst_ns - time.perf_counter_ns()
                if gap > 0:
                    time.sleep(gap * 1e-9)
            wake = time.perf_counter_ns()
        else:
            remaining = self.next_ns - now
            if self._spin_ns is not None and remaining > self._spin_ns:
                time.sleep((remaining - self._spin_ns) * 1e-9)
            deadline, clock, yield_cpu = self.next_ns, time.perf_counter_ns, os.sched_yield
            while clock() < deadline:
                yield_cpu()
            wake = time.perf_counter_ns()
        late = max(wake - self.next_ns, 0)
        self.next_ns += self.period_ns
        self._last_wake = wake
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


def measure_floor(
    seconds: float,
    mode: str = "sleep",
    period_s: float = 1e-3,
    rt_priority: int = RT_PRIORITY,
    on_ready: Callable[[], None] | None = None,
) -> dict[str, float]:
    """What this machine gives a 1 kHz loop that does nothing: :class:`PeriodicClock` in ``mode``
    alone for ``seconds`` (after :func:`realtime_setup`, so with the real-time priority where the
    OS grants it, as the loops get it: ``rt_priority``; ``on_ready`` is called then, right before
    the first period). A loop's period error and overruns can be no better than this floor,
    whatever its step costs."""
    realtime_setup(spinning=mode == "busy", rt_priority=rt_priority)
    try:
        if on_ready is not None:
            on_ready()
        clock = PeriodicClock(period_s, mode)
        hist = LatenessHistogram()
        t_end = time.perf_counter_ns() + int(seconds * 1e9)
        while time.perf_counter_ns() < t_end:
            hist.add(clock.wait() * 1e-3)
    finally:
        realtime_teardown()
    return {
        "floor_period_error_us_p50": hist.percentile(50),
        "floor_period_error_us_p99": hist.percentile(99),
        "floor_period_error_us_max": hist.max_us,
        "floor_overruns": clock.overruns,
        "floor_overruns_per_minute": clock.overruns / seconds * 60.0,
        "floor_seconds": seconds,
    }
