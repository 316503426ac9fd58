"""Command-line tools on the bus: ``status``, ``drive``, ``estop``, ``reset``."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from controller import protocol as P
from controller.bus import BusOptions, new_sender_id, open_session


def _status(session, opts: BusOptions, args: argparse.Namespace) -> int:
    got: list[P.ControllerState] = []
    ready = threading.Event()

    def on_state(sample) -> None:
        try:
            got.append(P.decode(bytes(sample.payload.to_bytes()), P.ControllerState))  # type: ignore[arg-type]
            ready.set()
        except P.ProtocolError:
            pass

    sub = session.declare_subscriber(P.key(opts.prefix, "controller/state"), on_state)
    ok = ready.wait(args.timeout)
    sub.undeclare()
    if not ok:
        print(f"flexteleop status: no controller state on {opts.prefix} within {args.timeout:g} s", file=sys.stderr)
        return 1
    s = got[-1]
    summary = {
        "mode": s.mode,
        "estop": s.estop,
        "estop_reason": s.estop_reason,
        "stale_input": s.stale_input,
        "rig_connected": s.rig_connected,
        "authority": s.authority,
        "ee_measured": list(s.ee_measured),
        "ee_desired": list(s.y_desired),
        "step_us_p50": s.timing.p50_us,
        "period_error_us_p99": s.timing.period_error_p99_us,
        "step_us_p99": s.timing.p99_us,
        "overruns": s.timing.overruns,
        "dropped": s.dropped,
        "b_pi": s.b_pi,
        "critical_distance_m": s.critical_distance_m,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in summary.items():
            print(f"  {k:<20} {v}")
    return 0


def _drive(session, opts: BusOptions, args: argparse.Namespace) -> int:
    sender = new_sender_id("drive")
    pub_lease = session.declare_publisher(P.key(opts.prefix, "console/lease"))
    pub_cmd = session.declare_publisher(P.key(opts.prefix, "console/cmd"))
    period = 1.0 / args.rate
    n = int(round(args.duration / period))
    velocity = (args.vx, args.vy, args.omega)
    try:
        for k in range(n + 1):
            if k % max(1, int(0.2 / period)) == 0:
                pub_lease.put(
                    P.encode(P.Lease(sender=sender, seq=k, stamp_ns=time.monotonic_ns(), action="take", duration_s=0.5))
                )
            v = velocity if k < n else (0.0, 0.0, 0.0)
            # declared a gamepad source: the controller's 1.4 Hz input filter turns the steps at
            # the start and the end into a smooth ramp (a raw step makes the flexible inversion
            # demand actuator speeds that the limit checker refuses)
            pub_cmd.put(
                P.encode(
                    P.OperatorCommand(
                        sender=sender, seq=k, stamp_ns=time.monotonic_ns(), velocity=v, source="gamepad", deadman=True
                    )
                )
            )
            time.sleep(period)
        pub_lease.put(
            P.encode(P.Lease(sender=sender, seq=n + 1, stamp_ns=time.monotonic_ns(), action="release", duration_s=0.0))
        )
    finally:
        pub_lease.undeclare()
        pub_cmd.undeclare()
    return 0


def _signal(session, opts: BusOptions, args: argparse.Namespace, name: str) -> int:
    pub = session.declare_publisher(P.key(opts.prefix, f"controller/{name}"))
    sender = new_sender_id(name)
    time.sleep(0.3)  # let the route to the controller establish
    msg = (
        P.EStop(sender=sender, seq=0, stamp_ns=time.monotonic_ns(), reason=args.reason[:512])
        if name == "estop"
        else P.Reset(sender=sender, seq=0, stamp_ns=time.monotonic_ns())
    )
    for _ in range(3):  # a few repeats: same seq, acted on once
        pub.put(P.encode(msg))
        time.sleep(0.02)
    pub.undeclare()
    return 0


def run_tool(command: str, args: argparse.Namespace, opts: BusOptions) -> int:
    session = open_session(opts, listener=False)
    try:
        time.sleep(0.2)  # discovery of the controller's listener
        if command == "status":
            return _status(session, opts, args)
        if command == "drive":
            return _drive(session, opts, args)
        return _signal(session, opts, args, command)
    finally:
        session.close()
