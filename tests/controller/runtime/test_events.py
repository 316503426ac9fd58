"""The controller's event log: the transitions of its state (pure), and the events of a real
controller on the bus and on its stderr."""

from __future__ import annotations

import threading
import time

from processes import Bus, Operator, free_port, reset_until_clear, spawn, stop

from controller.runtime.events import StateEvents, who
from controller.wire import protocol as P


def _state(**kw) -> P.ControllerState:
    base = dict(sender="controller-1", seq=0, stamp_ns=0, mode="flexible", estop=False, estop_reason="",
                stale_input=False, rig_connected=True, authority="", y_desired=(0.0, 0.0, 0.0),
                y_model=(0.0, 0.0, 0.0), ee_measured=(0.0, 0.0, 0.0), q=[], control_points=[],
                critical_distance_m=1e6, critical_pair=(-1, -1), b_pi=1.0, braking=(1.0, 1.0, 1.0),
                residuals=(0.0, 0.0), timing=P.StepTiming(p50_us=1.0, p99_us=1.0, max_us=1.0,
                period_error_p50_us=0.0, period_error_p99_us=0.0, overruns=0), dropped={})  # fmt: skip
    return P.ControllerState(**{**base, **kw})


def test_each_transition_is_one_event_and_a_steady_state_none():
    ev = StateEvents()
    assert [k for k, _ in ev.observe(_state(), 0.0)] == ["controller"]
    assert ev.observe(_state(), 0.02) == []
    latched = _state(estop=True, estop_reason="estop: pressed", authority="console-4242-ab12")
    out = ev.observe(latched, 0.04, "tool-7-x")
    assert out == [("estop", "E-STOP latched by tool (pid 7): estop: pressed"),
                   ("lease", "console (pid 4242) operates")]  # fmt: skip
    assert ev.observe(_state(estop=True, estop_reason="estop: pressed", authority="console-4242-ab12"), 0.06) == []
    out = ev.observe(_state(rig_connected=False), 0.08)
    assert [k for k, _ in out] == ["estop", "lease", "rig"] and "no longer operates" in out[1][1]


def test_limit_events_are_spaced_as_braking_comes_and_goes():
    ev = StateEvents()
    ev.observe(_state(), 0.0)
    kinds = []
    for k in range(100):  # 2 s of states alternating in and out of a limit
        st = "position_limited" if k % 2 else "ok"
        kinds += [kind for kind, _ in ev.observe(_state(status=st, status_detail="a: hard bound ahead"), k * 0.02)]
    assert kinds.count("limit") == 1


def test_who_reads_a_sender_id():
    assert who("console-4242-a1b2c3") == "console (pid 4242)"
    assert who("test-console") == "test-console"


def test_a_real_controller_says_its_events_on_the_bus_and_on_stderr():
    port = free_port()
    prefix = f"flexteleop/test{port}"
    procs = [spawn("controller", port, prefix), spawn("rigsim", port, prefix)]
    events: list[P.ControllerEvent] = []
    lock = threading.Lock()
    try:
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)

        def on(sample) -> None:
            with lock:
                events.append(P.decode(bytes(sample.payload.to_bytes()), P.ControllerEvent))

        sub = bus.session.declare_subscriber(P.key(prefix, "controller/events"), on)
        try:
            bus.wait_for(lambda s: s.rig_connected, timeout=600.0)
            with Operator(bus, (0.0, 0.0, 0.0)):
                bus.wait_for(lambda s: s.authority == bus.sender, 2.0)
                bus.send("controller/estop", P.EStop(sender="tool-99-abc", seq=0, stamp_ns=0, reason="from the test"))
                bus.wait_for(lambda s: s.estop, 2.0)
                reset_until_clear(bus)
                time.sleep(0.1)
            bus.wait_for(lambda s: s.authority == "", 2.0)
            time.sleep(0.1)
        finally:
            sub.undeclare()
            bus.close()
    finally:
        stop(procs)
    with lock:
        texts = [e.text for e in events]
    assert "E-STOP latched by tool (pid 99): estop: from the test" in texts, texts
    assert "reset by test-console: the e-stop is cleared" in texts, texts
    assert any(t.startswith("test-console operates") for t in texts) and any("no longer operates" in t for t in texts)
    assert all(e.wall_time_s > 1.7e9 for e in events)  # the wall clock, for people
    err = procs[0].stderr.read().decode() if procs[0].stderr else ""
    assert "estop: E-STOP latched by tool (pid 99)" in err, err[-2000:]
