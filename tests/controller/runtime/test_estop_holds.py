"""Every e-stop holds (issue 25): a real controller and rig process on one Zenoh bus, an operator
driving at 0.06 m/s, a third party's e-stop and the holder's resets right after it -- the robot,
measured by its encoders on the bus, comes to rest and stays there until it has been at rest.

The slider speeds are the rig's own encoders (``rig/measurement``, 1 kHz, 1 um resolution) over
50 ms windows: 1 um / 50 ms = 0.02 mm/s of quantisation, far below the 5 mm/s bound."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh
from processes import Bus, Operator, free_port, reset_until_clear, spawn, stop

from controller.runtime.supervisor import REST_HOLD_S
from controller.wire import protocol as P

pytestmark = pytest.mark.slow

V_DRIVE = 0.06  # [m/s] the operator's command along x
STILL_MM_S = 5.0  # [mm/s]: the sliders' speed bound 0.3-1 s after the e-stop


class _Encoders:
    """The rig's measurements as they arrive: (arrival monotonic [s], a [m], b [m])."""

    def __init__(self, bus: Bus) -> None:
        self.rows: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()
        self._sub = bus.session.declare_subscriber(P.key(bus.opts.prefix, "rig/measurement"), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        m = P.decode(bytes(sample.payload.to_bytes()), P.RigMeasurement)
        with self._lock:
            self.rows.append((time.monotonic(), m.encoders[0], m.encoders[1]))

    def between(self, t0: float, t1: float) -> np.ndarray:
        with self._lock:
            return np.array([r for r in self.rows if t0 <= r[0] <= t1]).reshape(-1, 3)

    def at(self, t: float) -> np.ndarray:
        """(a, b) [m] of the last measurement that arrived before ``t``."""
        with self._lock:
            before = [r for r in self.rows if r[0] <= t]
        return np.array(before[-1][1:])

    def max_speed_mm_s(self, t0: float, t1: float, window_s: float = 0.05) -> float:
        rows = self.between(t0, t1)
        assert len(rows) > 0.5 * (t1 - t0) * 1000, f"only {len(rows)} measurements in {t1 - t0:.2f} s"
        k = max(1, int(window_s * 1000))
        d = np.abs(rows[k:, 1:] - rows[:-k, 1:]) / (rows[k:, :1] - rows[:-k, :1])
        return float(d.max() * 1e3)

    def close(self) -> None:
        self._sub.undeclare()


@pytest.fixture(scope="module")
def system():
    port = free_port()
    prefix = f"flexteleop/test{port}"
    procs = [spawn("controller", port, prefix), spawn("rigsim", port, prefix)]
    try:
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        intruder = Bus(f"tcp/127.0.0.1:{port}", prefix, sender="third-party")
        enc = _Encoders(bus)
        try:
            home_x = bus.wait_for(lambda s: s.rig_connected, timeout=600.0).y_desired[0]  # (the first start compiles)
            yield bus, intruder, enc, port, prefix, home_x, procs[1]
        finally:
            enc.close()
            intruder.close()
            bus.close()
    finally:
        stop(procs)


def _toward_home(bus: Bus, home_x: float) -> tuple[float, float, float]:
    """The command along x that drives back toward where the robot started (each drive goes 6 cm)."""
    return (-V_DRIVE if bus.latest().y_desired[0] > home_x else V_DRIVE, 0.0, 0.0)


def _drive_and_estop(bus: Bus, intruder: Bus, enc: _Encoders) -> float:
    """Drive at V_DRIVE until the sliders move steadily, then the third party's e-stop; its time.

    Steadily: the last 0.2 s hold more than 100 of the rig's 1 kHz measurements and a slider
    moves faster than half of V_DRIVE. Under ``make test``'s load the measurements once arrived
    in a burst after a gap of more than 0.2 s (CI, session 14), so the test waits up to 0.5 s
    more for a steady window (the drive then ends within 9 cm of the start) and says what it saw."""
    time.sleep(1.0)  # the 1.4 Hz operator filter: 1 s reaches 99.9 % of the command
    t_end = time.monotonic() + 0.5
    while True:
        t = time.monotonic()
        rows = enc.between(t - 0.2, t)
        if len(rows) > 100 and enc.max_speed_mm_s(t - 0.2, t) > 0.5 * V_DRIVE * 1e3:
            break
        if t > t_end:
            arrivals = enc.between(t - 1.5, t)[:, 0]
            gap = float(np.diff(arrivals).max()) if len(arrivals) > 1 else float("nan")
            raise AssertionError(
                f"the robot does not drive steadily: {len(rows)} measurements in the last 0.2 s, the "
                f"longest gap between arrivals in 1.5 s {gap:.3f} s; last state {bus.latest()}"
            )
        time.sleep(0.02)
    intruder.send("controller/estop", P.EStop(**intruder.header(), reason="a third party"))
    return t


def _release(bus: Bus) -> None:
    bus.send("console/lease", P.Lease(**bus.auth(), action="release", duration_s=0.0))
    bus.wait_for(lambda s: s.authority == "", timeout=2.0)


@pytest.mark.parametrize("delay_s", [0.001, 0.005, 0.05])
def test_the_holders_reset_right_after_an_e_stop_does_not_undo_it(system, delay_s):
    bus, intruder, enc, _, _, home_x, _ = system
    with Operator(bus, _toward_home(bus, home_x)):
        t_e = _drive_and_estop(bus, intruder, enc)
        time.sleep(delay_s)
        reset = P.Reset(**bus.auth())
        bus.send("controller/reset", reset)
        time.sleep(1.1)
        # the robot is at rest 0.3-1 s after the e-stop, the e-stop still latched, the reset refused
        assert enc.max_speed_mm_s(t_e + 0.3, t_e + 1.0) < STILL_MM_S
        s = bus.latest()
        assert s.estop and "a third party" in s.estop_reason
        v = s.reset_verdict
        assert v is not None and (v.sender, v.seq) == (bus.sender, reset.seq) and v.result in ("too_soon", "moving"), v
        with bus.lock:
            shown = [m for t, m in bus.states if t > t_e and m.estop]
        assert shown, "no published state showed the e-stop"
    reset_until_clear(bus)
    _release(bus)


def test_a_1khz_reset_stream_travels_no_farther_than_the_stop(system):
    """First the stop distance from V_DRIVE with no reset; then the same e-stop under a stream of
    the holder's resets at ~1 kHz: the robot travels no farther while latched (a reset clears it
    once at rest for 0.2 s by its encoders). The two stops differ by the e-stop's way over the
    bus (its latency, and the period it lands in: 1 ms at 60 mm/s is 0.06 mm) and the servo's
    state then. On a quiet machine they differed by < 3 ms of travel; under ``make test``'s load
    (the other core compiling or testing) one e-stop's way took ~7 ms longer than the other's
    (0.30 mm against 0.72 mm). So the bound is the stop distance + 10 % + 20 ms of travel at
    V_DRIVE (1.2 mm): far below what a reset stream that clears the latch gives (62 mm before
    issue 25), and above the bus's jitter under load."""
    bus, intruder, enc, _, _, home_x, _ = system
    with Operator(bus, _toward_home(bus, home_x)) as operator:
        t_e = _drive_and_estop(bus, intruder, enc)
        time.sleep(1.0)
        stop_mm = float(np.abs(enc.at(time.monotonic()) - enc.at(t_e)).max() * 1e3)
        reset_until_clear(bus)
        forth = operator.velocity  # back where the first stop started, then the same way again
        operator.velocity = (-forth[0], 0.0, 0.0)
        time.sleep(1.1)
        operator.velocity = forth
        sent = 0
        stream_stop = threading.Event()

        def stream() -> None:
            nonlocal sent
            while not stream_stop.is_set():
                bus.send("controller/reset", P.Reset(**bus.auth()))
                sent += 1
                time.sleep(0.001)

        t_e = _drive_and_estop(bus, intruder, enc)
        streamer = threading.Thread(target=stream, daemon=True)
        streamer.start()
        try:
            bus.wait_for(lambda s: s.estop, 1.0)
            bus.wait_for(lambda s: not s.estop, 3.0)  # the stream clears it once at rest
        finally:
            stream_stop.set()
            streamer.join()
        rate_hz = sent / (time.monotonic() - t_e)
        # the last state still latched, by the controller's stamp (the same monotonic clock): the
        # robot's travel until then was under the e-stop; after the clear the operator drives again
        with bus.lock:
            t_clear = max(m.stamp_ns for _, m in bus.states if m.estop) * 1e-9
        rows = enc.between(t_e, t_clear)
        travel_mm = float(np.abs(rows[:, 1:] - enc.at(t_e)).max() * 1e3)
    print(f"stop distance from {V_DRIVE} m/s: {stop_mm:.2f} mm; travel under a {rate_hz:.0f} Hz reset stream "
          f"until the clear {t_clear - t_e:.2f} s later: {travel_mm:.2f} mm")  # fmt: skip
    assert rate_hz > 300, rate_hz
    assert t_clear - t_e > REST_HOLD_S - 0.02  # held at least until at rest for 0.2 s (state stamps 20 ms apart)
    assert travel_mm <= 1.1 * stop_mm + 0.020 * V_DRIVE * 1e3
    reset_until_clear(bus)
    _release(bus)


HOLDER = """
import sys, time
from controller.runtime.supervisor import REST_HOLD_S
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session
s = open_session(BusOptions(prefix=sys.argv[1], connect=(sys.argv[2],)), "console")
pub = s.declare_publisher(P.key(sys.argv[1], "console/lease"))
time.sleep(0.3)
for k in range(3):
    pub.put(P.encode(P.Lease(sender="dead-holder", seq=k, stamp_ns=time.monotonic_ns(), action="take",
                             duration_s=60.0, token="d" * 32)))
    time.sleep(0.05)
print("holding", flush=True)
time.sleep(600)
"""


def test_a_killed_holder_blocks_a_reset_for_at_most_a_second(system):
    bus, intruder, _, port, prefix, _, _ = system
    intruder.send("controller/estop", P.EStop(**intruder.header(), reason="before the holder died"))
    bus.wait_for(lambda s: s.estop, 2.0)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, prefix, f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "holding"
        bus.wait_for(lambda s: s.authority == "dead-holder", 2.0)  # it asked for 60 s
        holder.kill()
        t_kill = time.monotonic()
        holder.wait()
        bus.wait_for(lambda s: s.authority == "", 1.5)
        free_s = time.monotonic() - t_kill
        cli = subprocess.run(
            [sys.executable, "-m", "controller.cli", "reset", "--prefix", prefix, "--connect", f"tcp/127.0.0.1:{port}"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert cli.returncode == 0, cli.stderr
        assert not bus.latest().estop
        print(f"the lease was free {free_s:.2f} s after the holder's kill -9")
    finally:
        holder.kill()


def test_one_reset_after_a_rig_stall_longer_than_the_timeout(system):
    """The rig process stopped (SIGSTOP) for 0.3 s while driving: rig_lost latches; once the rig
    is back and at rest, the holder's first reset clears it, and the rig refuses nothing."""
    import signal

    bus, _, _, _, _, home_x, rig = system
    with Operator(bus, _toward_home(bus, home_x)):
        time.sleep(1.0)
        rig.send_signal(signal.SIGSTOP)
        time.sleep(0.3)
        rig.send_signal(signal.SIGCONT)
        s = bus.wait_for(lambda s: s.estop, 2.0)
        assert s.estop_reason.startswith("rig_lost"), s.estop_reason
        bus.wait_for(lambda s: s.rig_connected, 2.0)
        time.sleep(0.5)  # at rest for 0.2 s by the encoders
        reset = P.Reset(**bus.auth())
        bus.send("controller/reset", reset)
        s = bus.wait_for(lambda s: s.reset_verdict is not None and s.reset_verdict.seq == reset.seq, 2.0)
        assert s.reset_verdict.result == "cleared", s.reset_verdict
        time.sleep(0.3)
        s = bus.latest()
        assert not s.estop, s.estop_reason
    _release(bus)
