"""The rig obeys one controller, and the controller notices when it does not (issue 15, items 3
and 4): a controller and a simulated rig as real processes on a real Zenoh bus; this test's
session plays the intruder and watches the rig's measurements (the rig connects to it directly,
so the test keeps seeing the rig when the controller dies)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from processes import Bus, free_port, reset_until_clear, spawn, stop

from controller.wire import protocol as P

pytestmark = pytest.mark.slow


class Watch:
    """Every rig measurement and setpoint on the bus, as received."""

    def __init__(self, bus: Bus, prefix: str) -> None:
        self.meas: list[P.RigMeasurement] = []
        self.setpoints: list[P.ActuatorSetpoint] = []
        self.lock = threading.Lock()
        self.subs = [
            bus.session.declare_subscriber(P.key(prefix, "rig/measurement"), self._on_meas),
            bus.session.declare_subscriber(P.key(prefix, "controller/setpoint"), self._on_sp),
        ]

    def _on_meas(self, sample) -> None:
        msg = P.decode(bytes(sample.payload.to_bytes()), P.RigMeasurement)
        with self.lock:
            self.meas.append(msg)

    def _on_sp(self, sample) -> None:
        msg = P.decode(bytes(sample.payload.to_bytes()), P.ActuatorSetpoint)
        with self.lock:
            self.setpoints.append(msg)

    def measurements(self) -> list[P.RigMeasurement]:
        with self.lock:
            return list(self.meas)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


@pytest.fixture()
def rig_system():
    """(bus, watch, procs, port, prefix): a controller listening on ``port``, a rig connected to
    it and to this test's session (which listens on a port of its own). The controller waits
    0.2 s for the rig's measurements (``--rig-timeout``), so that a stall of the rig for 80 ms
    is not ``rig_lost``."""
    port, mine = free_port(), free_port()
    prefix = f"flexteleop/test{port}"
    procs = {"controller": spawn("controller", port, prefix, "--rig-timeout", "0.2")}
    bus = Bus(f"tcp/127.0.0.1:{port}", prefix, listen=f"tcp/127.0.0.1:{mine}")
    procs["rig"] = spawn("rigsim", port, prefix, "--connect", f"tcp/127.0.0.1:{mine}")
    watch = Watch(bus, prefix)
    try:
        bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # the first start compiles the kernels
        yield bus, watch, procs, port, prefix
    finally:
        watch.close()
        bus.close()
        stop(procs.values())


def _drive(bus: Bus, seconds: float, vx: float) -> None:
    t_end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < t_end:
        if k % 20 == 0:
            bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        cmd = P.OperatorCommand(**bus.auth(), velocity=(vx, 0.0, 0.0), source="gamepad", deadman=True)
        bus.send("console/cmd", cmd)
        k += 1
        time.sleep(0.01)


def _refused(meas: list[P.RigMeasurement]) -> list[str]:
    return sorted({m.reason for m in meas if m.holding and not m.reason.startswith("controller_lost")})


def _listening(pid: int) -> list[str]:
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    return [line.split()[3] for line in out.splitlines() if f"pid={pid}," in line]


def test_every_process_listens_on_loopback_only(rig_system, tmp_path):
    """The controller, the rig and a recorder (every bus process opens its session the same way:
    controller.wire.bus.open_session): no listener beyond 127.0.0.1."""
    _, _, procs, port, prefix = rig_system
    procs["recorder"] = spawn("record", port, prefix, str(tmp_path / "r.mcap"))
    # every process opens its session when it has imported what it needs: seconds on a loaded
    # 2-core machine (a fixed 2 s failed once with the suite's own compiles on the other core)
    deadline = time.monotonic() + 30.0
    addrs = {name: _listening(p.pid) for name, p in procs.items()}
    while not all(addrs.values()) and time.monotonic() < deadline:
        time.sleep(0.2)
        addrs = {name: _listening(p.pid) for name, p in procs.items()}
    for name, got in addrs.items():
        assert got, f"{name} listens nowhere within 30 s"
        assert all(a.startswith("127.0.0.1:") for a in got), (name, got)


def test_foreign_setpoints_are_dropped_counted_and_stop_the_controller(rig_system):
    """A session on the bus publishes setpoints that would move slider a by 20 mm: the rig
    ignores them (its encoders stay), counts them in its measurements, and the controller, seeing
    the count rise, latches its e-stop with that reason."""
    bus, watch, _, _, prefix = rig_system
    time.sleep(0.3)
    a0 = watch.measurements()[-1].encoders[0]
    pub = bus.session.declare_publisher(P.key(prefix, "controller/setpoint"))
    try:
        for k in range(100):
            sp = P.ActuatorSetpoint(
                sender="intruder", seq=k, stamp_ns=time.monotonic_ns(), position=(a0 + 2e-4 * k, 0.0, 0.0),
                velocity=(0.2, 0.0, 0.0), token="i" * 32,
            )  # fmt: skip
            pub.put(P.encode(sp))
            time.sleep(0.001)
    finally:
        pub.undeclare()
    state = bus.wait_for(lambda s: s.estop, timeout=5.0)
    assert state.estop_reason.startswith("foreign_setpoints: the rig dropped"), state.estop_reason
    assert state.status == "estop" and state.status_detail == state.estop_reason
    time.sleep(0.1)
    last = watch.measurements()[-1]
    assert last.foreign_setpoints >= 90  # (a few may be lost on the bus)
    assert last.controller.startswith("controller-")
    assert abs(last.encoders[0] - a0) < 1e-4  # slider a did not follow the intruder (0.1 mm)


def test_a_killed_controller_makes_the_rig_hold_within_its_timeout(rig_system):
    """kill -9 of the controller mid-motion: within the rig's 20 ms (rig time) it reports
    ``controller_lost`` and holds the last position, zero velocity: it stops within 1 mm."""
    bus, watch, procs, _, _ = rig_system
    _drive(bus, 0.8, -0.05)
    os.kill(procs["controller"].pid, signal.SIGKILL)
    procs["controller"].wait()
    time.sleep(0.4)
    meas = watch.measurements()
    claimed = [i for i, m in enumerate(meas) if m.controller]
    assert claimed, "the controller never claimed the rig"
    i_last = claimed[-1]
    lost = [m for m in meas[i_last + 1 :] if m.holding]
    assert lost and lost[0].reason.startswith("controller_lost"), lost[:1]
    assert lost[0].t_s - meas[i_last].t_s <= 0.020 + 0.0015  # its timeout (rig time), give or take a period
    a_hold = lost[0].encoders[0]
    assert abs(meas[i_last].encoders[0] - meas[0].encoders[0]) > 5e-3  # it was moving
    assert max(abs(m.encoders[0] - a_hold) for m in lost) < 1e-3, "it kept going after the hold"
    assert all(m.holding and m.reason.startswith("controller_lost") for m in meas[-50:])


def test_a_restarted_rig_is_resynchronised_without_a_refused_setpoint(rig_system):
    """The rig is killed and restarted where the controller had moved it 2 cm away: the
    controller latches rig_lost and sends the new rig nothing (it holds by itself, unclaimed: a
    hold at the old position would be refused as a jump) until the reset, which starts from the
    new rig's measured position; then it drives it."""
    bus, watch, procs, port, prefix = rig_system
    _drive(bus, 0.8, -0.05)
    time.sleep(0.5)
    os.kill(procs["rig"].pid, signal.SIGKILL)
    procs["rig"].wait()
    state = bus.wait_for(lambda s: s.estop, timeout=5.0)
    assert state.estop_reason == "rig_lost", state.estop_reason
    n0 = len(watch.measurements())
    procs["rig"] = spawn("rigsim", port, prefix, "--connect", f"tcp/127.0.0.1:{bus.listen_port}")
    bus.wait_for(lambda s: s.rig_connected, timeout=60.0)
    time.sleep(0.5)
    new = watch.measurements()[n0:]
    assert new and _refused(new) == [], _refused(new)
    assert new[-1].controller == ""  # unclaimed until the reset
    reset_until_clear(bus)
    assert watch.measurements()[-1].controller.startswith("controller-")  # the reset's first setpoint claimed it
    a0 = watch.measurements()[-1].encoders[0]
    _drive(bus, 0.6, -0.05)
    time.sleep(0.3)
    after = watch.measurements()
    assert abs(after[-1].encoders[0] - a0) > 5e-3  # it drives the new rig
    assert _refused(after[n0:]) == [] and not bus.latest().estop


@pytest.mark.parametrize("who", ["rig", "controller"])
def test_a_stall_is_caught_up_without_a_refused_setpoint(rig_system, rig_cfg, who):
    """The rig (or the controller) stops for 80 ms mid-motion (SIGSTOP): the rig then works
    through the waiting setpoints in order -- or, after its claim timed out (controller_lost),
    takes the controller's caught-up periods -- and no setpoint is refused as a jump; the
    controller keeps driving, the rig ends where the controller sent it. For the rig, the
    setpoints sent while it stood still span more than its jump bound: taking only the newest
    (as it did) would refuse it and hold for the rest of the motion."""
    bus, watch, procs, _, _ = rig_system
    stopper = threading.Thread(target=_stall, args=(procs[who].pid, 0.5, 0.08))
    stopper.start()
    _drive(bus, 1.0, -0.1)
    stopper.join()
    time.sleep(0.6)  # the input ramps to rest
    meas = watch.measurements()
    assert _refused(meas) == [], _refused(meas)
    s = bus.latest()
    assert not s.estop, s.estop_reason
    with watch.lock:
        sp = watch.setpoints[-1]
    assert abs(meas[-1].encoders[0] - sp.position[0]) < 5e-4
    # it moved: a slider 2 cm or more (slider a alone, where its braking curve holds it, need
    # not: the closest mode drives the EE on with b and gamma)
    assert max(abs(meas[-1].encoders[j] - meas[0].encoders[j]) for j in (0, 1)) > 2e-2
    if who == "rig":
        # by the senders' stamps (one monotonic clock on this machine), not by when this test's
        # process received them: a stall of the test process would look like a silence of the rig
        with watch.lock:
            sps = list(watch.setpoints)
        t_meas = np.array([m.stamp_ns for m in meas]) * 1e-9
        t_sp = np.array([p.stamp_ns for p in sps]) * 1e-9
        i = int(np.argmax(np.diff(t_meas)))  # the stall: the longest silence of the rig
        assert t_meas[i + 1] - t_meas[i] > 0.07
        during = [p.position[0] for p, t in zip(sps, t_sp, strict=True) if t_meas[i] < t < t_meas[i + 1]]
        jump_max = rig_cfg.simulation.setpoint_speed_max_m_per_s * rig_cfg.servo_period_s
        assert max(during) - min(during) > jump_max, (max(during) - min(during), jump_max)


def _stall(pid: int, after_s: float, for_s: float) -> None:
    time.sleep(after_s)
    os.kill(pid, signal.SIGSTOP)
    time.sleep(for_s)
    os.kill(pid, signal.SIGCONT)


def test_measurements_of_another_rig_are_dropped_and_counted(rig_system):
    """A session publishes valid measurements as another rig -- holding, far away, reporting
    foreign setpoints: the controller listens to its own rig only, drops and counts them
    (``foreign_measurement``) and neither stops nor moves."""
    bus, watch, _, _, prefix = rig_system
    time.sleep(0.3)
    before = bus.latest()
    pub = bus.session.declare_publisher(P.key(prefix, "rig/measurement"))
    try:
        for k in range(200):
            fake = P.RigMeasurement(
                sender="impostor-rig", seq=k, stamp_ns=time.monotonic_ns(), t_s=1.0 + 1e-3 * k,
                encoders=(0.05, 0.05, 0.5, -1.19), strains=(0.0, 0.0), currents=(0.0, 0.0, 0.0),
                holding=True, reason="jump: invented", foreign_setpoints=50 + k,
            )  # fmt: skip
            pub.put(P.encode(fake))
            time.sleep(0.001)
    finally:
        pub.undeclare()
    time.sleep(0.3)
    after = bus.latest()
    assert not after.estop and after.rig_connected, after.estop_reason
    dropped = after.dropped.get("foreign_measurement", 0) - before.dropped.get("foreign_measurement", 0)
    assert dropped >= 190, after.dropped  # (a few may be lost on the bus)
    assert abs(watch.measurements()[-1].encoders[0] - watch.measurements()[0].encoders[0]) < 1e-4


def test_a_restarted_controller_takes_the_rig_over_without_a_refused_setpoint(rig_system):
    """kill -9 of the controller after a motion: the rig holds (controller_lost); a new
    controller process claims it with its first setpoint at the rig's measured position (not
    refused), and drives it after a reset."""
    bus, watch, procs, port, prefix = rig_system
    _drive(bus, 0.6, -0.05)
    time.sleep(0.5)
    old = watch.measurements()[-1].controller
    os.kill(procs["controller"].pid, signal.SIGKILL)
    procs["controller"].wait()
    time.sleep(0.3)
    n0 = len(watch.measurements())
    # it listens where the old one did, and connects to this test's session (through which the rig)
    procs["controller"] = spawn(
        "controller", port, prefix, "--rig-timeout", "0.2", "--connect", f"tcp/127.0.0.1:{bus.listen_port}"
    )
    t_end = time.monotonic() + 60.0
    while not (m := watch.measurements()) or m[-1].controller in ("", old):
        assert time.monotonic() < t_end, "no new controller claimed the rig"
        time.sleep(0.05)
    new_controller = m[-1].controller
    bus.wait_for(lambda s: s.sender == new_controller and s.rig_connected, timeout=30.0)
    time.sleep(0.3)
    assert _refused(watch.measurements()[n0:]) == []
    bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=2.0))
    time.sleep(0.05)
    bus.send("controller/reset", P.Reset(**bus.auth()))  # (a new controller starts without an e-stop)
    a0 = watch.measurements()[-1].encoders[0]
    _drive(bus, 0.6, -0.05)
    time.sleep(0.3)
    after = watch.measurements()
    assert abs(after[-1].encoders[0] - a0) > 5e-3, "the new controller does not drive the rig"
    assert _refused(after[n0:]) == [] and not bus.latest().estop, bus.latest().estop_reason


def test_stalls_of_either_process_on_a_loaded_machine_stop_nothing(rig_system):
    """What a loaded machine does to the processes (a browser on the same two cores): the
    controller and the rig stall in turn, 30-150 ms each (SIGSTOP), while the operator drives
    slowly. The rig reports controller_lost after each controller stall, and the setpoints
    wait during each rig stall; neither is a fault (durations count in the rig's time and
    restart after the controller's own stall): no e-stop, no refused setpoint."""
    bus, watch, procs, _, _ = rig_system
    stalls = [("controller", 0.15), ("rig", 0.15), ("controller", 0.03), ("rig", 0.05), ("controller", 0.09)] * 2

    def stall_all() -> None:
        for who, seconds in stalls:
            _stall(procs[who].pid, 0.15, seconds)

    stopper = threading.Thread(target=stall_all)
    stopper.start()
    while stopper.is_alive():
        _drive(bus, 0.3, -0.03)
    stopper.join()
    time.sleep(0.5)
    s = bus.latest()
    assert not s.estop, s.estop_reason
    assert _refused(watch.measurements()) == []
    assert any(m.reason.startswith("controller_lost") for m in watch.measurements())  # the stalls were real


FROZEN_SUBSCRIBER = """
import json, sys, time, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"peer"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
c.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
c.insert_json5("transport/link/tx/lease", "3000")  # the link lease it announces [ms] (default 10 s)
s = zenoh.open(c)
sub = s.declare_subscriber(sys.argv[2] + "/**", lambda sample: None)
print("subscribed", flush=True)
while True:
    time.sleep(1.0)
"""


def test_a_frozen_subscriber_of_every_key_stops_nothing(rig_system):
    """A peer subscribed to every key (the setpoints and measurements at 1 kHz) is frozen
    (SIGSTOP) for 5 s, longer than the 3 s link lease it announced (Zenoh's default is 10 s: the
    same test, 7 s shorter), while the operator drives: the bus's queues towards it fill and
    its link is dropped, the controller and the rig go on (no e-stop, the rig's silences within
    the rig timeout)."""
    bus, watch, procs, port, prefix = rig_system
    sub = subprocess.Popen(
        [sys.executable, "-c", FROZEN_SUBSCRIBER, f"tcp/127.0.0.1:{port}", prefix], stdout=subprocess.PIPE, text=True
    )
    try:
        assert sub.stdout is not None and sub.stdout.readline().strip() == "subscribed"
        time.sleep(0.5)
        os.kill(sub.pid, signal.SIGSTOP)
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            _drive(bus, 0.5, 0.02 if int(t_end - time.monotonic()) % 2 else -0.02)
        os.kill(sub.pid, signal.SIGCONT)
        time.sleep(0.5)
        s = bus.latest()
        assert not s.estop, s.estop_reason
        assert s.rig_connected and s.timing.rig_gap_max_us < 0.2e6  # --rig-timeout of this fixture
        assert _refused(watch.measurements()) == []
    finally:
        sub.kill()
        sub.wait()
