"""The CPU plan of flexteleop up: the controller alone on the last CPU, the rest on the others."""

from __future__ import annotations

import os

import pytest

from controller.runtime.placement import Placement, plan


def test_the_controller_gets_the_last_cpu_and_the_others_the_rest():
    usable = os.sched_getaffinity(0)
    place = plan()
    if len(usable) < 2:
        assert place == Placement(None, None)
        return
    assert place.controller == {max(usable)}
    assert place.others == usable - {max(usable)}
    assert place.preexec("controller") is not None and place.preexec("rig") is not None


def test_disabled_or_single_cpu_pins_nothing(monkeypatch):
    assert plan(enabled=False) == Placement(None, None)
    assert plan(enabled=False).preexec("controller") is None
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert plan() == Placement(None, None)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_preexec_pins_the_calling_process():
    import subprocess
    import sys

    place = plan()
    out = subprocess.run(
        [sys.executable, "-c", "import os; print(sorted(os.sched_getaffinity(0)))"],
        preexec_fn=place.preexec("controller"),
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == str(sorted(place.controller))
