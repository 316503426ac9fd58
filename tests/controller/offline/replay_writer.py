"""Recordings for the replay tests, written with the recorder's own writer (no bus): messages of
the console, the command line, the rig and the controller at chosen receive times."""

from __future__ import annotations

from pathlib import Path

from controller.runtime.recording import RecordingWriter
from controller.wire import protocol as P

PREFIX = "flexteleop/unit"
WALL0_NS = 1_700_000_000_000_000_000  # [ns]: the recorder's wall clock at t = 0
A, B = "console-aaaa", "console-bbbb"  # the operator (holds the lease) and another sender
TOKEN_A = "token-of-a-0123456789"
TOKEN_B = "token-of-b-0123456789"
STAMP0 = {A: 5_000_000_000, B: 77_000_000_000}  # [ns]: each sender's monotonic clock at t = 0


class Recorder:
    """An MCAP file: ``add`` a message at a receive time t [s] from WALL0_NS (or an exact
    ``log_ns``); ``close`` writes them in the order of their receive times, as the recorder does
    (``in_order``: in the order added, for files whose times are garbage) and finishes it."""

    def __init__(self, path: Path, in_order: bool = False) -> None:
        self.path = path
        self._in_order = in_order
        self._rows: list[tuple[int, str, P.Message]] = []
        self._seq: dict[tuple[str, str], int] = {}

    def add(self, name: str, msg: P.Message, t_s: float = 0.0, log_ns: int | None = None) -> None:
        self._rows.append((log_ns if log_ns is not None else WALL0_NS + round(t_s * 1e9), name, msg))

    def seq(self, sender: str, name: str) -> int:
        n = self._seq.get((sender, name), 0)
        self._seq[(sender, name)] = n + 1
        return n

    def lease(self, t_s: float, sender: str = A, token: str = TOKEN_A, action: str = "take", duration_s: float = 0.5):
        msg = P.Lease(sender=sender, seq=self.seq(sender, "lease"), stamp_ns=_stamp(sender, t_s), action=action,
                      duration_s=duration_s, token=token)  # fmt: skip
        self.add("console/lease", msg, t_s)

    def cmd(self, t_s: float, vx: float, sender: str = A, token: str = TOKEN_A, *, stamp_ns: int | None = None,
            log_ns: int | None = None, deadman: bool = True) -> None:  # fmt: skip
        msg = P.OperatorCommand(
            sender=sender, seq=self.seq(sender, "cmd"), stamp_ns=_stamp(sender, t_s) if stamp_ns is None else stamp_ns,
            velocity=(vx, 0.0, 0.0), source="script", deadman=deadman, token=token,
        )  # fmt: skip
        self.add("console/cmd", msg, t_s, log_ns)

    def hands(self, t_s: float, x: float, sender: str = A, token: str = TOKEN_A) -> None:
        h = P.Hand(hand_id=1, position=(x, 0.3), velocity=(0.0, 0.0), radius=0.02)
        msg = P.Hands(
            sender=sender, seq=self.seq(sender, "hands"), stamp_ns=_stamp(sender, t_s), hands=[h], token=token
        )
        self.add("console/hands", msg, t_s)

    def estop(self, t_s: float, sender: str = "cli-estop", reason: str = "operator") -> None:
        self.add(
            "controller/estop", P.EStop(sender=sender, seq=self.seq(sender, "estop"), stamp_ns=1, reason=reason), t_s
        )

    def reset(self, t_s: float, sender: str = A, token: str = TOKEN_A) -> int:
        seq = self.seq(sender, "reset")
        self.add("controller/reset", P.Reset(sender=sender, seq=seq, stamp_ns=1, token=token), t_s)
        return seq

    def measurement(self, t_s: float, a: float = 0.0) -> None:
        msg = P.RigMeasurement(sender="rig-sim", seq=self.seq("rig", "m"), stamp_ns=1, t_s=100.0 + t_s,
                               encoders=(a, 0.0, 0.0, 0.0), strains=(0.0, 0.0), currents=(0.0, 0.0, 0.0))  # fmt: skip
        self.add("rig/measurement", msg, t_s)

    def state(self, t_s: float, authority: str = A, estop: bool = False, verdict: P.ResetVerdict | None = None):
        self.add("controller/state", controller_state(self.seq("ctl", "state"), authority, estop, verdict), t_s)

    def setpoint(self, t_s: float, log_ns: int | None = None) -> None:
        msg = P.ActuatorSetpoint(sender="controller-x", seq=self.seq("ctl", "sp"), stamp_ns=1,
                                 position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0))  # fmt: skip
        self.add("controller/setpoint", msg, t_s, log_ns)

    def close(self) -> Path:
        rows = self._rows if self._in_order else sorted(self._rows, key=lambda r: r[0])  # (stable)
        with open(self.path, "wb") as f:
            w = RecordingWriter(f, PREFIX)
            for log_ns, name, msg in rows:
                w.add(name, msg, log_ns)
            w.finish()
        return self.path


def _stamp(sender: str, t_s: float) -> int:
    return STAMP0.get(sender, 1_000_000_000) + round(t_s * 1e9)


def controller_state(seq: int, authority: str, estop: bool, verdict: P.ResetVerdict | None) -> P.ControllerState:
    """A controller state with ``authority``, ``estop`` and ``reset_verdict`` as given, the rest at rest."""
    z3 = (0.0, 0.0, 0.0)
    timing = P.StepTiming(p50_us=1.0, p99_us=1.0, max_us=1.0, period_error_p50_us=1.0, period_error_p99_us=1.0,
                          overruns=0)  # fmt: skip
    return P.ControllerState(
        sender="controller-x", seq=seq, stamp_ns=1, mode="flexible", estop=estop,
        estop_reason="estop: operator" if estop else "", stale_input=False, rig_connected=True,
        authority=authority, y_desired=z3, y_model=z3, ee_measured=z3, q=[], control_points=[],
        critical_distance_m=1.0, critical_pair=(0, 0), b_pi=1.0, braking=(1.0, 1.0, 1.0), residuals=(0.0, 0.0),
        timing=timing, dropped={}, reset_verdict=verdict,
    )  # fmt: skip


def operator_session(rec: Recorder, *, others: bool, end_s: float = 2.0) -> None:
    """A's lease (renewed every 0.25 s) and commands at 100 Hz (a varying velocity) until
    ``end_s``, then A's release; with ``others``, between A's messages: B's lease (refused
    while A holds it) and commands that the controller refuses -- B's own id with A's token, A's
    id with B's token, A's id with no token, and after A's release B's commands without a lease."""
    n = round(end_s / 0.01)
    for k in range(n):
        t = 0.01 * k
        if k % 25 == 0:
            rec.lease(t)
            if others:
                rec.lease(t + 0.0003, sender=B, token=TOKEN_B)
        rec.cmd(t + 0.0001, 0.002 * (k % 7) - 0.006)
        if others:
            rec.cmd(t + 0.0002, 0.05, sender=B, token=TOKEN_A)
            rec.cmd(t + 0.0004, -0.05, sender=A, token=TOKEN_B)
            rec.cmd(t + 0.0006, 0.04, sender=A, token="")
        if k % 10 == 0:
            rec.hands(t + 0.0005, 0.1 + 0.001 * k)
            if others:
                rec.hands(t + 0.0007, -0.2, sender=B, token=TOKEN_B)
    rec.lease(end_s, action="release")
    if others:
        for k in range(50):
            rec.cmd(end_s + 0.001 + 0.01 * k, 0.07, sender=B, token=TOKEN_B)
