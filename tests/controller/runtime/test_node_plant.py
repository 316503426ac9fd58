"""The live controller drives any Plant: a scripted one here (no rig process), a real Zenoh bus
for the console side (the test's own session).

The scripted plant follows each setpoint ideally, then falls silent: the controller must latch
``rig_lost`` within its rig timeout and from then on send nothing (a rig that still listens holds
by its own claim timeout), never a non-finite or jumping setpoint.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from processes import Bus, free_port, spawn, stop

from controller.runtime.node import ControllerNode, NodeOptions
from controller.wire import protocol as P
from controller.wire.bus import BusOptions
from rigsim.scripted_plant import ScriptedPlant


def test_node_drives_a_scripted_plant_and_latches_when_it_falls_silent(rig_cfg):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    prefix = f"flexteleop/test{port}"
    silent_after = 1500  # sends: ~1.5 s of ideal servos, then nothing comes back
    plant = ScriptedPlant(silent_after=silent_after)
    node = ControllerNode(
        rig_cfg, BusOptions(prefix=prefix, listen=(endpoint,)), NodeOptions(clock="sleep"), plant=plant
    )
    thread = threading.Thread(target=node.run, kwargs={"duration_s": 30.0}, daemon=True)
    thread.start()
    bus = Bus(endpoint, prefix)
    try:
        bus.wait_for(lambda s: s.rig_connected, timeout=60.0)
        bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=5.0))
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:  # 0.6 s of +x at 2 cm/s with the deadman held
            cmd = P.OperatorCommand(**bus.auth(), velocity=(0.02, 0.0, 0.0), deadman=True, source="gamepad")
            bus.send("console/cmd", cmd)
            time.sleep(0.02)
        state = bus.wait_for(lambda s: s.estop, timeout=10.0)
        assert state.estop_reason == "rig_lost", state.estop_reason
        time.sleep(0.1)  # nothing goes out after the latch
    finally:
        node.stop.set()
        thread.join(timeout=10.0)
        bus.close()
    assert plant.closed
    sent = plant.sent
    assert len(sent) > silent_after and np.all(np.isfinite(sent))
    moved = sent[:silent_after, 0]
    assert moved.max() - moved.min() > 1e-3  # the command reached the plant (a moves for +x)
    # the controller's own limits: no step larger than the speed limit allows in one period
    step = np.abs(np.diff(sent[:, :3], axis=0))
    assert np.all(step <= np.array(node.limits.speed_max) * rig_cfg.servo_period_s * 1.0001)
    # the last setpoint goes out within the rig timeout after the last measurement (give or take
    # late periods); after it nothing: the latch came with the timeout
    late = len(sent) - silent_after
    assert 0 <= late <= 4 * node.opt.rig_timeout_s / rig_cfg.servo_period_s, late


@pytest.mark.parametrize(
    ("script", "reason"),
    [
        ({"holding_after": 300}, "rig_holding: scripted"),
        ({"offset": np.array([0.02, 0.0, 0.0])}, "rig_diverged: a 20 mm from its setpoint for 0.1 s (bound 10 mm)"),
    ],
    ids=["holding", "departed"],
)
def test_a_rig_that_holds_or_departs_stops_the_controller_and_status_says_why(rig_cfg, script, reason):
    """No silent divergence: a rig that refuses setpoints and holds, or whose encoders stay 2 cm
    from the setpoint, latches the controller's e-stop; ``flexteleop status`` shows the status
    ``estop`` and the reason (the console shows the state's reason)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    prefix = f"flexteleop/test{port}"
    plant = ScriptedPlant(**script)
    node = ControllerNode(rig_cfg, BusOptions(prefix=prefix, listen=(endpoint,)), NodeOptions(), plant=plant)
    thread = threading.Thread(target=node.run, kwargs={"duration_s": 30.0}, daemon=True)
    thread.start()
    bus = Bus(endpoint, prefix)
    try:
        state = bus.wait_for(lambda s: s.estop, timeout=60.0)
        assert state.estop_reason == reason and state.status == "estop" and state.status_detail == reason
        out = subprocess.run(
            [sys.executable, "-m", "controller.cli", "status", "--prefix", prefix, "--connect", endpoint, "--json"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        summary = json.loads(out.stdout)
        assert summary["estop"] and summary["status"] == "estop" and summary["estop_reason"] == reason
    finally:
        node.stop.set()
        thread.join(timeout=10.0)
        bus.close()


def test_controller_process_with_the_rig_in_process(rig_cfg):
    """``flexteleop controller --plant inprocess``: no rig process; the operator drives, the
    simulated rig's camera reports the motion."""
    port = free_port()
    prefix = f"flexteleop/test{port}"
    proc = spawn("controller", port, prefix, "--plant", "inprocess", "--clock", "sleep")
    bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
    try:
        start = bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # a fresh clone compiles first
        bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=5.0))
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            cmd = P.OperatorCommand(**bus.auth(), velocity=(0.03, 0.0, 0.0), deadman=True, source="gamepad")
            bus.send("console/cmd", cmd)
            time.sleep(0.02)
        state = bus.wait_for(lambda s: s.ee_measured[0] - start.ee_measured[0] > 0.01, timeout=10.0)
        assert not state.estop and state.rig_connected
    finally:
        bus.close()
        stop([proc])


def test_a_short_silence_of_the_rig_is_measured_and_tolerated(rig_cfg):
    """20 periods without a measurement (a stalled rig process) stay below the 50 ms rig
    timeout: no e-stop, and the state reports the silence as the loop saw it
    (``timing.rig_gap_max_us``: what the timeout is sized against, ``flexteleop bench --only
    system --rig-process``)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    prefix = f"flexteleop/test{port}"
    plant = ScriptedPlant(silent_between=(800, 820))
    node = ControllerNode(rig_cfg, BusOptions(prefix=prefix, listen=(endpoint,)), NodeOptions(), plant=plant)
    thread = threading.Thread(target=node.run, kwargs={"duration_s": 30.0}, daemon=True)
    thread.start()
    bus = Bus(endpoint, prefix)
    try:
        bus.wait_for(lambda s: s.rig_connected, timeout=60.0)
        state = bus.wait_for(lambda s: s.timing.rig_gap_max_us > 0 and len(plant.sent) > 1200, timeout=30.0)
    finally:
        node.stop.set()
        thread.join(timeout=10.0)
        bus.close()
    assert not state.estop, state.estop_reason
    # 21 periods between the two measurements at least; below the timeout (the loop's own
    # lateness may add a period or two)
    assert 20e3 <= state.timing.rig_gap_max_us < node.opt.rig_timeout_s * 1e6, state.timing
    assert state.timing.rig_gap_p99_us < 3e3  # every other gap is one period
