"""Controller and simulated rig as real processes on a real Zenoh bus, driven from this process."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from processes import Bus, wait_for_page

from controller.runtime.node import RIG_TIMEOUT_S
from controller.runtime.placement import plan
from controller.wire import protocol as P
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spawn(kind: str, port: int, prefix: str) -> subprocess.Popen:
    bus = ["--prefix", prefix] + (
        ["--listen", f"tcp/127.0.0.1:{port}"] if kind == "controller" else ["--connect", f"tcp/127.0.0.1:{port}"]
    )
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", kind, *bus], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


@pytest.fixture()
def system():
    port = _free_port()
    prefix = f"flexteleop/test{port}"
    ctrl = _spawn("controller", port, prefix)
    rig = _spawn("rigsim", port, prefix)
    bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
    procs = {"controller": ctrl, "rig": rig}
    try:
        bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # the first start of a session compiles the kernels
        yield bus, procs, port, prefix
    finally:
        bus.close()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()


def test_velocity_command_moves_the_ee_and_state_flows(system):
    bus, _, _, _ = system
    x0 = bus.wait_for(lambda s: s.ee_measured[0] > 0.5, timeout=5.0).ee_measured[0]
    n0 = len(bus.states)
    t0 = time.monotonic()
    for k in range(150):  # 1.5 s at 100 Hz, lease renewed every 0.2 s
        if k % 20 == 0:
            bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send(
            "console/cmd", P.OperatorCommand(**bus.auth(), velocity=(-0.03, 0.0, 0.0), source="gamepad", deadman=True)
        )
        time.sleep(0.01)
    elapsed = time.monotonic() - t0
    rate = (len(bus.states) - n0) / elapsed
    assert rate >= 30.0
    s = bus.wait_for(lambda s: s.stale_input, timeout=2.0)
    time.sleep(1.0)
    s = bus.latest()
    assert not s.estop, s.estop_reason
    assert s.ee_measured[0] < x0 - 0.02  # moved towards -x (3 cm/s for 1.5 s, smoothed)
    assert abs(s.ee_measured[1] - 0.570) < 0.01


def test_lost_rig_is_an_estop_within_its_timeout_and_reset_works_after_restart(system):
    """Killed, the rig is rig_lost after the controller's rig timeout (100 ms), seen in the next
    state (50 Hz: 20 ms more), give or take the kill's own delivery (10 ms)."""
    bus, procs, port, prefix = system
    procs["rig"].kill()
    t_kill = time.monotonic()
    procs["rig"].wait()
    bus.wait_for(lambda s: s.estop and s.estop_reason == "rig_lost", timeout=2.0)
    with bus.lock:
        t_first = next(t for t, s in bus.states if t >= t_kill and s.estop and s.estop_reason == "rig_lost")
    assert t_first - t_kill < RIG_TIMEOUT_S + 0.02 + 0.01
    procs["rig"] = _spawn("rigsim", port, prefix)
    bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # the first start of a session compiles the kernels
    for _ in range(5):  # only the lease holder may reset
        bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send("controller/reset", P.Reset(**bus.auth()))
        time.sleep(0.05)
    s = bus.wait_for(lambda s: not s.estop, timeout=3.0)
    assert s.rig_connected and np.all(np.isfinite(s.y_desired))


def _params(bus: Bus, op: str, values: dict | None = None, force: bool = False) -> P.ParamsReply:
    req = P.ParamsRequest(**bus.auth(), op=op, values=values or {}, force=force)
    replies = list(bus.session.get(P.key(bus.opts.prefix, "controller/params"), payload=P.encode(req), timeout=5.0))
    assert replies and replies[0].ok is not None
    return P.decode(bytes(replies[0].ok.payload.to_bytes()), P.ParamsReply)


def test_parameters_are_validated_per_field_and_applied(system):
    bus, _, _, _ = system
    before = _params(bus, "get")
    assert before.ok and before.values["avoidance.rho_m"] == pytest.approx(0.35)
    nobody = _params(bus, "set", {"avoidance.rho_m": 0.30, "braking.enabled": False})
    # the safety groups need the lease
    assert not nobody.ok and set(nobody.errors) == {"avoidance.rho_m", "braking.enabled"}
    assert "lease" in nobody.errors["braking.enabled"] and nobody.values["braking.enabled"] is True
    bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=1.0))
    bus.wait_for(lambda s: s.authority == bus.sender, timeout=2.0)
    bad = _params(bus, "set", {"avoidance.rho_m": -1.0, "braking.enabled": "yes", "nonsense": 1})
    assert not bad.ok
    assert "avoidance.rho_m" in bad.errors and "braking.enabled" in bad.errors and "nonsense" in bad.errors
    assert bad.values["avoidance.rho_m"] == pytest.approx(0.35)  # old value kept
    nmp = _params(bus, "set", {"redefinition.weights": [1.0, 1.0, 1.0, 1.0]})  # the EE output
    assert not nmp.ok and "minimum phase" in nmp.errors["redefinition.weights"]
    good = _params(bus, "set", {"avoidance.rho_m": 0.30, "braking.enabled": True})
    assert good.ok and not good.errors
    time.sleep(0.05)  # applied between two steps
    assert _params(bus, "get").values["avoidance.rho_m"] == pytest.approx(0.30)
    bus.send("console/lease", P.Lease(**bus.auth(), action="release", duration_s=0.0))


def _fuzz_payloads(rng: np.random.Generator, good: bytes, n: int) -> list[bytes]:
    """Invalid payloads only: random bytes, truncations, NaN / huge numbers, wrong versions."""
    import msgspec

    raw = msgspec.msgpack.decode(good)
    out = []
    for i in range(n):
        kind = i % 5
        if kind == 0:
            out.append(rng.integers(0, 256, rng.integers(1, 40)).astype(np.uint8).tobytes())
        elif kind == 1:
            out.append(good[: rng.integers(1, len(good) - 1)])
        elif kind == 2:
            bad = dict(raw, schema=int(rng.integers(2, 100)))
            out.append(msgspec.msgpack.encode(bad))
        else:
            bad = dict(raw)
            numeric = [k for k, v in raw.items() if isinstance(v, list) and v and isinstance(v[0], float)]
            if numeric:
                key = numeric[int(rng.integers(len(numeric)))]
                vals = list(bad[key])
                vals[int(rng.integers(len(vals)))] = float(rng.choice([np.nan, np.inf, -np.inf, 1e12]))
                bad[key] = vals
            else:
                bad["sender"] = ""  # empty sender: refused
            out.append(msgspec.msgpack.encode(bad))
    return out


def test_fuzzed_payloads_are_dropped_counted_and_move_nothing(system):
    bus, procs, _, prefix = system
    h = {"sender": "fuzzer", "seq": 1, "stamp_ns": 1}
    good = {
        "console/cmd": P.OperatorCommand(**h, velocity=(0.01, 0.0, 0.0), source="gamepad", deadman=True),
        "console/hands": P.Hands(**h, hands=[P.Hand(hand_id=1, position=(1.0, 0.3), velocity=(0, 0), radius=0.0)]),
        "console/lease": P.Lease(**h, action="take", duration_s=0.5),
        "controller/estop": P.EStop(**h, reason="fuzz"),
        "controller/reset": P.Reset(**h),
        "rig/measurement": P.RigMeasurement(
            **h, t_s=1.0, encoders=(0, 0, 0, -1.19), strains=(0, 0), currents=(0, 0, 0)
        ),
    }
    setpoints: list[tuple[float, ...]] = []
    sub = bus.session.declare_subscriber(
        P.key(prefix, "controller/setpoint"),
        lambda s: setpoints.append(P.decode(bytes(s.payload.to_bytes()), P.ActuatorSetpoint).position),
    )
    time.sleep(0.3)
    before = bus.latest()
    dropped0 = sum(before.dropped.values())
    rng = np.random.default_rng(7)
    sent = 0
    for name, msg in good.items():
        # blocking congestion control: the publisher waits instead of dropping, so every payload
        # reaches the controller and the counters must add up exactly
        pub = bus.session.declare_publisher(P.key(prefix, name), congestion_control=zenoh.CongestionControl.BLOCK)
        # 10 000 per key at ~10 kHz: the loops poll their subscriptions (controller.wire.bus.Inbox),
        # so garbage costs a failed decode on the loop's thread and nothing on Zenoh's
        for k, payload in enumerate(_fuzz_payloads(rng, P.encode(msg), 10_000)):
            pub.put(payload)
            sent += 1
            if k % 100 == 99:
                time.sleep(0.01)
        pub.undeclare()
    time.sleep(1.0)
    after = bus.latest()
    sub.undeclare()
    assert procs["controller"].poll() is None  # alive
    assert not after.estop and after.rig_connected, (after.estop_reason, after.dropped, after.timing, sent)
    assert sum(after.dropped.values()) - dropped0 == sent
    moved = np.max(np.abs(np.array(setpoints) - np.array(setpoints[0])))
    assert moved < 1e-9  # the robot at rest stayed exactly where it was


def test_killed_command_source_stops_smoothly(system):
    """A `flexteleop drive` process is killed mid-motion: the watchdog ramps the desired velocity
    to zero through the 1.4 Hz input filter, so the setpoints have no jump. Bound: the actuator
    setpoint acceleration while stopping stays below 2x the largest one of the (smooth) start;
    a jump would be |dq| / dt^2 ~ 1e3 m/s^2 for a 1 mm step."""
    bus, _, port, prefix = system
    sp: list[tuple[float, tuple[float, ...]]] = []
    sub = bus.session.declare_subscriber(
        P.key(prefix, "controller/setpoint"),
        lambda s: sp.append((time.monotonic(), P.decode(bytes(s.payload.to_bytes()), P.ActuatorSetpoint).position)),
    )
    drive = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "drive",
            "--vx",
            "-0.03",
            "--duration",
            "5",
            "--prefix",
            prefix,
            "--connect",
            f"tcp/127.0.0.1:{port}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    bus.wait_for(lambda s: not s.stale_input, timeout=60.0)
    t_start = time.monotonic()
    time.sleep(2.0)
    drive.kill()
    t_kill = time.monotonic()
    drive.wait()
    bus.wait_for(lambda s: s.stale_input, timeout=2.0)
    time.sleep(2.0)
    sub.undeclare()
    t = np.array([x[0] for x in sp])
    q = np.array([x[1] for x in sp])
    acc = np.abs(np.diff(q, n=2, axis=0)) / 1e-6  # setpoints are 1 ms apart
    start = acc[(t[2:] > t_start - 0.5) & (t[2:] < t_start + 1.5)].max(axis=0)
    stop = acc[t[2:] > t_kill].max(axis=0)
    assert not bus.latest().estop, bus.latest().estop_reason
    assert np.all(stop[:2] < 2 * start[:2] + 0.5)  # sliders [m/s^2]
    assert np.max(np.abs(np.diff(q[t > t_kill + 1.5], axis=0))) < 1e-4  # at rest: setpoints settle


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_command_flood_keeps_the_loop_at_1_khz_and_memory_bounded(system):
    """10 kHz of operator commands for 10 s: the controller runs every period of the wall time
    (its own count, caught-up periods included: a late period is made up, not skipped), each one
    puts its setpoint on the bus (each period takes the latest command; nothing queues up), and
    its memory does not grow with the number of messages (a queue would grow by ~100 000
    messages). Figures against the same run's wall time, not an absolute rate: this VM's speed
    drifts."""
    bus, procs, _, prefix = system
    count = {"n": 0}
    sub = bus.session.declare_subscriber(
        P.key(prefix, "controller/setpoint"), lambda s: count.__setitem__("n", count["n"] + 1)
    )
    pid = procs["controller"].pid
    time.sleep(0.5)
    rss0 = _rss_kb(pid)
    s0 = bus.latest().timing
    t0 = time.monotonic()
    n0 = count["n"]
    k = 0
    while time.monotonic() - t0 < 10.0:
        if k % 2000 == 0:
            bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send(
            "console/cmd", P.OperatorCommand(**bus.auth(), velocity=(0.0, 0.0, 0.0), source="gamepad", deadman=True)
        )
        k += 1
        if k % 10 == 0:
            time.sleep(0.001)  # ~10 kHz
    elapsed = time.monotonic() - t0
    time.sleep(0.1)  # the last state (50 Hz) and setpoints arrive
    s1 = bus.latest().timing
    received = count["n"] - n0
    sub.undeclare()
    periods, lost = s1.periods - s0.periods, s1.lost_periods - s0.lost_periods
    assert k / elapsed > 5000  # the flood really was a flood
    # the loop's periods cover the wall time (+- the 20 ms between two states at each end)
    assert abs((periods + lost) - 1000.0 * elapsed) < 0.01 * 1000.0 * elapsed + 40, (periods, lost, elapsed)
    assert lost <= 0.01 * periods, lost  # no stall of the loop beyond its 0.1 s backlog (but a rare one)
    assert received > 0.95 * periods, (received, periods)  # every period's setpoint went out
    assert _rss_kb(pid) - rss0 < 30_000  # [kB]
    assert procs["controller"].poll() is None and not bus.latest().estop


def test_recorded_session_replays_to_the_same_motion(system, tmp_path, rig_cfg):
    """Record a live session (MCAP), replay its operator input in lockstep: the EE ends where the
    live EE ended. Tolerance 3 mm of a ~5 cm move: command timing against the controller's
    periods differs by up to a period per sample, and the live EE is a noisy camera sample. Late
    periods are caught up (issue 13, item 3), so a busy machine loses no commanded motion; only
    periods dropped after a stall beyond the 0.1 s backlog would, and the test counts those."""
    from controller.offline.lockstep import run_scenario
    from controller.offline.replay import recorded_ee_path, scenario_from_recording
    from controller.runtime.recording import record

    bus, _, port, prefix = system
    # at rest first: the tests before may leave the robot ramping down, and a replay starts at
    # the recorded pose at rest (its filters' states are not in the recording)
    def still() -> bool:
        a = bus.latest().y_desired
        time.sleep(0.2)
        return max(abs(x - y) for x, y in zip(a, bus.latest().y_desired, strict=True)) < 1e-5

    t_end = time.monotonic() + 10.0
    while not still() and time.monotonic() < t_end:
        pass
    path = tmp_path / "session.mcap"
    stop = threading.Event()
    rec = threading.Thread(
        target=record, args=(path, BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), None, stop)
    )
    rec.start()
    time.sleep(0.5)
    lost0 = bus.latest().timing.lost_periods
    for k in range(150):
        if k % 20 == 0:
            bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send(
            "console/cmd", P.OperatorCommand(**bus.auth(), velocity=(-0.03, 0.0, 0.0), source="gamepad", deadman=True)
        )
        time.sleep(0.01)
    time.sleep(2.5)
    missed = bus.latest().timing.lost_periods - lost0
    stop.set()
    rec.join()
    live = recorded_ee_path(path)
    assert live.shape[0] > 100
    _, m = run_scenario(scenario_from_recording(path), rig_cfg)
    sc = scenario_from_recording(path)
    run, _ = run_scenario(sc, rig_cfg)
    live_move = live[-1, 1] - live[0, 1]
    replay_move = run.ee_true[-1, 0] - run.ee_true[0, 0]
    assert live_move < -0.02
    lost = 0.03 * 1e-3 * missed  # [m]: the commanded 3 cm/s over each dropped period, at most
    assert abs(live_move - replay_move) < 0.003 + lost, (live_move, replay_move, missed)
    assert m["estop"] is None


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("rig_process", [False, True], ids=["rig-in-controller", "rig-process"])
def test_up_starts_rig_controller_and_console_and_sigterm_ends_them_all_within_2_s(rig_process):
    """``flexteleop up`` (= ``make run``): the console serves its page, the controller sees the
    rig (inside its own process by default, as its own process with ``--rig-process``); SIGTERM
    ends every child within 2 s, no orphan left."""
    port, web = _free_port(), _free_port()
    prefix = f"flexteleop/up{port}"
    up = subprocess.Popen(
        [sys.executable, "-m", "controller.cli", "up", "--prefix", prefix, "--listen", f"tcp/127.0.0.1:{port}",
         "--port", str(web), *(["--rig-process"] if rig_process else [])],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    bus = None
    try:
        assert f"http://127.0.0.1:{web}" in up.stdout.readline()  # the URL is printed first
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        bus.wait_for(lambda s: s.rig_connected, timeout=600.0)  # the first start of a session compiles the kernels
        wait_for_page(web, 60.0)
        children = _children(up.pid)
        assert len(children) == (3 if rig_process else 2)  # controller, (rig,) console
        place = plan()
        if place.controller is not None:  # the controller has a CPU of its own (controller/runtime/placement.py)
            cpus = {c: os.sched_getaffinity(c) for c in children}
            others = [set(place.others)] * (len(children) - 1)
            assert sorted(cpus.values(), key=len) == [set(place.controller), *others]
        t0 = time.monotonic()
        up.send_signal(signal.SIGTERM)
        up.wait(timeout=5.0)
        while any(_alive(c) for c in children) and time.monotonic() - t0 < 5.0:
            time.sleep(0.02)
        assert not any(_alive(c) for c in children)
        assert time.monotonic() - t0 < 2.0
    finally:
        if bus is not None:
            bus.close()
        if up.poll() is None:
            up.kill()


def test_up_says_which_child_died_and_how():
    """``kill -9`` of the rig process under ``flexteleop up``: up names it and the signal, stops
    the controller and exits 1."""
    import re

    port = _free_port()
    up = subprocess.Popen(
        [sys.executable, "-m", "controller.cli", "up", "--no-console", "--rig-process", "--no-pin",
         "--prefix", f"flexteleop/up{port}", "--listen", f"tcp/127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        pids = [int(p) for p in re.findall(r"\d+", re.search(r"pids ([\d, ]+)", up.stdout.readline()).group(1))]
        controller, rig = pids
        time.sleep(2.0)
        os.kill(rig, signal.SIGKILL)
        _, err = up.communicate(timeout=10)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 1
    assert f"flexteleop up: the simulated rig (pid {rig}) was killed by SIGKILL; stopping the others" in err, err
    assert not _alive(controller)
