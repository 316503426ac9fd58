"""Command-line tools on the bus: ``status``, ``drive``, ``estop``, ``reset``.

``drive`` and ``reset`` take the operator lease with a token of their own (a reset is accepted
only from the lease holder: :mod:`controller.runtime.authority`); ``estop`` and ``reset`` wait for the
controller's state to show that they acted and exit 1, saying why, when it does not.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import threading
import time
from typing import Literal

from controller.wire import protocol as P
from controller.wire.bus import BusOptions, new_sender_id, open_session


class _StateWatch:
    """The newest controller state, received in Zenoh's thread."""

    def __init__(self, session, opts: BusOptions) -> None:
        self.state: P.ControllerState | None = None
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(P.key(opts.prefix, "controller/state"), self._on_state)

    def _on_state(self, sample) -> None:
        try:
            msg = P.decode(bytes(sample.payload.to_bytes()), P.ControllerState)
        except P.ProtocolError:
            return
        with self._cond:
            self.state = msg
            self._cond.notify_all()

    def wait(self, predicate, timeout_s: float) -> P.ControllerState | None:
        """The first state (from now on) for which ``predicate`` holds, None after ``timeout_s``."""
        t_end = time.monotonic() + timeout_s
        with self._cond:
            self.state = None
            while True:
                if self.state is not None and predicate(self.state):
                    return self.state
                left = t_end - time.monotonic()
                if left <= 0 or not self._cond.wait(left):
                    return None

    def close(self) -> None:
        self._sub.undeclare()


def _status(session, opts: BusOptions, args: argparse.Namespace) -> int:
    watch = _StateWatch(session, opts)
    s = watch.wait(lambda s: True, args.timeout)
    watch.close()
    if s is None:
        print(f"flexteleop status: no controller state on {opts.prefix} within {args.timeout:g} s", file=sys.stderr)
        return 1
    summary = {
        "mode": s.mode,
        "estop": s.estop,
        "estop_reason": s.estop_reason,
        "status": s.status,
        "status_detail": s.status_detail,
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


def _lease(
    sender: str, seq: int, token: str, action: Literal["take", "release"] = "take", duration_s: float = 0.5
) -> bytes:
    return P.encode(
        P.Lease(sender=sender, seq=seq, stamp_ns=time.monotonic_ns(), action=action, duration_s=duration_s, token=token)
    )


def _drive(session, opts: BusOptions, args: argparse.Namespace) -> int:
    sender, token = new_sender_id("drive"), secrets.token_hex(16)
    pub_lease = session.declare_publisher(P.key(opts.prefix, "console/lease"))
    pub_cmd = session.declare_publisher(P.key(opts.prefix, "console/cmd"))
    period = 1.0 / args.rate
    n = int(round(args.duration / period))
    velocity = (args.vx, args.vy, args.omega)
    try:
        for k in range(n + 1):
            if k % max(1, int(0.2 / period)) == 0:
                pub_lease.put(_lease(sender, k, token))
            v = velocity if k < n else (0.0, 0.0, 0.0)
            # declared a gamepad source: the controller's 1.4 Hz input filter turns the steps at
            # the start and the end into a smooth ramp (a raw step makes the flexible inversion
            # demand actuator speeds that the limit checker refuses)
            cmd = P.OperatorCommand(
                sender=sender,
                seq=k,
                stamp_ns=time.monotonic_ns(),
                velocity=v,
                source="gamepad",
                deadman=True,
                token=token,
            )
            pub_cmd.put(P.encode(cmd))
            time.sleep(period)
        pub_lease.put(_lease(sender, n + 1, token, "release", 0.0))
    finally:
        pub_lease.undeclare()
        pub_cmd.undeclare()
    return 0


def _estop(session, opts: BusOptions, args: argparse.Namespace) -> int:
    watch = _StateWatch(session, opts)
    pub = session.declare_publisher(P.key(opts.prefix, "controller/estop"))
    try:
        msg = P.encode(
            P.EStop(sender=new_sender_id("estop"), seq=0, stamp_ns=time.monotonic_ns(), reason=args.reason[:512])
        )
        for _ in range(3):  # a few repeats: same sender and seq, acted on once
            pub.put(msg)
            time.sleep(0.02)
        if watch.wait(lambda s: s.estop, args.timeout) is None:
            print(
                f"flexteleop estop: no controller on {opts.prefix} showed the e-stop within {args.timeout:g} s",
                file=sys.stderr,
            )
            return 1
        return 0
    finally:
        pub.undeclare()
        watch.close()


RESET_RETRY_S = 0.1  # [s] between two resets while the robot comes to rest (a new seq each)
RETRIED = ("too_soon", "moving")  # the controller's verdicts that a wait can change


def _reset(session, opts: BusOptions, args: argparse.Namespace) -> int:
    """Take the lease (refused while someone else operates), reset, release. The controller
    clears the e-stop only with the robot measured at rest (its verdict in the state,
    ``reset_verdict``): while it says ``too_soon`` or ``moving`` this asks again every
    :data:`RESET_RETRY_S` until ``--timeout``, then says why the e-stop still holds."""
    watch = _StateWatch(session, opts)
    sender, token = new_sender_id("reset"), secrets.token_hex(16)
    pub_lease = session.declare_publisher(P.key(opts.prefix, "console/lease"))
    pub = session.declare_publisher(P.key(opts.prefix, "controller/reset"))
    try:
        pub_lease.put(_lease(sender, 0, token, duration_s=1.0))
        if watch.wait(lambda s: s.authority == sender, 1.0) is None:
            last = watch.state  # the newest state seen while waiting, if any
            who = f"{last.authority or 'nobody'} holds the lease" if last is not None else "no controller state"
            print(f"flexteleop reset: refused: {who} (only the lease holder may reset)", file=sys.stderr)
            return 1
        t_end = time.monotonic() + args.timeout
        seq, verdict = 0, None
        while True:
            pub_lease.put(_lease(sender, seq + 1, token, duration_s=1.0))  # renewed while waiting
            msg = P.encode(P.Reset(sender=sender, seq=seq, stamp_ns=time.monotonic_ns(), token=token))
            for _ in range(3):  # repeats of one seq act once
                pub.put(msg)
                time.sleep(0.01)
            answered = watch.wait(
                lambda s, k=seq: (
                    s.reset_verdict is not None and (s.reset_verdict.sender, s.reset_verdict.seq) == (sender, k)
                ),
                max(0.05, min(0.5, t_end - time.monotonic())),
            )
            if answered is not None and answered.reset_verdict is not None:
                verdict = answered.reset_verdict
                if verdict.result in ("cleared", "not_latched"):
                    return 0
            if time.monotonic() >= t_end or (verdict is not None and verdict.result not in RETRIED):
                break
            seq += 1
            time.sleep(RESET_RETRY_S)
        why = f"{verdict.result}: {verdict.detail}" if verdict is not None else "no answer from the controller"
        print(f"flexteleop reset: the e-stop still holds ({why})", file=sys.stderr)
        return 1
    finally:
        pub_lease.put(_lease(sender, 10**9, token, "release", 0.0))
        pub_lease.undeclare()
        pub.undeclare()
        watch.close()


def run_tool(command: str, args: argparse.Namespace, opts: BusOptions) -> int:
    # drive and reset act as an operator (they take the lease); status and estop only watch and stop
    wait_s = getattr(args, "timeout", 3.0)  # a secure session waits this long for the controller
    session = open_session(opts, "console" if command in ("drive", "reset") else "tool", wait_s)
    try:
        time.sleep(0.2)  # discovery of the controller's listener
        if command == "status":
            return _status(session, opts, args)
        if command == "drive":
            return _drive(session, opts, args)
        return _estop(session, opts, args) if command == "estop" else _reset(session, opts, args)
    finally:
        session.close()
