"""The secure bus with real processes (issue 15, items 6 and 7): certificates from ``flexteleop
certs``, a controller and a simulated rig over mutual TLS with the hub's access control, this
test's sessions holding each role's certificate (or none), the command-line tools, and a
remote operator whose link is cut and restored mid-motion."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest
import zenoh
from processes import Bus, LinkProxy, free_port, spawn, stop, wait_for_page

from console.link import ConsoleLink
from controller.wire import protocol as P
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow

START_S = 600.0  # the first start of a session compiles the kernels


def _cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("bus") / "certs"
    made = _cli("certs", str(d))
    assert made.returncode == 0, made.stderr
    return str(d)


@pytest.fixture(scope="module")
def secure_rig(certs):
    """(operator bus, port, prefix): a controller and a rig process over mTLS; the operator is
    this test's session with the console certificate."""
    port = free_port()
    prefix = f"flexteleop/secure{port}"
    procs = [
        spawn("controller", port, prefix, secure=certs),
        spawn("rigsim", port, prefix, secure=certs),
    ]
    try:
        bus = Bus(f"tls/127.0.0.1:{port}", prefix, secure=certs)
        try:
            bus.wait_for(lambda s: s.rig_connected, timeout=START_S)
            yield bus, port, prefix
        finally:
            bus.close()
    finally:
        stop(procs)


class Seen:
    """Every sample under ``prefix`` that a session receives."""

    def __init__(self, session, prefix: str) -> None:
        self.keys: list[str] = []
        self.last: dict[str, bytes] = {}  # the newest payload per key
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(f"{prefix}/**", self._on)

    def _on(self, sample) -> None:
        with self.lock:
            self.keys.append(str(sample.key_expr))
            self.last[str(sample.key_expr)] = bytes(sample.payload.to_bytes())

    def count(self, name: str | None = None) -> int:
        with self.lock:
            return len(self.keys) if name is None else sum(k.endswith(name) for k in self.keys)


def _drive(bus: Bus, vx: float, seconds: float) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send("console/cmd", P.OperatorCommand(**bus.auth(), velocity=(vx, 0.0, 0.0), source="gamepad",
                                                  deadman=True))  # fmt: skip
        time.sleep(0.01)
    bus.send("console/lease", P.Lease(**bus.auth(), action="release", duration_s=0.0))


def test_a_session_without_a_certificate_reads_and_writes_nothing(secure_rig, certs):
    """A peer that dials the controller with the authority's CA but no certificate of its own,
    and one that speaks plain TCP: neither receives a sample, and neither's e-stop acts."""
    bus, port, prefix = secure_rig
    sessions = []
    for proto, tls in (("tls", True), ("tcp", False)):
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')  # a peer keeps dialling in the background: it never raises
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", "[]")
        conf.insert_json5("connect/endpoints", json.dumps([f"{proto}/127.0.0.1:{port}"]))
        if tls:
            conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(f"{certs}/ca.pem"))
        s = zenoh.open(conf)
        sessions.append((s, Seen(s, prefix)))
    try:
        time.sleep(1.0)
        for s, _ in sessions:
            s.put(P.key(prefix, "controller/estop"), P.encode(P.EStop(sender="no-cert", seq=1, stamp_ns=1, reason="x")))
        time.sleep(1.0)
        # 50 states and 1000 measurements a second went by meanwhile (its own e-stop it sees locally)
        assert [seen.count() - seen.count("controller/estop") for _, seen in sessions] == [0, 0]
        assert not bus.latest().estop
    finally:
        for s, _ in sessions:
            s.close()


def test_the_operator_drives_the_robot_over_mtls(secure_rig):
    bus, _, _ = secure_rig
    x0 = bus.latest().y_desired[0]
    _drive(bus, 0.02, 1.0)
    s = bus.wait_for(lambda s: abs(s.y_desired[0] - x0) > 0.01, timeout=3.0)
    assert not s.estop and s.rig_connected


def test_a_console_certificate_cannot_publish_setpoints(secure_rig):
    """On the plain bus the rig would drop such a setpoint as foreign and the controller would
    e-stop (test_rig_obeys_one_controller.py); here it never reaches the rig."""
    bus, _, prefix = secure_rig
    meas = Seen(bus.session, prefix)
    pub = bus.session.declare_publisher(P.key(prefix, "controller/setpoint"))
    rest = bus.latest()
    try:
        for k in range(200):
            head = {"sender": "intruder", "seq": k, "stamp_ns": time.monotonic_ns()}
            sp = P.ActuatorSetpoint(
                **head, position=(0.1, 0.1, 0.0), velocity=(0.0, 0.0, 0.0), token="intruder-0123456789"
            )
            pub.put(P.encode(sp))
            time.sleep(0.002)
        time.sleep(0.3)
    finally:
        pub.undeclare()
    measured = [s for s in bus.states if s[1].seq > rest.seq]
    assert meas.count("rig/measurement") > 100  # the console certificate still watches the rig
    with meas.lock:
        last = P.decode(meas.last[P.key(prefix, "rig/measurement")], P.RigMeasurement)
    assert last.foreign_setpoints == 0  # the rig never saw one of the 200
    assert measured and not any(st.estop for _, st in measured)
    assert all(st.rig_connected for _, st in measured)


def test_parameters_answer_an_operator_not_a_tool(secure_rig, certs):
    """The console's parameter panel (a query of controller/params) over the secure bus; the
    same query with a tool certificate gets no answer (the hub drops it)."""
    _, port, prefix = secure_rig
    endpoint = f"tls/127.0.0.1:{port}"
    link = ConsoleLink(BusOptions(prefix=prefix, connect=(endpoint,), secure=certs))
    tool = Bus(endpoint, prefix, secure=certs, role="tool", sender="test-tool")
    try:
        reply = link.params("get")
        assert reply is not None and reply.ok and "avoidance.rho_m" in reply.values
        req = P.ParamsRequest(sender="test-tool", seq=1, stamp_ns=time.monotonic_ns(), op="get", values={})
        answers = list(tool.session.get(P.key(prefix, "controller/params"), payload=P.encode(req), timeout=1.0))
        assert [a for a in answers if a.ok is not None] == []
    finally:
        tool.close()
        link.close()


def test_a_tool_certificate_watches_and_stops_but_cannot_command(secure_rig, certs):
    bus, port, prefix = secure_rig
    tool = Bus(f"tls/127.0.0.1:{port}", prefix, secure=certs, role="tool", sender="test-tool")
    try:
        seen = Seen(tool.session, prefix)
        x0 = bus.latest().y_desired[0]
        _drive(tool, 0.02, 1.0)  # the tool's lease and commands: dropped by the hub
        time.sleep(0.3)
        s = bus.latest()
        assert s.authority == "" and abs(s.y_desired[0] - x0) < 1e-4
        assert seen.count("controller/state") > 20
        status = _cli("status", "--json", "--prefix", prefix, "--connect", f"tls/127.0.0.1:{port}", "--secure", certs)
        assert status.returncode == 0, status.stderr
        assert json.loads(status.stdout)["estop"] is False
        # ... and its e-stop acts (every e-stop acts)
        estop = _cli("estop", "--reason", "tool certificate", "--prefix", prefix,
                     "--connect", f"tls/127.0.0.1:{port}", "--secure", certs)  # fmt: skip
        assert estop.returncode == 0, estop.stderr
        assert "tool certificate" in bus.wait_for(lambda s: s.estop, 2.0).estop_reason
    finally:
        tool.close()


def test_a_tool_without_a_controller_to_reach_says_so(certs):
    port = free_port()
    t0 = time.monotonic()
    status = _cli("status", "--timeout", "1", "--connect", f"tls/127.0.0.1:{port}", "--secure", certs)
    assert status.returncode == 2 and "did not open" in status.stderr and "certificates" in status.stderr
    assert time.monotonic() - t0 < 30.0


def test_a_remote_operator_link_cut_mid_motion_stops_smoothly_and_reconnects(certs):
    """The console's bus side (:class:`console.link.ConsoleLink`, what ``flexteleop console
    --connect tls/HOST:PORT --secure DIR`` runs) reaches the controller through a link that is
    cut mid-motion for 1.5 s and restored: the controller stops the robot on its watchdog
    (stale input, no e-stop) with a continuous desired path, and the operator's link reconnects
    by itself and drives again."""
    port = free_port()
    prefix = f"flexteleop/remote{port}"
    controller = spawn("controller", port, prefix, "--plant", "inprocess", secure=certs)
    proxy = LinkProxy(port)
    watch = None
    link = None
    try:
        watch = Bus(f"tls/127.0.0.1:{port}", prefix, secure=certs, role="tool", sender="test-watch")
        watch.wait_for(lambda s: s.rig_connected, timeout=START_S)
        link = ConsoleLink(BusOptions(prefix=prefix, connect=(f"tls/127.0.0.1:{proxy.port}",), secure=certs))
        link.set_operating(True)
        link.set_command((0.02, 0.0, 0.0), "gamepad", True)
        moving = watch.wait_for(lambda s: s.authority == link.sender and not s.stale_input, timeout=5.0)
        time.sleep(0.5)
        t_cut = time.monotonic()
        proxy.cut()
        stopped = watch.wait_for(lambda s: s.stale_input, timeout=2.0)
        time.sleep(1.5)
        during = [(t, s) for t, s in watch.states if t_cut <= t]
        proxy.restore()
        again = watch.wait_for(lambda s: s.authority == link.sender and not s.stale_input, timeout=10.0)
        x_resume = again.y_desired[0]
        watch.wait_for(lambda s: s.y_desired[0] > x_resume + 0.005, timeout=5.0)
        link.set_operating(False)
        assert moving.seq < stopped.seq
        assert not any(s.estop for _, s in watch.states)
        # the stop is the watchdog's ramp, not a jump: the desired EE moves at most the commanded
        # 0.02 m/s between two states, and comes to rest
        xs = [s.y_desired[0] for _, s in during]
        # per period of the controller's own count (a state's stamp is wall time: the periods
        # after an overrun are caught up back to back)
        ts = [s.timing.periods * 1e-3 for _, s in during]
        speeds = [abs(b - a) / (t1 - t0) for a, b, t0, t1 in zip(xs, xs[1:], ts, ts[1:], strict=False)]
        assert max(speeds) <= 0.02 * 1.05  # the filtered command never exceeds what was asked
        assert abs(xs[-1] - xs[-10]) < 1e-4  # at rest before the link came back
    finally:
        if link is not None:
            link.close()
        if watch is not None:
            watch.close()
        proxy.close()
        stop([controller])


def test_up_secure_runs_every_process_over_mtls(certs, tmp_path):
    """``flexteleop up --secure DIR --rig-process --record FILE``: controller, rig process,
    recorder and console each with its role's certificate; the console serves its page, the
    tools reach the controller, the recording holds the bus's traffic."""
    port, web = free_port(), free_port()
    prefix = f"flexteleop/up{port}"
    endpoint = f"tls/127.0.0.1:{port}"
    rec = tmp_path / "secure.mcap"
    up = subprocess.Popen(
        [sys.executable, "-m", "controller.cli", "up", "--secure", certs, "--listen", endpoint, "--prefix", prefix,
         "--port", str(web), "--rig-process", "--record", str(rec), "--no-pin"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        t_end = time.monotonic() + START_S
        while time.monotonic() < t_end:
            st = _cli(
                "status", "--json", "--timeout", "2", "--prefix", prefix, "--connect", endpoint, "--secure", certs
            )
            if st.returncode == 0 and json.loads(st.stdout)["rig_connected"]:
                break
            assert up.poll() is None, up.stderr.read() if up.stderr else ""
            time.sleep(0.5)
        else:
            raise AssertionError("the secure system did not come up")
        drive = _cli("drive", "--vx", "0.01", "--duration", "0.5", "--prefix", prefix, "--connect", endpoint,
                     "--secure", certs)  # fmt: skip
        assert drive.returncode == 0, drive.stderr
        wait_for_page(web, 30.0)  # the console's page (its session waited for the controller's hub)
        time.sleep(1.0)
    finally:
        up.send_signal(2)  # SIGINT: up stops its children
        out, err = up.communicate(timeout=30)
    assert up.returncode == 0, err
    assert "stopped" in out
    from controller.offline.recording_file import open_recording

    recording = open_recording(rec)
    assert recording.complete
    assert {"controller/state", "rig/measurement", "console/cmd"} <= {k for k, _, _ in recording.messages()}
