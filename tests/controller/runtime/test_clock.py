"""Step-time statistics and the lateness histogram against numpy on known data (no timing)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.runtime.clock import LatenessHistogram, StepStats


def test_step_stats_are_nearest_rank_percentiles_of_the_window():
    rng = np.random.default_rng(1)
    stats = StepStats(size=2048)
    data = rng.exponential(100.0, 5000)
    for v in data:
        stats.add(float(v))
    window = data[-2048:]  # the ring buffer keeps the newest 2048 (in some order)
    p50, p99, mx = stats.summary()
    ranked = np.sort(window)
    # nearest rank: the value at round(q * (n - 1)), i.e. np.percentile(method="nearest")
    assert p50 == np.percentile(window, 50, method="nearest")
    assert p99 == np.percentile(window, 99, method="nearest")
    assert mx == ranked[-1]


def test_step_stats_empty_and_single():
    stats = StepStats(size=8)
    assert stats.summary() == (0.0, 0.0, 0.0)
    stats.add(7.0)
    assert stats.summary() == (7.0, 7.0, 7.0)


def test_lateness_histogram_percentiles_within_one_bin():
    rng = np.random.default_rng(2)
    data = np.concatenate([rng.exponential(20.0, 100_000), rng.uniform(0.0, 3000.0, 500)])
    hist = LatenessHistogram()
    for v in data:
        hist.add(float(v))
    assert hist.n == data.size
    for q in (50, 90, 99, 99.9):
        exact = np.percentile(data, q)
        got = hist.percentile(q)
        # the upper edge of the bin holding the q-th sample: at most one bin above, never below it
        assert exact - 1e-9 <= got <= exact + hist.BIN_US + 1e-9, (q, exact, got)


def test_lateness_histogram_overflow_bin_reports_the_maximum():
    hist = LatenessHistogram()
    for v in [1.0] * 98 + [50_000.0, 70_000.0]:  # beyond the 20 ms of the bins
        hist.add(v)
    assert hist.percentile(50) == pytest.approx(hist.BIN_US)
    assert hist.percentile(100) == 70_000.0
    assert LatenessHistogram().percentile(99) == 0.0


def test_clock_mode_is_checked():
    from controller.runtime.clock import PeriodicClock

    with pytest.raises(ValueError, match="busy"):
        PeriodicClock(1e-3, "nap")
    assert PeriodicClock(1e-3).mode == "sleep"
    with pytest.raises(ValueError, match="burst_spacing_s"):
        PeriodicClock(1e-3, burst_spacing_s=1e-3)


def test_a_late_period_is_caught_up_and_a_stall_is_counted():
    """Time stays true (issue 13): after a step that overran by ~5 periods, the next waits
    return at once until the schedule is back on time; a stall beyond the backlog drops the
    excess and counts it. Lower bounds only: a slow machine can only make the step later."""
    import time

    from controller.runtime.clock import PeriodicClock

    clock = PeriodicClock(1e-3, "sleep", max_backlog_s=0.05)
    clock.wait()
    time.sleep(0.0055)  # a step 5.5 periods long
    for _ in range(5):
        clock.wait()
    assert clock.caught_up >= 5  # the periods whose deadlines passed ran back to back (a skip: 1)
    assert clock.lost_periods == 0
    t0 = time.perf_counter()
    time.sleep(0.2)  # a stall: >= 200 periods, 50 of them within the backlog
    clock.wait()
    stalled_ms = (time.perf_counter() - t0) * 1e3
    # (+ up to the 5.5 periods the clock was still behind when the stall began)
    assert 145 <= clock.lost_periods <= stalled_ms - 50 + 8, (clock.lost_periods, stalled_ms)
    behind_ns = time.perf_counter_ns() - clock.next_ns
    assert behind_ns <= 0.05e9 + 2e6  # what is left to catch up is at most the backlog
