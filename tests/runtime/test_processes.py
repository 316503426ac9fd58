"""Controller and simulated rig as real processes on a real Zenoh bus, driven from this process."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from controller import protocol as P
from controller.bus import BusOptions, open_session

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Bus:
    """This test's own session: records controller states, sends operator messages."""

    def __init__(self, endpoint: str, prefix: str) -> None:
        self.opts = BusOptions(prefix=prefix, connect=(endpoint,))
        self.session = open_session(self.opts, listener=False)
        self.states: list[tuple[float, P.ControllerState]] = []
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(P.key(prefix, "controller/state"), self._on_state)
        self.pub = {
            n: self.session.declare_publisher(P.key(prefix, n))
            for n in ("console/cmd", "console/lease", "controller/reset")
        }
        self.seq = 0

    def _on_state(self, sample: zenoh.Sample) -> None:
        msg = P.decode(bytes(sample.payload.to_bytes()), P.ControllerState)
        with self.lock:
            self.states.append((time.monotonic(), msg))

    def latest(self) -> P.ControllerState | None:
        with self.lock:
            return self.states[-1][1] if self.states else None

    def send(self, name: str, msg: P.Message) -> None:
        self.pub[name].put(P.encode(msg))

    def header(self) -> dict:
        self.seq += 1
        return {"sender": "test-console", "seq": self.seq, "stamp_ns": time.monotonic_ns()}

    def wait_for(self, predicate, timeout: float) -> P.ControllerState:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            s = self.latest()
            if s is not None and predicate(s):
                return s
            time.sleep(0.005)
        raise AssertionError(f"condition not met within {timeout} s; last state {self.latest()}")

    def close(self) -> None:
        self.sub.undeclare()
        for p in self.pub.values():
            p.undeclare()
        self.session.close()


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
        bus.wait_for(lambda s: s.rig_connected, timeout=120.0)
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
            bus.send("console/lease", P.Lease(**bus.header(), action="take", duration_s=0.5))
        bus.send(
            "console/cmd", P.OperatorCommand(**bus.header(), velocity=(-0.03, 0.0, 0.0), source="gamepad", deadman=True)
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


def test_lost_rig_is_an_estop_within_100_ms_and_reset_works_after_restart(system):
    bus, procs, port, prefix = system
    procs["rig"].kill()
    t_kill = time.monotonic()
    procs["rig"].wait()
    bus.wait_for(lambda s: s.estop and s.estop_reason == "rig_lost", timeout=2.0)
    with bus.lock:
        t_first = next(t for t, s in bus.states if t >= t_kill and s.estop and s.estop_reason == "rig_lost")
    assert t_first - t_kill < 0.1
    procs["rig"] = _spawn("rigsim", port, prefix)
    bus.wait_for(lambda s: s.rig_connected, timeout=120.0)
    for _ in range(5):
        bus.send("controller/reset", P.Reset(**bus.header()))
        time.sleep(0.05)
    s = bus.wait_for(lambda s: not s.estop, timeout=3.0)
    assert s.rig_connected and np.all(np.isfinite(s.y_desired))


def _params(bus: Bus, op: str, values: dict | None = None, force: bool = False) -> P.ParamsReply:
    req = P.ParamsRequest(**bus.header(), op=op, values=values or {}, force=force)
    replies = list(bus.session.get(P.key(bus.opts.prefix, "controller/params"), payload=P.encode(req), timeout=5.0))
    assert replies and replies[0].ok is not None
    return P.decode(bytes(replies[0].ok.payload.to_bytes()), P.ParamsReply)


def test_parameters_are_validated_per_field_and_applied(system):
    bus, _, _, _ = system
    before = _params(bus, "get")
    assert before.ok and before.values["avoidance.rho_m"] == pytest.approx(0.35)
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
