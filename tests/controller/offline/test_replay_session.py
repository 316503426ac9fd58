"""What a replay takes from a recording besides the operator input (issue 27, item 7): the start
pose (the rig's encoders at t = 0), the preset and parameters in force, and every change at its
time; the lockstep runner applies a change between two periods, not before."""

from __future__ import annotations

import numpy as np
import pytest
from replay_writer import Recorder

from controller.offline.lockstep import run_scenario
from controller.offline.replay import replay_input
from controller.wire import protocol as P
from rigsim.errors import ConfigError

CUTOFF = "filters.desired_cutoff_hz"  # acts on every source (the script's too)


def _values(rig_cfg) -> dict:
    from controller.control.avoidance import load_preset
    from controller.control.pipeline import Pipeline
    from controller.control.weights import load_default_weights
    from controller.runtime.params import ParamStore

    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights())
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in ParamStore(pipe, lambda: True).snapshot().items()}


def _params(r: Recorder, t_s: float, values: dict, changed_by: str = "", previous: dict | None = None) -> None:
    msg = P.ParamsValues(sender="controller-x", seq=r.seq("ctl", "pv"), stamp_ns=1, values=values, preset="table2",
                         changed_by=changed_by, previous=previous or {})  # fmt: skip
    r.add("controller/params_values", msg, t_s)


def _session(tmp_path, rig_cfg, *, periodic_first: bool = True) -> Recorder:
    r = Recorder(tmp_path / "s.mcap")
    v = _values(rig_cfg)
    if periodic_first:
        _params(r, -0.5, {**v, "braking.enabled": False})
    for k in range(-30, 300):  # rig measurements at 100 Hz: the robot stands at a = -0.04 m until t = 0
        r.measurement(k * 0.01, a=-0.04 if k <= 0 else -0.03)
    for k in range(150):
        if k % 20 == 0:
            r.lease(k * 0.01)
        r.cmd(k * 0.01, 0.02)
    _params(r, 0.7, {**v, "braking.enabled": False, CUTOFF: 3.0}, "console-aaaa", {CUTOFF: v[CUTOFF]})
    _params(r, 1.2, {**v, "braking.enabled": False, CUTOFF: 3.0})  # periodic: no change
    return r


def test_the_replay_starts_at_the_recorded_pose_with_the_parameters_in_force(tmp_path, rig_cfg):
    inp = replay_input(_session(tmp_path, rig_cfg).close(), rig=rig_cfg)
    assert inp.start_from == "encoders"
    assert np.allclose(inp.scenario.start, [-0.04, 0.0, 0.0])  # the last measurement at or before t = 0
    assert inp.scenario.preset == "table2"  # the controller's, not the default table3
    t0, first = inp.params[0]
    assert t0 == 0.0 and first["braking.enabled"] is False and first[CUTOFF] != 3.0
    assert [(round(t, 3), d) for t, d in inp.params[1:]] == [(0.7, {CUTOFF: 3.0})]
    assert inp.live_source == "encoders" and inp.live.shape == (330, 3)
    assert abs(inp.live[30, 0]) < 1e-6  # the measurement received at t = 0, on the recorder's time base


def test_a_change_recorded_first_gives_the_values_before_it(tmp_path, rig_cfg):
    r = _session(tmp_path, rig_cfg, periodic_first=False)
    r.close()
    inp = replay_input(tmp_path / "s.mcap", rig=rig_cfg)
    assert inp.params[0][1][CUTOFF] == _values(rig_cfg)[CUTOFF]  # its previous value
    assert [d for _, d in inp.params[1:]] == [{CUTOFF: 3.0}]


def test_a_recording_without_them_replays_from_the_middle_with_table3(tmp_path, rig_cfg):
    r = Recorder(tmp_path / "old.mcap")
    r.lease(0.0)
    for k in range(50):
        r.cmd(k * 0.01, 0.02)
    r.close()
    inp = replay_input(tmp_path / "old.mcap", rig=rig_cfg)
    assert inp.start_from == "middle" and np.all(inp.scenario.start == 0.0)
    assert inp.scenario.preset == "table3" and inp.params == ()


def test_a_parameter_change_acts_from_its_time_on(tmp_path, rig_cfg):
    inp = replay_input(_session(tmp_path, rig_cfg).close(), rig=rig_cfg)
    sc = inp.scenario
    changed, _ = run_scenario(sc, rig_cfg, params=inp.params)
    unchanged, _ = run_scenario(sc, rig_cfg, params=inp.params[:1])
    k = int(np.searchsorted(changed.t, 0.7))  # the first period ending after the change
    assert np.array_equal(changed.y_d[:k], unchanged.y_d[:k])
    assert np.max(np.abs(changed.y_d[k + 5 :] - unchanged.y_d[k + 5 :])) > 1e-5
    with pytest.raises(ConfigError, match="compiled path only"):
        run_scenario(sc, rig_cfg, params=inp.params, python_periods=True)
