"""Command-line tools on the bus: ``status``, ``drive``, ``estop``, ``reset``, ``params``.

``drive``, ``reset`` and ``params set`` take the operator lease with a token of their own (a reset
is accepted only from the lease holder: :mod:`controller.runtime.authority`); ``estop`` and
``reset`` wait for the controller's state to show that they acted and exit 1, saying why, when it
does not. ``params get`` only asks (no lease: it works while someone else operates).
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


class ParamsToolError(Exception):
    """A ``flexteleop params`` request that cannot go ahead: the message says why (one line)."""


def _ask_params(session, opts: BusOptions, req: P.ParamsRequest, timeout_s: float) -> P.ParamsReply:
    """One query of ``controller/params``; ParamsToolError when nobody answers in ``timeout_s`` [s]."""
    key = P.key(opts.prefix, "controller/params")
    for reply in session.get(key, payload=P.encode(req), timeout=timeout_s):
        if reply.ok is not None:
            try:
                return P.decode(bytes(reply.ok.payload.to_bytes()), P.ParamsReply)
            except P.ProtocolError as exc:
                raise ParamsToolError(f"the controller's reply is not a params_reply: {exc}") from None
    raise ParamsToolError(f"no controller answered on {key} within {timeout_s:g} s")


def _unknown(name: str, known) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else "; 'flexteleop params get' lists them all"
    return f"unknown parameter {name!r}{hint}"


TRUE, FALSE = ("true", "on", "yes", "1"), ("false", "off", "no", "0")


def parse_value(name: str, text: str, spec: P.ParamSpec, current: P.ParamValue | None) -> P.ParamValue:
    """``text`` as the value of parameter ``name`` by its spec's kind: ``float`` a number in
    [minimum, maximum] (the spec's unit), ``floats`` numbers separated by commas or spaces (as
    many as the current value has), ``bool`` true/false (on/off, yes/no, 1/0), ``choice`` one of
    its choices (an integer choice as an int, like the current value). Raises ValueError with
    the reason; the controller checks again (cross-field rules) and answers per field."""
    t = text.strip()
    if spec.kind == "bool":
        if t.lower() in TRUE:
            return True
        if t.lower() in FALSE:
            return False
        raise ValueError(f"{name} is on or off: give true or false, not {text!r}")
    if spec.kind == "choice":
        if t not in spec.choices:
            raise ValueError(f"{name} is one of {', '.join(spec.choices)}, not {text!r}")
        return int(t) if isinstance(current, int) and not isinstance(current, bool) else t
    unit = f" {spec.unit}" if spec.unit else ""
    parts = [p for p in t.replace(",", " ").split() if p] if spec.kind == "floats" else [t]
    try:
        nums = [float(p) for p in parts]
    except ValueError:
        what = "numbers separated by commas" if spec.kind == "floats" else "a number"
        raise ValueError(f"{name} takes {what}{unit}, not {text!r}") from None
    for v in nums:
        if not spec.minimum <= v <= spec.maximum:
            raise ValueError(f"{name}: {v:g} is outside [{spec.minimum:g}, {spec.maximum:g}]{unit}")
    if spec.kind == "floats":
        if isinstance(current, list) and len(nums) != len(current):
            raise ValueError(f"{name} takes {len(current)} numbers (now {_show(current)}), got {len(nums)}")
        return nums
    return nums[0]


def _show(v: P.ParamValue | None) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return ", ".join(f"{x:g}" for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def _params(session, opts: BusOptions, args: argparse.Namespace) -> int:
    """``params get [NAME]``: the values in force (one or all, with units); ``params set NAME
    VALUE``: take the lease (refused while someone else operates, like ``reset``), set, release;
    prints ``NAME: old -> new``. Exit 1 with the reason when refused or invalid."""
    sender = new_sender_id("params")
    try:
        got = _ask_params(session, opts, P.ParamsRequest(sender=sender, seq=0, stamp_ns=time.monotonic_ns(),
                                                         op="get"), args.timeout)  # fmt: skip
        if args.name is not None and args.name not in got.values:
            raise ParamsToolError(_unknown(args.name, got.values))
        if args.action == "get":
            names = [args.name] if args.name is not None else sorted(got.values)
            if args.json:
                print(json.dumps({"values": {n: got.values[n] for n in names},
                                  "units": {n: got.specs[n].unit for n in names if n in got.specs}}))  # fmt: skip
            else:
                width = max(len(n) for n in names)
                for n in names:
                    unit = got.specs[n].unit if n in got.specs else ""
                    print(f"  {n:<{width}}  {_show(got.values[n])}{' ' + unit if unit else ''}")
            return 0
        if args.name is None or args.value is None:
            raise ParamsToolError("set needs a NAME and a VALUE (flexteleop params set NAME VALUE)")
        if args.name not in got.specs:
            raise ParamsToolError(_unknown(args.name, got.specs))
        old = got.values[args.name]
        try:
            value = parse_value(args.name, args.value, got.specs[args.name], old)
        except ValueError as exc:
            raise ParamsToolError(str(exc)) from None
        return _set_param(session, opts, args, sender, value, old)
    except ParamsToolError as exc:
        if args.json:
            print(json.dumps({"ok": False, "error": str(exc)}))
        print(f"flexteleop params: {exc}", file=sys.stderr)
        return 1


def _set_param(session, opts: BusOptions, args, sender: str, value: P.ParamValue, old: P.ParamValue) -> int:
    """The set of :func:`_params` under a lease of its own (taken, then released)."""
    watch = _StateWatch(session, opts)
    token = secrets.token_hex(16)
    pub_lease = session.declare_publisher(P.key(opts.prefix, "console/lease"))
    try:
        pub_lease.put(_lease(sender, 0, token, duration_s=max(1.0, args.timeout)))
        if watch.wait(lambda s: s.authority == sender, 1.0) is None:
            last = watch.state
            who = f"{last.authority or 'nobody'} holds the lease" if last is not None else "no controller state"
            raise ParamsToolError(f"refused: {who} (only the operator sets parameters; wait until they release it)")
        req = P.ParamsRequest(sender=sender, seq=1, stamp_ns=time.monotonic_ns(), op="set",
                              values={args.name: value}, force=args.force, token=token)  # fmt: skip
        reply = _ask_params(session, opts, req, args.timeout)
        new = reply.values.get(args.name)
        if not reply.ok:
            why = "; ".join(f"{k}: {v}" for k, v in reply.errors.items())
            if args.json:
                print(json.dumps({"ok": False, "name": args.name, "errors": dict(reply.errors), "value": new}))
            print(f"flexteleop params: {args.name} not set ({why}); it stays {_show(new)}", file=sys.stderr)
            return 1
        unit = reply.specs[args.name].unit if args.name in reply.specs else ""
        if args.json:
            print(json.dumps({"ok": True, "name": args.name, "old": old, "new": new, "unit": unit}))
        else:
            print(f"  {args.name}: {_show(old)} -> {_show(new)}{' ' + unit if unit else ''}")
        return 0
    finally:
        pub_lease.put(_lease(sender, 10**9, token, "release", 0.0))
        pub_lease.undeclare()
        watch.close()


def run_tool(command: str, args: argparse.Namespace, opts: BusOptions) -> int:
    # drive, reset and params act as an operator (the lease; params queries controller/params, a
    # console's right on the secure bus); status and estop only watch and stop
    wait_s = getattr(args, "timeout", 3.0)  # a secure session waits this long for the controller
    session = open_session(opts, "console" if command in ("drive", "reset", "params") else "tool", wait_s)
    try:
        time.sleep(0.2)  # discovery of the controller's listener
        if command == "status":
            return _status(session, opts, args)
        if command == "drive":
            return _drive(session, opts, args)
        if command == "params":
            return _params(session, opts, args)
        return _estop(session, opts, args) if command == "estop" else _reset(session, opts, args)
    finally:
        session.close()
