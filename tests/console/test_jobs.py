"""Console jobs: a paper scenario runs as the command line in a child process; the console
shows its progress and its metrics; a failing job reports why; a gamepad-less console says so."""

from __future__ import annotations

import time

import pytest

from console import jobs


def _finish(job: jobs.Job, timeout: float = 300.0) -> list[float]:
    seen = []
    t_end = time.monotonic() + timeout
    while not job.done and time.monotonic() < t_end:
        seen.append(job.progress)
        time.sleep(0.05)
    assert job.done, f"{job.label} did not finish"
    return seen


@pytest.mark.slow
def test_a_scenario_job_reports_progress_and_metrics():
    job = jobs.scenario_job("limit-braking", "flexible").start()
    seen = _finish(job)
    assert job.error == "" and job.progress == 1.0
    assert any(0.0 < p < 1.0 for p in seen), "no intermediate progress was seen"
    assert seen == sorted(seen)  # progress never goes back
    for key in ("max_tracking_error_m", "min_limit_margin", "collisions", "sim_time_s"):
        assert key in job.result


def test_a_failing_job_says_why():
    job = jobs.scenario_job("no-such-scenario", "flexible").start()
    _finish(job, 60.0)
    assert job.result is None and "no-such-scenario" in job.error


def test_without_a_gamepad_the_console_says_so():
    from console.gamepad import Gamepad

    pad = Gamepad()  # SDL with the dummy drivers: no joystick on a test machine
    assert pad.read() is None and not pad.connected
    assert pad.notice == "no gamepad found"
    pad.close()
