"""The lockstep's periods in Python (controller.offline.per_period) against the compiled block:
on RigSim the same run bit for bit, latches included, so that on the exact-beam plant
(``flexteleop scenario --plant exact``) the difference is the plant's."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from controller.offline.lockstep import run_scenario
from controller.offline.scenario import load_scenario, scenario_from_dict

FIELDS = ("y_d", "y_user", "ee_true", "q_a_d", "q_a_meas", "b_pi", "braking", "d_crit", "d_true", "cam_t", "cam_ee")


def _same(a, b) -> None:
    (run_a, m_a), (run_b, m_b) = a, b
    for name in FIELDS:
        assert np.array_equal(getattr(run_a, name), getattr(run_b, name)), name
    for key in ("estop", "limit_checker", "rig_refused", "status", "collisions", "max_tracking_error_m"):
        assert m_a[key] == m_b[key], key


@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
def test_python_periods_on_rigsim_are_the_compiled_block(rig_cfg, inversion):
    """A hand crossing link 3's zone (avoidance, the obstacle stop, the camera's markers)."""
    sc = dataclasses.replace(load_scenario("hand-along-link3"), duration_s=2.5)
    _same(
        run_scenario(sc, rig_cfg, inversion=inversion),
        run_scenario(sc, rig_cfg, inversion=inversion, python_periods=True),
    )


def test_python_periods_latch_as_the_compiled_block(rig_cfg):
    """The paper's pipeline driven into slider a's range: the limit trip and the hold after it."""
    sc = scenario_from_dict(
        {"name": "full-stick-minus-y", "duration_s": 3.0,
         "operator": {"source": "gamepad", "segments": [[0.0, 3.0, 0.0, -0.1, 0.0]]}}
    )  # fmt: skip
    kw = dict(avoid=False, braking=False, feasibility=False, seed=1)
    compiled, python = run_scenario(sc, rig_cfg, **kw), run_scenario(sc, rig_cfg, python_periods=True, **kw)
    assert compiled[1]["estop"] is not None and compiled[1]["estop"]["reason"] == "limit"
    _same(compiled, python)


def test_an_unknown_plant_is_refused(rig_cfg):
    with pytest.raises(ValueError, match="plant must be one of"):
        run_scenario(load_scenario("limit-braking"), rig_cfg, plant="linear")


@pytest.mark.slow
def test_the_cli_runs_a_scenario_on_the_exact_plant(tmp_path):
    """``flexteleop scenario FILE --plant exact``: a short move with a hand nearby; the exact
    beams follow the flexible inversion's setpoints as RigSim does (0.05 m/s for 0.4 s: the two
    plants differ by the second-order terms of a few-mm deflection, micrometres)."""
    pytest.importorskip("exudyn")
    toml = tmp_path / "short.toml"
    toml.write_text(
        'name = "short"\nduration_s = 0.6\npreset = "table3"\nstart = [0.0, 0.0, 0.0]\nrest_s = 0.1\n'
        '[operator]\nsource = "gamepad"\nsegments = [[0.0, 0.4, 0.05, 0.0, 0.0]]\n'
        "[[hands]]\nid = 1\nwaypoints = [[0.0, 1.6, 0.3]]\n"
    )
    runs = {}
    for plant in ("exact", "default"):
        out = subprocess.run(
            [sys.executable, "-m", "controller.cli", "scenario", str(toml), "--plant", plant, "--json"],
            capture_output=True, text=True, timeout=600, check=True,
        ).stdout  # fmt: skip
        runs[plant] = json.loads(out)
    exact, default = runs["exact"], runs["default"]
    assert exact["plant"] == "exact" and default["plant"] == "default"
    assert exact["estop"] is None and exact["rig_refused"] is None and exact["limit_checker"] is None
    assert exact["min_true_clearance_m"] == pytest.approx(default["min_true_clearance_m"], abs=1e-4)
    assert exact["max_tracking_error_m"] < 2e-3
