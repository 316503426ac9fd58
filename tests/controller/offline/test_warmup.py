"""``flexteleop warmup`` as ``make test`` runs it: a subprocess that leaves every 1 kHz kernel in
numba's cache, so that a new process loads them instead of compiling them."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHECK = """
import numpy as np
from controller.offline.warmup import warm_control, warm_rig
warm_rig(); warm_control()
from controller.control import _pipeline as KP
from controller.offline import _lockstep as LK
from rigsim import rig_period as RP
for d in (KP.step_flexible, KP.step_rigid, LK.block_flexible, LK.block_rigid, RP.rig_step_arena):
    s = d.stats
    print(d.__name__, len(s.cache_hits), len(s.cache_misses))
"""


def test_after_warmup_a_new_process_loads_every_entry_kernel_from_the_cache():
    done = subprocess.run([sys.executable, "-m", "controller.cli", "warmup"], capture_output=True, text=True,
                          timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "warmup: done in" in done.stdout and "(2 processes)" in done.stdout, done.stdout
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()]
    assert len(rows) == 5, out.stdout
    for name, hits, misses in rows:
        assert int(hits) >= 1 and int(misses) == 0, (name, hits, misses)  # loaded, not compiled


def test_an_unknown_part_is_refused():
    from controller.offline.warmup import warm_part

    with pytest.raises(ValueError, match="unknown part 'gui'"):
        warm_part("gui")
