"""Real processes on a real Zenoh bus for the tests: a free port, a controller (listening) and a
simulated rig (connecting), stopped with SIGTERM and killed if they hang; the test's own bus
session (:class:`Bus`)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time

import zenoh

from controller.runtime.processes import stop_all
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(kind: str, port: int, prefix: str, *extra: str, secure: str | None = None) -> subprocess.Popen:
    """``flexteleop <kind>`` on ``tcp/127.0.0.1:<port>``: the controller listens, others connect;
    with ``secure`` (a certificate directory) on the secure bus, ``tls/127.0.0.1:<port>``."""
    proto = "tls" if secure else "tcp"
    bus = ["--prefix", prefix] + (
        ["--listen", f"{proto}/127.0.0.1:{port}"]
        if kind == "controller"
        else ["--connect", f"{proto}/127.0.0.1:{port}"]
    )
    if secure:
        bus += ["--secure", secure]
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", kind, *bus, *extra], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


TOKEN = "test-console-lease-token"  # the test console's lease token


class Bus:
    """This test's own session: records controller states, sends operator messages; with
    ``listen`` it also listens there (``listen_port``) for processes to connect to it directly."""

    def __init__(
        self,
        endpoint: str,
        prefix: str,
        listen: str | None = None,
        *,
        secure: str | None = None,
        role: str = "console",
        sender: str = "test-console",
    ) -> None:
        self.opts = BusOptions(prefix=prefix, connect=(endpoint,), listen=(listen,) if listen else (), secure=secure)
        self.listen_port = int(listen.rsplit(":", 1)[1]) if listen else None
        self.session = open_session(self.opts, role, wait_s=120.0 if secure else None)
        self.sender = sender
        self.states: list[tuple[float, P.ControllerState]] = []
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(P.key(prefix, "controller/state"), self._on_state)
        self.pub = {
            n: self.session.declare_publisher(P.key(prefix, n))
            for n in ("console/cmd", "console/hands", "console/lease", "controller/estop", "controller/reset")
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
        return {"sender": self.sender, "seq": self.seq, "stamp_ns": time.monotonic_ns()}

    def auth(self) -> dict:
        """The header plus this console's lease token (commands, hands, lease, reset, params)."""
        return {**self.header(), "token": TOKEN}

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


class Operator:
    """A test console driving in a thread: its lease renewed and a command sent every 20 ms;
    ``velocity`` may be changed while it runs."""

    def __init__(self, bus: Bus, velocity: tuple[float, float, float]) -> None:
        self.bus, self.velocity = bus, velocity
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.bus.send("console/lease", P.Lease(**self.bus.auth(), action="take", duration_s=0.5))
            cmd = P.OperatorCommand(**self.bus.auth(), velocity=self.velocity, source="gamepad", deadman=True)
            self.bus.send("console/cmd", cmd)
            time.sleep(0.02)

    def __enter__(self) -> Operator:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def reset_until_clear(bus: Bus, timeout: float = 4.0) -> None:
    """The test console's resets (with the lease) every 50 ms until the e-stop clears: it holds
    at least 0.1 s and until the robot is measured at rest for 0.2 s."""
    t_end = time.monotonic() + timeout
    while bus.latest().estop:
        assert time.monotonic() < t_end, f"the e-stop did not clear: {bus.latest().reset_verdict}"
        bus.send("console/lease", P.Lease(**bus.auth(), action="take", duration_s=0.5))
        bus.send("controller/reset", P.Reset(**bus.auth()))
        time.sleep(0.05)


stop = stop_all  # the tests end their processes as flexteleop does


def wait_for_page(port: int, timeout: float) -> None:
    """Until the web page on ``port`` answers 200 (raises AssertionError after ``timeout`` [s])."""
    import urllib.request

    t_end = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=2.0) as r:
                assert r.status == 200
                return
        except OSError:
            assert time.monotonic() < t_end, f"no page on port {port} within {timeout} s"
            time.sleep(0.5)


@contextlib.contextmanager
def controller_and_rig(*controller_args: str):
    """(port, prefix) of a running controller + simulated rig pair."""
    port = free_port()
    prefix = f"flexteleop/test{port}"
    procs = [spawn("controller", port, prefix, *controller_args), spawn("rigsim", port, prefix)]
    try:
        yield port, prefix
    finally:
        stop(procs)


@contextlib.contextmanager
def running_system(*controller_args: str):
    """(bus, port, prefix): a controller + simulated rig pair with this test's bus session on
    it, once the controller shows the rig connected (the first start of a session compiles the
    kernels: up to 600 s)."""
    with controller_and_rig(*controller_args) as (port, prefix):
        bus = Bus(f"tcp/127.0.0.1:{port}", prefix)
        try:
            bus.wait_for(lambda s: s.rig_connected, timeout=600.0)
            yield bus, port, prefix
        finally:
            bus.close()


class LinkProxy:
    """A TCP link between two endpoints of this machine that a test can cut and restore: it
    listens on ``port`` and forwards each connection to ``target_port``. :meth:`cut` closes
    every forwarded connection and refuses new ones (a cable pulled: both ends see the link
    drop); :meth:`restore` accepts again."""

    def __init__(self, target_port: int) -> None:
        self.port = free_port()
        self.target_port = target_port
        self._open = threading.Event()
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._stop = False
        self._listener = socket.create_server(("127.0.0.1", self.port), reuse_port=False)
        self._listener.settimeout(0.05)
        self._open.set()
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while not self._stop:
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if not self._open.is_set():
                client.close()  # cut: the dialler is refused at once
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=1.0)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        self._open.clear()
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            c.close()

    def restore(self) -> None:
        self._open.set()

    def close(self) -> None:
        self._stop = True
        self.cut()
        self._listener.close()
