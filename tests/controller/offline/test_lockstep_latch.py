"""The lockstep runner latches on a limit-checker trip exactly as the live controller does.

Issue 12's ordinary-input case: full stick in -y at 0.1 m/s drives slider a to its range in ~2 s
(1 cm of y costs several cm of a). The live supervisor latches when a desired or measured
actuator passes range x (1 - margin); from then on the rig holds the last setpoint that passed,
at zero velocity. The rig itself must never see the out-of-range setpoint (no refusal).
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.offline.lockstep import run_scenario
from controller.offline.scenario import scenario_from_dict
from controller.runtime.supervisor import Limits


@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
def test_a_range_trip_latches_and_holds(rig_cfg, inversion):
    sc = scenario_from_dict(
        {"name": "full-stick-minus-y", "duration_s": 4.0,
         "operator": {"source": "gamepad", "segments": [[0.0, 4.0, 0.0, -0.1, 0.0]]}}
    )  # fmt: skip
    # the paper's pipeline as it is: the feasibility stage would keep slider a inside (below)
    run, m = run_scenario(sc, rig_cfg, inversion=inversion, avoid=False, braking=False, feasibility=False, seed=1)
    est = m["estop"]
    assert est is not None and est["reason"] == "limit", est
    assert m["limit_checker"] is not None and m["limit_checker"]["t_s"] == est["t_s"]
    assert m["rig_refused"] is None  # the rig never got the setpoint beyond its range
    lim = Limits.from_config(rig_cfg)
    k = int(np.searchsorted(run.t, est["t_s"]))
    # up to the trip every desired actuator lies within range x (1 - margin); after it, nothing moves
    assert np.all(np.abs(run.q_a_d[:k]) <= lim.range_array())
    assert np.all(run.q_a_d[k:] == run.q_a_d[k - 1])
    # the trip is the first period beyond: what the inversion asked next (desired) or the encoders
    assert "actuator" in est["detail"]
    # the measured actuators stay inside the full range (the servos stop at the hold point)
    assert np.all(np.abs(run.q_a_meas) < np.array(lim.full_range))
    # with the feasibility stage the same stick never trips: ordinary operation does not e-stop
    _, shaped = run_scenario(sc, rig_cfg, inversion=inversion, avoid=False, braking=False, seed=1)
    assert shaped["estop"] is None and shaped["status"].get("position_limited", 0.0) > 0.0, shaped["status"]


def test_a_run_without_a_trip_reports_none(rig_cfg):
    sc = scenario_from_dict(
        {"name": "small", "duration_s": 1.0,
         "operator": {"source": "gamepad", "segments": [[0.0, 0.5, 0.02, 0.0, 0.0]]}}
    )  # fmt: skip
    _, m = run_scenario(sc, rig_cfg, seed=1)
    assert m["estop"] is None and m["limit_checker"] is None and m["rig_refused"] is None
