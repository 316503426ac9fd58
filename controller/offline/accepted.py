"""What the controller accepted of a recording: the operator input a replay may use.

A recording (:mod:`controller.runtime.recording`) holds every valid message of every key of the
bus, also those the controller refused: commands of a sender that did not hold the operator
lease, or with another token; hands likewise; resets of a non-holder, repeated resets.
:func:`accepted_input` re-runs the recorded ``console/lease``, ``console/cmd``,
``console/hands``, ``controller/estop`` and ``controller/reset`` messages through the
controller's own pure logic -- a :class:`~controller.runtime.supervisor.Supervisor` and its
:class:`~controller.runtime.authority.OperatorLease`, so whatever their rules are (e.g. the cap
on a lease's duration, ``MAX_LEASE_S``) the replay follows them -- at the recorder's receive
times, and keeps what acted:

- **Periods and poll order.** The receive times are cut into the controller's servo periods
  (``period_s``, counted from the first message: the controller's phase is not recorded), and
  each period is run as the live loop runs it (:mod:`controller.runtime.node`):
  :meth:`~controller.runtime.supervisor.Supervisor.begin`, then the keys in its poll order --
  lease, command, hands, e-stop, reset -- then the reset's verdict, then the states it
  published. So a lease received in the same period as the first command is in force before
  that command is checked, and a reset in the period of an e-stop loses, as live. Each message
  is decided at its own receive time.
- **Commands.** The newest accepted command acts while the supervisor finds it fresh
  (:meth:`~controller.runtime.supervisor.Supervisor.command_fresh`: younger than the watchdog,
  its sender still holding the lease with its token), its deadman is pressed and no e-stop is
  latched; otherwise the operator input is zero. The result is a list of samples, each held
  until the next: the velocity in force from then on.
- **E-stops** from any sender latch the replay (:meth:`Supervisor.accept_estop`); while latched,
  accepted commands do not act (``commands_during_estop``). **Resets** count only from the
  lease holder with its token (:meth:`Supervisor.accept_reset`: a non-holder's is refused,
  ``no_authority``; a repeat is a ``duplicate``). Whether an accepted reset cleared the latch
  is the controller's verdict: the one its states recorded (``reset_verdict``, found by the
  reset's sender and ``seq``) where the recording has it -- the live robot's measured rest
  decided it, which a recording of the simulated rig inside the controller does not hold --
  else :meth:`Supervisor.take_reset` on the recorded rig measurements (the encoders of the
  second before the reset) and states. After a cleared reset the command in force acts again
  if it is still fresh. The replayed controller's *own* latches (a limit trip of the lockstep
  run) are not the recording's, and no recorded reset clears them.
- **Hands** act from the lease holder only; the controller keeps the last accepted set (no
  watchdog).
- **Cross-check.** Where the recording holds the controller's published states, each state's
  ``authority`` (the holder's sender id) and ``estop`` are compared with the replay's holder
  and latch at the state's receive time; a state that matches neither then nor at the states
  either side of it (a change between the controller's period and the recorder's receive) is a
  mismatch: another controller, one with other rules, or a latch of the controller's own (a
  limit, the rig) made it differ. Authorities of states before the recording's first lease
  message are not compared (a lease taken before the recorder started is not in the file: the
  holder's commands are refused until its next renewal).

**Time.** What orders a recording is the recorder's own receive time (``log_time``, wall clock
[ns]): it writes messages in the order it receives them, so in file order it never goes back but
for a step of the wall clock, and a recording is at most hours long. Hence, as *impossible*:

- a receive time farther than :data:`MAX_SPAN_S` (one day) from the median of the file's
  receive times (garbage such as 0 or 2**62 ns, 146 years);
- a receive time more than :data:`MAX_JUMP_S` (one hour) from the median of its
  2 x :data:`NEIGHBOURS` neighbours in file order (a jump of hours and back; a genuine forward
  step, a suspended machine, moves all later rows and is kept).

Such rows are *skipped* and counted (:attr:`AcceptedInput.skipped`): a skipped lease renewal
refuses the holder's next commands as if the renewal had been lost on the bus. The *timeline is
impossible*, and :func:`accepted_input` refuses the file with a
:class:`~rigsim.errors.ConfigError` saying why, when fewer than half of the rows are left, or
when the rows left still go back by more than :data:`MAX_STEP_BACK_S` in file order (smaller
steps back are held at the time before them). No array is ever sized by a time here.

A sender's stamp (``stamp_ns``, its own monotonic clock) times a command more precisely than
the recorder, whose receive times bunch when it is busy: a command's time is its stamp plus its
sender's clock offset, the median of (receive time - stamp) over the sender's
2 x :data:`STAMP_WINDOW` + 1 neighbouring commands (robust to drift between the clocks). A
command whose (receive time - stamp) is more than :data:`STAMP_TOL_S` off that median has an
impossible stamp: its receive time is used (``stamps_ignored``). The stamp never decides whether
a command acted: the controller does not read it.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field
from itertools import groupby

import msgspec
import numpy as np

from controller.offline.recording_file import Recording
from controller.runtime.supervisor import REST_HOLD_S, REST_WINDOW_S, Limits, Supervisor
from controller.wire import protocol as P
from rigsim.errors import ConfigError

MAX_SPAN_S = 86_400.0  # [s]: a receive time this far from the file's median is impossible
MAX_JUMP_S = 3_600.0  # [s]: ... or this far from its neighbours' median
NEIGHBOURS = 8  # rows either side of a row in that median
MAX_STEP_BACK_S = 60.0  # [s]: the rows left going back further than this: the timeline is impossible
# commands either side in a sender's clock offset (a median): ~20 s of commands at 50-100 Hz, so
# that the median moves by ~0.1 ms where the recorder's jitter is +-4 ms, yet follows a drift of
# the two clocks (NTP slews the recorder's wall clock by at most 0.5 ms a second)
STAMP_WINDOW = 1000
STAMP_TOL_S = 0.5  # [s]: (receive - stamp) this far off the offset: the stamp is not used
# the recorded encoders before a reset that the rest monitor is given: its hold and two windows, twice
REST_LOOKBACK_S = 2.0 * (REST_HOLD_S + 2.0 * REST_WINDOW_S)  # [s]
# the live loop's poll order (controller.runtime.node.ControllerNode.run), then the states it publishes
POLL_ORDER = ("console/lease", "console/cmd", "console/hands", "controller/estop", "controller/reset")
STATE = "controller/state"
MEASUREMENT = "rig/measurement"
_RANK = {name: i for i, name in enumerate((*POLL_ORDER, STATE))}


class _Verdict(msgspec.Struct):
    sender: str
    seq: int
    result: str


class _StateView(msgspec.Struct):
    """The fields of a recorded controller state read here (the others are not decoded)."""

    authority: str = ""
    estop: bool = False
    reset_verdict: _Verdict | None = None


class _MeasurementView(msgspec.Struct):
    t_s: float  # [s] rig time
    encoders: tuple[float, float, float, float]


_STATE_DECODER = msgspec.json.Decoder(_StateView)
_MEASUREMENT_DECODER = msgspec.json.Decoder(_MeasurementView)
_DECODERS = {name: msgspec.json.Decoder(P.KEYS[name]) for name in POLL_ORDER}


def _count(d: dict[str, int], key: str, n: int = 1) -> None:
    d[key] = d.get(key, 0) + n


@dataclass
class AcceptedInput:
    """What acted of a recording (module doc). Times [s] from ``origin_ns`` (the first sample:
    the first command that acted), on the recorder's clock; velocities [m/s, m/s, rad/s]."""

    samples: np.ndarray  # (k, 4) rows t, vx, vy, omega: the operator input from t on
    source: str  # the acting commands' source (gamepad if any was)
    hands: list[tuple[float, P.Hands]]  # accepted hands messages at their receive time
    estops: list[dict]  # each latch: t_s, sender, reason, cleared_s (None: never cleared)
    origin_ns: int  # the recorder's receive time [ns, wall clock] of t = 0
    messages: int = 0  # rows in the readable part of the file
    skipped: dict[str, int] = field(default_factory=dict)  # per key: impossible receive time
    undecodable: dict[str, int] = field(default_factory=dict)  # per key: not a valid message of it
    accepted: dict[str, int] = field(default_factory=dict)  # per key of POLL_ORDER
    refused: dict[str, dict[str, int]] = field(default_factory=dict)  # per key: reason -> count
    refused_senders: dict[str, int] = field(default_factory=dict)  # commands refused per sender
    resets: dict[str, int] = field(default_factory=dict)  # accepted resets by verdict (cleared, moving, ...)
    commands_during_estop: int = 0
    stamps_ignored: int = 0
    states_checked: int = 0
    authority_mismatches: int = 0
    estop_mismatches: int = 0

    def summary(self) -> dict:
        """The counts as JSON-ready data (``flexteleop replay --json``: ``replay``)."""
        return {
            "messages": self.messages,
            "skipped_impossible_time": dict(self.skipped),
            "undecodable": dict(self.undecodable),
            "accepted": dict(self.accepted),
            "refused": {k: dict(v) for k, v in self.refused.items()},
            "refused_senders": dict(self.refused_senders),
            "commands_during_estop": self.commands_during_estop,
            "estops": [dict(e) for e in self.estops],
            "resets": dict(self.resets),
            "stamps_ignored": self.stamps_ignored,
            "states_checked": self.states_checked,
            "mismatches": {"authority": self.authority_mismatches, "estop": self.estop_mismatches},
        }

    def warnings(self) -> list[str]:
        """One line per thing a user of the replay should know (empty: nothing)."""
        out = []
        n = sum(self.skipped.values())
        if n:
            keys = ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
            out.append(
                f"{n} of {self.messages} messages have an impossible receive time (more than "
                f"{MAX_SPAN_S / 3600:g} h from the recording's middle or {MAX_JUMP_S / 3600:g} h from "
                f"their neighbours) and were skipped ({keys})"
            )
        n = sum(self.undecodable.values())
        if n:
            keys = ", ".join(f"{k}: {v}" for k, v in sorted(self.undecodable.items()))
            out.append(f"{n} messages are not valid messages of their key and were skipped ({keys})")
        if self.stamps_ignored:
            out.append(
                f"{self.stamps_ignored} commands carry a stamp inconsistent with their receive time "
                f"(by more than {STAMP_TOL_S:g} s): their receive time was used"
            )
        for what, n in (("authority", self.authority_mismatches), ("e-stop", self.estop_mismatches)):
            if n:
                out.append(
                    f"the recorded controller's {what} disagrees with the replay's at {n} of its "
                    f"{self.states_checked} states (another controller, other rules, or a latch of its own)"
                )
        return out


@dataclass
class _Row:
    """One decoded input or state message, in the order it is decided."""

    index: int  # its place in the file
    rank: int  # its key's place in the poll order
    name: str
    msg: P.Message | _StateView
    t_ns: int = 0  # receive time from the timeline's base [ns]
    t_cmd_ns: float = 0.0  # a command's time (its stamp on the recorder's clock) [ns]


@dataclass
class _Measurements:
    """The recorded rig measurements: receive times [ns from the base], rig times [s], encoders."""

    t_ns: np.ndarray
    t_s: np.ndarray
    encoders: np.ndarray  # (n, 3) a [m], b [m], gamma [rad]


def accepted_input(
    rec: Recording, *, period_s: float, watchdog_s: float, rig_timeout_s: float, limits: Limits
) -> AcceptedInput:
    """What a controller with servo period ``period_s`` [s], watchdog ``watchdog_s`` [s] and rig
    timeout ``rig_timeout_s`` [s] accepted of ``rec``: see the module doc. ``limits`` only build
    the supervisor (no limit is checked here). Raises :class:`ConfigError` for an impossible
    timeline."""
    names: list[str] = []
    code: dict[str, int] = {}
    which = array("I")  # each row's key (an index into names)
    log_time = array("Q")  # each row's receive time [ns]
    rows: list[_Row] = []
    bad: list[tuple[int, str]] = []  # rows that are not valid messages of their key
    meas_i = array("q")
    meas_v = array("d")  # t_s, a, b, gamma per measurement
    verdicts: dict[tuple[str, int], str] = {}  # the controller's recorded reset verdicts
    for name, t, data in rec.messages():
        k = code.get(name)
        if k is None:
            k = code[name] = len(names)
            names.append(name)
        i = len(log_time)
        which.append(k)
        log_time.append(t)
        try:
            if name == MEASUREMENT:
                m = _MEASUREMENT_DECODER.decode(data)
                meas_i.append(i)
                meas_v.extend((m.t_s, *m.encoders[:3]))
            elif name == STATE:
                s = _STATE_DECODER.decode(data)
                if s.reset_verdict is not None:
                    verdicts[(s.reset_verdict.sender, s.reset_verdict.seq)] = s.reset_verdict.result
                rows.append(_Row(i, _RANK[name], name, s))
            elif name in _DECODERS:
                rows.append(_Row(i, _RANK[name], name, _DECODERS[name].decode(data)))
        except (msgspec.DecodeError, ValueError):
            bad.append((i, name))
    lt = np.frombuffer(log_time, dtype=np.uint64) if log_time else np.zeros(0, dtype=np.uint64)
    kept, rel = _timeline(rec, lt)
    at = np.full(lt.size, -1, dtype=np.int64)  # each row's receive time from the base [ns]; -1: skipped
    at[kept] = rel
    skipped: dict[str, int] = {}
    keys = np.frombuffer(which, dtype=np.uint32) if which else np.zeros(0, dtype=np.uint32)
    for k, n in zip(*np.unique(keys[at < 0], return_counts=True), strict=True):
        skipped[names[int(k)]] = int(n)
    base_ns = int(lt[kept[0]]) if kept.size else 0
    out = AcceptedInput(np.zeros((0, 4)), "script", [], [], base_ns, messages=int(lt.size), skipped=skipped)
    for i, name in bad:
        if at[i] >= 0:
            _count(out.undecodable, name)
    rows = [r for r in rows if at[r.index] >= 0]
    for r in rows:
        r.t_ns = int(at[r.index])
    mi = np.frombuffer(meas_i, dtype=np.int64) if meas_i else np.zeros(0, dtype=np.int64)
    mv = (np.frombuffer(meas_v, dtype=np.float64) if meas_v else np.zeros(0)).reshape(-1, 4)
    good = at[mi] >= 0
    meas = _Measurements(at[mi][good], mv[good, 0], mv[good, 1:])
    _stamp_times(rows, out)
    _decide(rows, meas, verdicts, out, period_s, watchdog_s, rig_timeout_s, limits)
    return out


def _timeline(rec: Recording, lt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows with a possible receive time (their file indexes) and their receive times from
    the first of them [ns], never going back (module doc); ConfigError when impossible."""
    n = lt.size
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    x = lt.astype(np.float64)  # [ns], to 256 ns: enough to judge hours
    idx = np.flatnonzero(np.abs(x - np.median(x)) <= MAX_SPAN_S * 1e9)
    y = x[idx]
    width = 2 * NEIGHBOURS + 1
    if y.size >= width:
        from scipy.ndimage import median_filter

        local = median_filter(y, size=width, mode="mirror")
    else:
        local = np.full(y.size, np.median(y) if y.size else 0.0)
    idx = idx[np.abs(y - local) <= MAX_JUMP_S * 1e9]
    if 2 * idx.size < n:
        raise ConfigError(
            "recording",
            f"{rec.path}: its timeline is impossible: only {idx.size} of its {n} messages have a receive "
            f"time within {MAX_SPAN_S / 3600:g} h of the recording's middle and {MAX_JUMP_S / 3600:g} h of "
            f"their neighbours (the recorder's clock orders a recording; a session lasts hours at most)",
        )
    # exact differences from the first kept row: modular uint64 arithmetic read as int64 (|d| < 2 days)
    rel = (lt[idx] - lt[idx[0]]).view(np.int64)
    ahead = np.maximum.accumulate(rel)
    back = ahead - rel
    worst = int(np.argmax(back))
    if back[worst] > MAX_STEP_BACK_S * 1e9:
        raise ConfigError(
            "recording",
            f"{rec.path}: its timeline is impossible: the receive time goes back {back[worst] * 1e-9:.1f} s at "
            f"message {int(idx[worst])} (a recorder writes in the order it receives; at most "
            f"{MAX_STEP_BACK_S:g} s back, a step of its clock, is taken)",
        )
    return idx, ahead


def _stamp_times(rows: list[_Row], out: AcceptedInput) -> None:
    """Each command's time on the recorder's clock from its stamp (module doc)."""
    by_sender: dict[str, list[tuple[_Row, int]]] = {}
    for r in rows:
        if isinstance(r.msg, P.OperatorCommand):
            by_sender.setdefault(r.msg.sender, []).append((r, r.msg.stamp_ns))
    width = 2 * STAMP_WINDOW + 1
    for cmds in by_sender.values():
        d = np.array([float(r.t_ns - stamp) for r, stamp in cmds])  # [ns]
        if d.size >= width:
            from scipy.ndimage import median_filter

            offset = median_filter(d, size=width, mode="mirror")
        else:
            offset = np.full(d.size, np.median(d))
        for (r, stamp), di, off in zip(cmds, d.tolist(), offset.tolist(), strict=True):
            if abs(di - off) <= STAMP_TOL_S * 1e9:
                r.t_cmd_ns = stamp + off
            else:
                r.t_cmd_ns = float(r.t_ns)
                out.stamps_ignored += 1


def _decide(
    rows: list[_Row],
    meas: _Measurements,
    verdicts: dict[tuple[str, int], str],
    out: AcceptedInput,
    period_s: float,
    watchdog_s: float,
    rig_timeout_s: float,
    limits: Limits,
) -> None:
    """Run the rows through the supervisor, period by period (module doc), and fill ``out``."""
    period_ns = max(1, round(period_s * 1e9))
    watchdog_ns = round(watchdog_s * 1e9)
    lookback_ns = round(REST_LOOKBACK_S * 1e9)
    rows.sort(key=lambda r: (r.t_ns // period_ns, r.rank, r.index))
    sup = Supervisor(limits, watchdog_s=watchdog_s, rig_timeout_s=rig_timeout_s)
    samples: list[tuple[float, float, float, float]] = []  # t [ns], vx, vy, omega
    sources: set[str] = set()
    latest: P.OperatorCommand | None = None  # the newest accepted command ...
    t_latest = 0  # ... its receive time [ns]
    t_latest_cmd = 0.0  # ... and its time from its stamp [ns]
    acting = False
    states: list[tuple[str, str, bool, bool]] = []  # recorded authority, replay's holder, recorded / replay's e-stop
    check_authority: list[bool] = []
    first_lease: int | None = None
    fed = 0  # measurements up to this one have been looked at for the rest monitor

    def emit(t: float, v: tuple[float, float, float]) -> None:
        samples.append((max(t, samples[-1][0]) if samples else t, *v))

    def acts(now: int) -> bool:
        """Does the newest accepted command act at ``now`` (the live loop's test)?"""
        return (
            latest is not None
            and latest.deadman
            and not sup.estop_reason
            and sup.command_fresh(latest.sender, latest.token, t_latest, now)
        )

    def settle(now: int, t_emit: float, new_command: bool = False) -> None:
        """The input after a decision at ``now``: the newest command starts (or, a new one, goes
        on) acting, or stops, from ``t_emit`` [ns]."""
        nonlocal acting
        on = acts(now)
        if on and latest is not None and (new_command or not acting):
            emit(t_emit, latest.velocity)
            sources.add(latest.source)
        elif acting and not on:
            emit(t_emit, (0.0, 0.0, 0.0))
        acting = on

    def advance(now: float) -> None:
        """Stop the acting command where it went stale before ``now``: at its watchdog's end or
        its lease's end (the instants where its freshness can change; the supervisor decides)."""
        nonlocal acting
        if not acting:
            return
        ends = [(t_latest + watchdog_ns, t_latest_cmd + watchdog_ns), (sup.lease.state.until_ns + 1, None)]
        for c, t_emit in sorted(ends, key=lambda e: e[0]):
            if c <= now and not acts(c):
                emit(c if t_emit is None else t_emit, (0.0, 0.0, 0.0))
                acting = False
                return

    def verdict(msg: P.Reset, now: int) -> str:
        """An accepted reset's verdict: the controller's recorded one, else the supervisor's on
        the recorded encoders of the last REST_LOOKBACK_S (module doc)."""
        nonlocal fed
        recorded = verdicts.get((msg.sender, msg.seq))
        if recorded is not None:
            if recorded == "cleared":
                sup.estop_reason = ""  # the controller cleared it (what take_reset does when it clears)
            return recorded
        k = int(np.searchsorted(meas.t_ns, now, side="right"))  # the measurements received by now
        for j in range(max(fed, int(np.searchsorted(meas.t_ns, now - lookback_ns))), k):
            sup.measured(float(meas.t_s[j]), meas.encoders[j])
        fed = max(fed, k)
        connected = k > 0 and (sup.rig_link(True, int(meas.t_ns[k - 1]), now) if sup.estop_reason else True)
        why = sup.take_reset(connected)
        return "cleared" if why is None else why[0]

    for _, in_period in groupby(rows, key=lambda r: r.t_ns // period_ns):
        begun = False
        for r in in_period:
            now, msg = r.t_ns, r.msg
            if not begun:
                sup.begin(now)
                begun = True
            advance(now)
            why: str | None = None
            if isinstance(msg, P.Lease):
                why = sup.accept_lease(msg.sender, msg.token, msg.action, msg.duration_s, now)
                first_lease = now if first_lease is None else first_lease
                if why is None:
                    settle(now, now)
            elif isinstance(msg, P.OperatorCommand):
                why = sup.authorize(msg.sender, msg.token, now)
                if why is None:
                    latest, t_latest, t_latest_cmd = msg, now, r.t_cmd_ns
                    out.commands_during_estop += bool(sup.estop_reason)
                    settle(now, r.t_cmd_ns, new_command=True)
                else:
                    _count(out.refused_senders, msg.sender)
            elif isinstance(msg, P.Hands):
                why = sup.authorize(msg.sender, msg.token, now)
                if why is None:
                    out.hands.append((float(now), msg))
            elif isinstance(msg, P.EStop):
                was_latched = bool(sup.estop_reason)
                why = sup.accept_estop(msg.sender, msg.seq, msg.reason)
                if why is None:
                    if not was_latched:  # a new latch (one while latched keeps it: the first reason stays)
                        out.estops.append({"t_s": float(now), "sender": msg.sender, "reason": msg.reason,
                                           "cleared_s": None})  # fmt: skip
                    settle(now, now)
            elif isinstance(msg, P.Reset):
                why = sup.accept_reset(msg.sender, msg.seq, msg.token, now)
                if why is None:  # acted on in this period, after the poll (as live)
                    result = verdict(msg, now)
                    _count(out.resets, result)
                    if result == "cleared" and out.estops and out.estops[-1]["cleared_s"] is None:
                        out.estops[-1]["cleared_s"] = float(now)
                    settle(now, now)
            elif isinstance(msg, _StateView):  # the controller's state, published after its period
                sup.published(msg.estop)
                states.append((msg.authority, sup.lease.holder(now), msg.estop, bool(sup.estop_reason)))
                check_authority.append(first_lease is not None)
                continue
            if why is None:
                _count(out.accepted, r.name)
            else:
                _count(out.refused.setdefault(r.name, {}), why)
    advance(math.inf)
    _cross_check(states, check_authority, out)
    _finish(out, samples, sources)


def _cross_check(states: list[tuple[str, str, bool, bool]], check_authority: list[bool], out: AcceptedInput) -> None:
    """Count the states whose recorded authority (e-stop) is none of the replay's around them."""
    out.states_checked = len(states)
    for k, (authority, _, estop, _) in enumerate(states):
        around = states[max(k - 1, 0) : k + 2]
        if check_authority[k] and authority not in {s[1] for s in around}:
            out.authority_mismatches += 1
        if estop not in {s[3] for s in around}:
            out.estop_mismatches += 1


def _finish(out: AcceptedInput, samples: list[tuple[float, float, float, float]], sources: set[str]) -> None:
    """Times from the first sample [s] (from the timeline's base when nothing acted)."""
    origin = samples[0][0] if samples else 0.0
    out.origin_ns += round(origin)
    if samples:
        out.samples = np.array([[(t - origin) * 1e-9, vx, vy, w] for t, vx, vy, w in samples])
        out.source = "gamepad" if "gamepad" in sources else sorted(sources)[0]
    out.hands = [((t - origin) * 1e-9, m) for t, m in out.hands]
    for e in out.estops:
        e["t_s"] = (e["t_s"] - origin) * 1e-9
        if e["cleared_s"] is not None:
            e["cleared_s"] = (e["cleared_s"] - origin) * 1e-9
