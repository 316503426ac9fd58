"""A replay is what happened (issue 27, item 7): a session recorded on the bus -- a controller and
a simulated rig, a recorder, an operator driving from a pose away from the middle, a parameter
changed mid-run -- replays from its recorded start with its recorded parameters and their change
on time, and the replayed EE path matches the live one: RMS <= 1 mm, max <= 3 mm."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from processes import Bus, Operator, controller_and_rig

from controller.wire import protocol as P
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow

CUTOFF = "filters.gamepad_cutoff_hz"


def _set(bus: Bus, values: dict) -> P.ParamsReply:
    req = P.ParamsRequest(**bus.auth(), op="set", values=values)
    replies = list(bus.session.get(P.key(bus.opts.prefix, "controller/params"), payload=P.encode(req), timeout=5.0))
    reply = P.decode(bytes(replies[0].ok.payload.to_bytes()), P.ParamsReply)
    assert reply.ok, reply.errors
    return reply


def test_a_session_away_from_the_middle_with_a_change_mid_run_replays_within_1_mm(tmp_path, rig_cfg):
    from controller.offline.lockstep import run_scenario
    from controller.offline.replay import replay_input
    from controller.runtime.recording import record

    with controller_and_rig() as (port, prefix):
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        try:
            bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # the first start of a session compiles the kernels
            with Operator(bus, (-0.03, 0.0, 0.0)) as op:  # away from the middle, before the recording
                time.sleep(1.0)
                op.velocity = (0.0, 0.0, 0.0)
                time.sleep(1.5)  # at rest there (the input filter's ramp is over)
                path = tmp_path / "session.mcap"
                stop = threading.Event()
                rec = threading.Thread(
                    target=record,
                    args=(path, BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), None, stop),
                )
                rec.start()
                time.sleep(1.3)  # the controller's periodic parameters reach the file
                op.velocity = (0.0, -0.03, 0.0)
                time.sleep(1.2)
                before = _set(bus, {CUTOFF: 3.0}).values  # mid-run, by the operator (the lease holder)
                op.velocity = (0.03, 0.0, 0.0)
                time.sleep(1.0)
                op.velocity = (0.0, 0.0, 0.0)
                time.sleep(1.5)
            stop.set()
            rec.join()
        finally:
            bus.close()
    assert before[CUTOFF] == 3.0
    inp = replay_input(path, rig=rig_cfg)
    assert inp.start_from == "encoders"
    assert np.hypot(inp.scenario.start[0], inp.scenario.start[1]) > 0.02  # not the middle pose
    assert inp.scenario.preset == "table3"
    assert inp.params[0][0] == 0.0 and inp.params[0][1][CUTOFF] != 3.0  # in force at the start
    changes = [(t, d) for t, d in inp.params[1:]]
    assert [d for _, d in changes] == [{CUTOFF: 3.0}] and 1.5 < changes[0][0] < 3.5, changes
    run, result = run_scenario(inp.scenario, rig_cfg, inversion="flexible", params=inp.params)
    cmp = inp.compare(run, rig_cfg)
    print("replay figures:", json.dumps(cmp))
    assert cmp["live_path"] == "encoders" and cmp["live_samples"] > 3000
    assert cmp["live_vs_replay_rms_m"] <= 1e-3, cmp
    assert cmp["live_vs_replay_max_m"] <= 3e-3, cmp
    assert result["estop"] is None
    # the same session from the middle pose with table3 only (the replay before): far off
    run_mid, _ = run_scenario(dataclasses.replace(inp.scenario, start=np.zeros(3)), rig_cfg)
    assert inp.compare(run_mid, rig_cfg)["live_vs_replay_rms_m"] > 0.01
    # the command line reports both figures
    cli = subprocess.run([sys.executable, "-m", "controller.cli", "replay", str(path), "--json"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    out = json.loads(cli.stdout)
    assert out["live_vs_replay_rms_m"] <= 1e-3 and out["live_vs_replay_max_m"] <= 3e-3, out
    assert out["start"]["from"] == "encoders" and out["start"]["parameter_changes"] == 1
