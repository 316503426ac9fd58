"""``flexteleop up``: start the simulated rig, the controller and the console on one bus.

The children are ``flexteleop controller --plant inprocess`` (the simulated rig runs inside the
controller's process, through the plant seam: one 1 kHz loop instead of two, no setpoint and
measurement on the bus, about half the CPU) and ``flexteleop console`` (and ``flexteleop
record FILE`` with ``--record``) with the same bus options; with ``--rig-process`` the rig is its
own process on the bus (``flexteleop rigsim``), the topology of a real rig. The console's URL
is printed once it serves. Ctrl-C or SIGTERM stops them all: SIGTERM first, SIGKILL for any
child still alive 1.5 s later, so everything is gone within 2 s and no orphan is left. When one
child ends by itself, ``up`` says which and how (its exit code or the signal that killed it), and
stops the others. The controller gets a CPU to itself (:mod:`controller.runtime.placement`;
``--no-pin`` leaves it to the OS).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time

from controller.runtime.placement import plan
from controller.runtime.processes import stop_all
from controller.wire.bus import BusOptions
from rigsim.errors import ConfigError

STOP_GRACE_S = 1.5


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


def run_up(args: argparse.Namespace) -> int:
    check_bus_args(args)
    base = [sys.executable, "-m", "controller.cli"]
    rig = ["--rig", args.rig] if args.rig else []
    bus = _bus_args(args, listener=False)
    stop = {"flag": False}

    def _stop(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    place = plan(enabled=not args.no_pin)
    others = place.preexec("other")
    rt = ["--no-realtime"] if args.no_realtime else []
    plant = ["--plant", "bus" if args.rig_process else "inprocess"]
    children = [
        subprocess.Popen(
            [*base, "controller", *rig, "--clock", args.clock, *plant, *rt, *_bus_args(args, listener=True)],
            preexec_fn=place.preexec("controller"),
        ),
    ]
    labels = ["the controller"]
    if args.rig_process:
        children.append(subprocess.Popen([*base, "rigsim", *rig, *rt, *bus], preexec_fn=others))
        labels.append("the simulated rig")
    if args.record:
        children.append(subprocess.Popen([*base, "record", args.record, *bus], preexec_fn=others))
        labels.append("the recorder")
    names = ("controller, simulated rig process" if args.rig_process else "controller with the simulated rig") + (
        ", recorder" if args.record else ""
    )
    if args.secure:
        names += f" over the secure bus ({args.secure})"
    if not args.no_console:
        children.append(
            subprocess.Popen([sys.executable, "-m", "console", "--port", str(args.port), *bus], preexec_fn=others)
        )
        labels.append("the console")
        print(
            f"flexteleop up: {names} and console on {args.prefix}; console at http://127.0.0.1:{args.port}",
            flush=True,
        )
    else:
        print(
            f"flexteleop up: {names} on {args.prefix} (pids {', '.join(str(c.pid) for c in children)}); "
            "drive with 'flexteleop drive --vx 0.05 --duration 1', watch with 'flexteleop status'",
            flush=True,
        )
    t0 = time.monotonic()
    rc = 0
    try:
        while not stop["flag"]:
            ended = [(label, c) for label, c in zip(labels, children, strict=True) if c.poll() is not None]
            if ended:
                label, child = ended[0]
                rc = child.returncode if child.returncode > 0 else 1
                print(
                    f"flexteleop up: {label} (pid {child.pid}) {ended_how(child.returncode)}; stopping the others",
                    file=sys.stderr,
                    flush=True,
                )
                break
            if args.duration is not None and time.monotonic() - t0 >= args.duration:
                break
            time.sleep(0.05)
    finally:
        stop_all(children, STOP_GRACE_S)
    print("flexteleop up: stopped", flush=True)
    return rc
