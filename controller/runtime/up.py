"""``flexteleop up``: start the simulated rig, the controller and the console on one bus.

The children are ``flexteleop controller --plant inprocess`` (the simulated rig runs inside the
controller's process, through the plant seam: one 1 kHz loop instead of two, no setpoint and
measurement on the bus, about half the CPU) and ``flexteleop console`` (and ``flexteleop
record FILE`` with ``--record``) with the same bus options; with ``--rig-process`` the rig is its
own process on the bus (``flexteleop rigsim``), the topology of a real rig. The console's URL
is printed once it serves. The controller gets a CPU to itself
(:mod:`controller.runtime.placement`; ``--no-pin`` leaves it to the OS).

Nothing is started before everything is checked: the bus options, the ports (the controller's
Zenoh listener and the console's web port: a busy one, e.g. of an ``up`` still running, is named
and ``up`` exits 2 -- the console never moves to another port), and the ``--record`` file
(:func:`controller.runtime.recording.check_writable`).

Nothing is left behind: Ctrl-C or SIGTERM stops every child (SIGTERM first, SIGKILL for any
child still alive 1.5 s later, so everything is gone within 2 s), and each child is started to
die with ``up`` (:func:`controller.runtime.processes.die_with_parent`), so even ``kill -9`` of
``up`` leaves no orphan holding the ports.

When a child ends by itself, ``up`` says which and how (its exit code or the signal that killed
it), and:

- **the recorder**: recording never stops control. ``up`` reports the recording as failed (the
  recorder says why on stderr and on the bus, ``recorder/status``; what it wrote stays
  readable) and keeps the controller and the console running; it exits 1 when it stops.
- **the rig process** (``--rig-process``): a lost rig is an e-stop. The controller latches
  ``rig_lost`` after its rig timeout (0.1 s) and publishes it, to the console and into the
  recording; ``up`` lets it (:data:`RIG_LOST_GRACE_S`) before it stops the others and exits 1.
  It does not keep them running without a rig: ``up`` started the rig and does not restart it,
  so nothing could clear that e-stop; what the operator needs is the reason shown and
  recorded, and the session ended with a message naming the rig.
- **the controller or the console**: the others are stopped at once, ``up`` exits 1 (or the
  child's exit code).
"""

from __future__ import annotations

import argparse
import errno
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

from controller.runtime.placement import plan
from controller.runtime.processes import die_with_parent, stop_all
from controller.wire.bus import DEFAULT_ENDPOINT, BusOptions
from rigsim.errors import ConfigError, FlexTeleopError

STOP_GRACE_S = 1.5  # [s]: SIGTERM to SIGKILL
# [s]: from the rig process's end to stopping the others: the controller's rig timeout (0.1 s,
# controller.runtime.node.RIG_TIMEOUT_S), its next state (20 ms at 50 Hz) and the recorder's
# flush (0.1 s), with room for a loaded machine
RIG_LOST_GRACE_S = 0.5
POLL_S = 0.05  # [s]: how often the children are looked at


def _dial(endpoint: str) -> str:
    """Where a child on this machine dials a listener on ``endpoint``: an any-address listener
    (0.0.0.0, [::]) is dialled on loopback, which the certificates name (``flexteleop certs``)."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    local = {"0.0.0.0": "127.0.0.1", "[::]": "[::1]"}.get(host, host)
    return f"{proto}/{local}:{port}"


def check_bus_args(args: argparse.Namespace) -> None:
    """Refuse what ``up`` cannot hand its children consistently (a clear error, nothing started)."""
    BusOptions.from_args(args)  # --secure with --zenoh-config, ...
    if args.zenoh_config and not args.listen:
        raise ConfigError(
            "--zenoh-config",
            "'up' gives the file to every child: name the controller's endpoint with --listen ENDPOINT "
            "(the others connect to it and listen on a free loopback port; the file's own endpoints are replaced)",
        )


def _bus_args(args: argparse.Namespace, *, listener: bool) -> list[str]:
    """Bus options for one child. ``--listen E`` is where the controller (the ``listener``)
    listens; every other child then connects to E (:func:`_dial`) and, on the plain bus with a
    config file, listens on a free loopback port of its own (not on the file's endpoints, which
    are the controller's). ``--connect`` endpoints go to all."""
    out = ["--prefix", args.prefix, "--mode", args.mode]
    for e in args.listen:
        out += ["--listen", e] if listener else ["--connect", _dial(e)]
    for e in args.connect:
        out += ["--connect", e]
    if args.zenoh_config:
        out += ["--zenoh-config", args.zenoh_config]
        if not listener:
            out += ["--listen", f"{args.listen[0].partition('/')[0]}/127.0.0.1:0"]
    if args.secure:
        out += ["--secure", args.secure]
    return out


def ended_how(returncode: int) -> str:
    """How a child process ended, from its return code (negative: the signal that killed it)."""
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"was killed by {name}"
    return "exited (code 0) before it was told to stop" if returncode == 0 else f"exited with code {returncode}"


class PortsBusy(FlexTeleopError, OSError):
    """Ports ``up`` needs are in use (another ``up`` still running?): nothing was started."""


def _tcp_or_udp(endpoint: str) -> tuple[int, str, int] | None:
    """(socket type, host, port) of a Zenoh ``proto/host:port`` endpoint that listens on an IP
    port (None for another kind, a port 0 or a name that is not one)."""
    proto, _, addr = endpoint.partition("/")
    addr = re.split(r"[?#]", addr, maxsplit=1)[0]
    host, _, port = addr.rpartition(":")
    kind = {"tcp": socket.SOCK_STREAM, "tls": socket.SOCK_STREAM, "ws": socket.SOCK_STREAM,
            "udp": socket.SOCK_DGRAM, "quic": socket.SOCK_DGRAM}.get(proto)  # fmt: skip
    if kind is None or not port.isdigit() or int(port) == 0:
        return None
    return kind, host.strip("[]"), int(port)


def port_in_use(kind: int, host: str, port: int) -> bool:
    """Whether ``host:port`` cannot be bound because another socket holds it (a listener: bound
    as the servers bind, with SO_REUSEADDR, so a port in TIME_WAIT counts as free). A host that
    does not resolve or is not this machine's is not "in use": the child says what it is."""
    try:
        family, _, _, _, sockaddr = socket.getaddrinfo(host or None, port, type=kind)[0]
    except (socket.gaierror, IndexError):
        return False
    with socket.socket(family, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(sockaddr)
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def busy_ports(args: argparse.Namespace) -> list[str]:
    """The ports of this ``up`` that are in use, each with who needs it: the controller's Zenoh
    listeners (``--listen``, else the bus's default) and the console's web port."""
    from controller.wire.secure import SECURE_ENDPOINT

    wanted = [(e, "the controller's bus listener, --listen") for e in args.listen] or [
        (SECURE_ENDPOINT if args.secure else DEFAULT_ENDPOINT, "the controller's bus listener, the default")
    ]
    if not args.no_console and args.port:
        wanted.append((f"tcp/127.0.0.1:{args.port}", "the console's web page, --port"))
    busy = []
    for endpoint, who in wanted:
        where = _tcp_or_udp(endpoint)
        if where is not None and port_in_use(*where):
            busy.append(f"{where[2]} ({endpoint}: {who})")
    return busy


def preflight(args: argparse.Namespace) -> None:
    """Everything ``up`` checks before it starts anything (module doc); a clear error if not."""
    check_bus_args(args)
    busy = busy_ports(args)
    if busy:
        raise PortsBusy(
            f"port{'s' if len(busy) > 1 else ''} in use: {'; '.join(busy)}. Is another 'flexteleop up' "
            "running? Stop it, or give other ports (--listen, --port); nothing was started"
        )
    if args.record:
        from controller.runtime.recording import RecordingError, check_writable

        try:
            check_writable(args.record)
        except RecordingError as exc:
            raise ConfigError("--record", f"{exc}; nothing was started") from None


@dataclass
class _Child:
    role: str  # "controller", "rig", "recorder", "console"
    label: str
    proc: subprocess.Popen


def run_up(args: argparse.Namespace) -> int:
    preflight(args)
    base = [sys.executable, "-m", "controller.cli"]
    rig = ["--rig", args.rig] if args.rig else []
    bus = _bus_args(args, listener=False)
    stop = {"flag": False}

    def _stop(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    place = plan(enabled=not args.no_pin)
    others = die_with_parent(place.preexec("other"))  # Popen from this (main) thread: see die_with_parent
    rt = ["--no-realtime"] if args.no_realtime else []
    plant = ["--plant", "bus" if args.rig_process else "inprocess"]
    children: list[_Child] = []

    def start(role: str, label: str, cmd: list[str], preexec=others) -> None:
        children.append(_Child(role, label, subprocess.Popen(cmd, preexec_fn=preexec)))

    try:
        start(
            "controller",
            "the controller",
            [*base, "controller", *rig, "--clock", args.clock, *plant, *rt, "--log-level", args.log_level,
             *_bus_args(args, listener=True)],  # fmt: skip
            die_with_parent(place.preexec("controller")),
        )
        if args.rig_process:
            start("rig", "the simulated rig", [*base, "rigsim", *rig, *rt, *bus])
        if args.record:
            start("recorder", "the recorder", [*base, "record", args.record, *bus])
        names = ("controller, simulated rig process" if args.rig_process else "controller with the simulated rig") + (
            ", recorder" if args.record else ""
        )
        if args.secure:
            names += f" over the secure bus ({args.secure})"
        if not args.no_console:
            start(
                "console",
                "the console",
                [sys.executable, "-m", "console", "--port", str(args.port), *bus]
                + (["--trust-loopback"] if args.trust_loopback else []),
            )
            print(
                f"flexteleop up: {names} and console on {args.prefix}; console at http://127.0.0.1:{args.port}",
                flush=True,
            )
        else:
            print(
                f"flexteleop up: {names} on {args.prefix} (pids {', '.join(str(c.proc.pid) for c in children)}); "
                "drive with 'flexteleop drive --vx 0.05 --duration 1', watch with 'flexteleop status'",
                flush=True,
            )
        rc, recording_failed = _watch(children, args, stop)
    finally:
        stop_all([c.proc for c in children], STOP_GRACE_S)
    recorder = next((c for c in children if c.role == "recorder"), None)
    if recorder is not None and not recording_failed and recorder.proc.returncode not in (0, -signal.SIGTERM):
        recording_failed = True  # it failed while it finished the file, or hung and was killed
        _say(f"the recorder (pid {recorder.proc.pid}) {ended_how(recorder.proc.returncode)} when it was stopped")
    if recording_failed:
        _say(f"stopped; the recording {args.record} failed (above): it is incomplete, readable up to where it ended")
        rc = rc or 1
    print("flexteleop up: stopped", flush=True)
    return rc


def _say(text: str) -> None:
    print(f"flexteleop up: {text}", file=sys.stderr, flush=True)


def _watch(children: list[_Child], args: argparse.Namespace, stop: dict) -> tuple[int, bool]:
    """Until ``stop``, ``--duration`` or the end of a child that ends the session (module doc):
    (``up``'s exit code so far, whether the recording failed)."""
    t0 = time.monotonic()
    watched = list(children)
    recording_failed = False
    keep = "the controller and the console keep running" if not args.no_console else "the controller keeps running"
    while not stop["flag"]:
        for c in [c for c in watched if c.proc.poll() is not None]:
            watched.remove(c)
            how = ended_how(c.proc.returncode)
            rc = c.proc.returncode if c.proc.returncode > 0 else 1
            if c.role == "recorder":
                recording_failed = True
                _say(f"the recorder (pid {c.proc.pid}) {how}: the recording {args.record} failed; {keep}")
                continue
            if c.role == "rig":
                _say(
                    f"{c.label} (pid {c.proc.pid}) {how}; stopping the others in {RIG_LOST_GRACE_S:g} s "
                    "(the controller latches and publishes rig_lost first)"
                )
                t_end = time.monotonic() + RIG_LOST_GRACE_S
                while not stop["flag"] and time.monotonic() < t_end:
                    time.sleep(POLL_S)
            else:
                _say(f"{c.label} (pid {c.proc.pid}) {how}; stopping the others")
            return rc, recording_failed
        if args.duration is not None and time.monotonic() - t0 >= args.duration:
            break
        time.sleep(POLL_S)
    return 0, recording_failed
