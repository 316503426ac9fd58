"""A recording read back: ``flexteleop replay FILE`` and ``flexteleop report FILE``.

The operator input *the controller accepted* of an MCAP file written by
:mod:`controller.runtime.recording` -- commands (``console/cmd``) and hands (``console/hands``)
of the operator-lease holder with its token, e-stops and resets, decided by the controller's own
supervisor at the recorder's receive times (:mod:`controller.offline.accepted`) -- becomes a
scenario: samples held until the next one, as the controller acted on them, that runs through
the lockstep runner with either inversion (the paper's way of comparing controllers on
identical input). A recording holds every message of the bus, also the refused ones (another
sender, a wrong token, no lease, repeats): none of those is replayed.

**E-stops.** A recorded e-stop latches the replay's input: from it until a reset of the lease
holder that cleared it (a non-holder's reset is refused, as live; whether the holder's cleared
is the controller's verdict, :mod:`controller.offline.accepted`) no command acts, the operator
input is zero; :meth:`ReplayInput.annotate` reports it as the run's ``estop`` (reason
``estop``, ``recorded``: true) when the lockstep runner latched nothing earlier (the run's
``status`` shares stay the lockstep runner's own). The lockstep
runner has no input that holds its setpoint at a given time, so after a recorded e-stop the
replayed robot comes to rest through the input filter (gamepad and mouse input: 1.4 Hz) instead
of holding at once, and hands still move it through the avoidance; after the reset it goes on
from where it came to rest.

**Impossible times.** Messages with an impossible receive time are skipped and counted (a
warning says how many); a file whose timeline is impossible is refused with a
:class:`~rigsim.errors.ConfigError` (:mod:`controller.offline.accepted` defines both). The
lockstep runner keeps its logs for the whole run, about 0.9 MB per simulated second (measured:
a 20 s and an 80 s replay, peak RSS), so a replay longer than :data:`MAX_REPLAY_S` (one hour,
some 3 GB) is refused too, with its length: no time in a file sizes an allocation unchecked.

**What happened, not a preset.** A replay starts where the session stood and with what was in
force: the robot at the rig's measured actuators (``rig/measurement`` encoders a, b, gamma: the
last before t = 0; without a rig on the bus, the controller state's inverse-model actuators),
the controller's preset and parameters (``controller/params_values``, which the controller
publishes once a second and at once after each set: the values in force at t = 0), and every
parameter change at its receive time, applied between two periods as live
(:func:`controller.offline.lockstep.run_scenario`'s ``params``). A recording without them
(older files) replays from the middle pose with ``preset``. :meth:`ReplayInput.compare`
measures the replay against the recorded motion (``live_vs_replay_rms_m``,
``live_vs_replay_max_m``).

Both readers take a path or an opened :class:`~controller.offline.recording_file.Recording`: a file
whose recorder was killed has no footer and is read by a stream walk of its records (with a
warning, :mod:`controller.offline.recording_file`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from controller.offline.accepted import AcceptedInput, accepted_input
from controller.offline.recording_file import Recording, as_recording
from controller.offline.scenario import Hand, Scenario
from rigsim.config import RigConfig
from rigsim.errors import ConfigError

MAX_REPLAY_S = 3600.0  # [s]: the longest replayed run (the lockstep runner's memory, module doc)
TAIL_S = 1.5  # [s]: the run goes on this long after the last change of the operator input


@dataclass(frozen=True)
class ReplayInput:
    """A recording's scenario and what of it was accepted (:class:`AcceptedInput`)."""

    scenario: Scenario
    accepted: AcceptedInput
    warning: str  # the file's own ("" when complete: Recording.warning)
    # (t [s], values) of the recorded parameters: those in force at t <= 0, then each change
    params: tuple[tuple[float, dict], ...] = ()
    start_from: str = "middle"  # where the start pose came from: "encoders", "controller_state", "middle"
    live: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (n, 3) t [s], x [m], y [m]
    live_source: str = ""  # "encoders" (rigid kinematics of the rig's encoders) or "camera"

    def compare(self, run, cfg: RigConfig) -> dict:
        """The replayed EE path against the recorded live one on the recorder's time base (t = 0
        at the first command that acted): ``live_vs_replay_rms_m`` and ``live_vs_replay_max_m``
        [m] of the position difference at every live sample inside the run. The live path is
        the rig's encoders through the rigid kinematics when a rig was on the bus (1 kHz,
        noiseless; the replay's encoders go through the same kinematics, so both sides are the
        same function of the actuators), else the camera's EE pose in the controller states
        (50 Hz, ~0.5-1 mm noise; the replay's camera pose). None without a live path."""
        live = self.live[(self.live[:, 0] >= 0.0) & (self.live[:, 0] <= float(run.t[-1]))]
        if not live.shape[0]:
            return {"live_vs_replay_rms_m": None, "live_vs_replay_max_m": None, "live_path": self.live_source}
        if self.live_source == "encoders":  # the replay's actuators at the live times, then the kinematics
            q = np.asarray(run.q_a_meas)
            rep = rigid_ee(cfg, np.column_stack([np.interp(live[:, 0], run.t, q[:, d]) for d in range(3)]))
        else:
            path, t_run = np.asarray(run.cam_ee)[:, :2], np.asarray(run.cam_t)
            rep = np.column_stack([np.interp(live[:, 0], t_run, path[:, d]) for d in range(2)])
        err = np.linalg.norm(live[:, 1:3] - rep, axis=1)
        return {"live_vs_replay_rms_m": float(np.sqrt(np.mean(err**2))), "live_vs_replay_max_m": float(np.max(err)),
                "live_path": self.live_source, "live_samples": int(live.shape[0])}  # fmt: skip

    def warnings(self) -> list[str]:
        """What a user of the replay should know: the file's warning, skipped messages, ..."""
        return ([self.warning] if self.warning else []) + self.accepted.warnings()

    def annotate(self, result: dict) -> dict:
        """``result`` (``run_scenario``'s metrics of :attr:`scenario`) with ``replay`` (the counts
        of :meth:`AcceptedInput.summary`) and, when a recorded e-stop latched inside the run
        before any latch of the lockstep runner, ``estop`` from it."""
        result["replay"] = self.accepted.summary()
        inside = [e for e in self.accepted.estops if 0.0 <= e["t_s"] < self.scenario.duration_s]
        own = result.get("estop")
        if inside and (own is None or inside[0]["t_s"] < own["t_s"]):
            e = inside[0]
            result["estop"] = {"t_s": e["t_s"], "reason": "estop", "detail": e["reason"], "recorded": True,
                               "sender": e["sender"], "cleared_s": e["cleared_s"]}  # fmt: skip
        if self.accepted.warnings():
            result["replay_warnings"] = self.accepted.warnings()
        return result


def replay_input(
    recording: str | Path | Recording,
    *,
    preset: str | None = None,
    rig: RigConfig | None = None,
    watchdog_s: float | None = None,
) -> ReplayInput:
    """The accepted operator input and hands of a recording as a lockstep scenario (time 0 at
    the first command that acted), starting where the session stood with the parameters in
    force and their changes (module doc); ``preset`` overrides the recorded preset (None: the
    recording's, ``table3`` for a file without one). ``rig`` gives the servo
    period and the supervisor's limits (default ``assets/rig.toml``); ``watchdog_s`` [s] is the
    controller's stale-input time (default the controller's, ``NodeOptions.watchdog_s``).
    Raises :class:`ConfigError` when nothing acted, the timeline is impossible or the replay
    would be longer than :data:`MAX_REPLAY_S`."""
    from controller.runtime.node import NodeOptions
    from controller.runtime.supervisor import Limits
    from rigsim.config import load_rig_config

    rec = as_recording(recording)
    cfg = rig if rig is not None else load_rig_config()
    node = NodeOptions()
    acc = accepted_input(
        rec,
        period_s=cfg.servo_period_s,
        watchdog_s=watchdog_s if watchdog_s is not None else node.watchdog_s,
        rig_timeout_s=node.rig_timeout_s,
        limits=Limits.from_config(cfg),
    )
    if not acc.samples.size:
        cmds = acc.accepted.get("console/cmd", 0) + sum(acc.refused.get("console/cmd", {}).values())
        if not cmds:
            raise ConfigError("recording", f"{rec.path} holds no operator command (console/cmd)")
        refused = ", ".join(f"{k} {v}" for k, v in sorted(acc.refused.get("console/cmd", {}).items()))
        latched = [e for e in acc.estops if e["cleared_s"] is None]
        why = f"; an e-stop latched at {latched[0]['t_s']:.3f} s was never reset" if latched else ""
        raise ConfigError(
            "recording",
            f"{rec.path}: none of its {cmds} operator commands acted on the controller (refused: "
            f"{refused or 'none'}; a command acts only from the operator-lease holder, with its token, "
            f"while fresh and no e-stop is latched{why})",
        )
    samples = acc.samples
    duration = float(max(samples[-1, 0] + TAIL_S, 0.5))
    if duration > MAX_REPLAY_S:
        raise ConfigError(
            "recording",
            f"{rec.path}: its accepted operator input spans {duration / 3600:.2f} h; a replay runs at most "
            f"{MAX_REPLAY_S / 3600:g} h (the lockstep runner keeps about 0.9 MB a simulated second)",
        )
    by_id: dict[int, list[list[float]]] = {}
    radius: dict[int, float] = {}
    before = [k for k, (t, _) in enumerate(acc.hands) if t <= 0.0]
    first = before[-1] if before else 0  # the hands in force at t = 0, and every later set
    for t, m in acc.hands[first:]:
        for h in m.hands:
            by_id.setdefault(h.hand_id, []).append([max(t, 0.0), *h.position])
            radius[h.hand_id] = h.radius
    ses = _session(rec, acc.origin_ns, cfg)
    start, start_from = (ses.start, ses.start_from) if ses.start is not None else (np.zeros(3), "middle")
    sc = Scenario(
        name=f"replay:{Path(rec.path).name}",
        description="replayed recording (the input the controller accepted)",
        duration_s=duration,
        preset=preset or ses.preset or "table3",
        start=start,
        rest_s=1.0,
        source=acc.source,
        segments=np.zeros((0, 5)),
        samples=samples,
        ellipse=None,
        hands=tuple(Hand(i, radius[i], np.asarray(w)) for i, w in sorted(by_id.items())),
    )
    params = ses.params if preset is None or preset == ses.preset else _without_avoidance(ses.params)
    return ReplayInput(sc, acc, rec.warning, params, start_from, ses.live, ses.live_source)


def _without_avoidance(params: tuple[tuple[float, dict], ...]) -> tuple[tuple[float, dict], ...]:
    """The recorded parameters without the preset's (avoidance tuning): another preset was asked for."""
    keep = ("avoidance.enabled",)
    return tuple((t, {k: v for k, v in d.items() if not k.startswith("avoidance.") or k in keep}) for t, d in params)


class _MeasView(msgspec.Struct):
    t_s: float
    encoders: tuple[float, float, float, float]


class _StateView(msgspec.Struct):
    stamp_ns: int
    q: list[float]
    ee_measured: tuple[float, float, float]


class _ParamsView(msgspec.Struct):
    values: dict[str, float | int | bool | str | list[float]]
    preset: str = ""
    changed_by: str = ""
    previous: dict[str, float | int | bool | str | list[float]] = {}


@dataclass(frozen=True)
class _Session:
    start: np.ndarray | None  # [m, m, rad] actuators at t = 0 (None: not recorded)
    start_from: str
    preset: str  # "" when not recorded
    params: tuple[tuple[float, dict], ...]
    live: np.ndarray  # (n, 3) t [s], x [m], y [m]
    live_source: str


def _session(rec: Recording, origin_ns: int, cfg: RigConfig) -> _Session:
    """What a recording says of the session around its accepted input (module doc); times [s]
    from ``origin_ns`` on the recorder's clock. A rig measurement's time is its rig time ``t_s``
    plus the median offset (receive - t_s) over the file: the recorder's receive jitter
    (milliseconds) does not reach the live path."""
    md, sd, pd = msgspec.json.Decoder(_MeasView), msgspec.json.Decoder(_StateView), msgspec.json.Decoder(_ParamsView)
    meas: list[tuple[int, float, tuple[float, ...]]] = []
    states: list[tuple[int, _StateView]] = []
    plist: list[tuple[int, _ParamsView]] = []
    for name, t, data in rec.messages():
        try:
            if name == "rig/measurement":
                m = md.decode(data)
                meas.append((t, m.t_s, m.encoders[:3]))
            elif name == "controller/state":
                states.append((t, sd.decode(data)))
            elif name == "controller/params_values":
                plist.append((t, pd.decode(data)))
        except (msgspec.DecodeError, msgspec.ValidationError):
            continue
    start, start_from = None, "middle"
    live, live_source = np.zeros((0, 3)), ""
    if meas:
        lt = np.array([m[0] for m in meas], dtype=np.int64) - origin_ns
        ts = np.array([m[1] for m in meas])
        enc = np.array([m[2] for m in meas])
        before = np.flatnonzero(lt <= 0)
        start, start_from = enc[before[-1] if before.size else 0].copy(), "encoders"
        t_live = ts + float(np.median(lt * 1e-9 - ts))
        live, live_source = np.column_stack([t_live, rigid_ee(cfg, enc)]), "encoders"
    if states:
        lt = np.array([s[0] for s in states], dtype=np.int64) - origin_ns
        if start is None:
            before = np.flatnonzero(lt <= 0)
            q = states[before[-1] if before.size else 0][1].q
            if len(q) >= 5:
                start, start_from = np.array([q[0], q[1], q[4]]), "controller_state"
        if not live_source:
            stamp = np.array([s[1].stamp_ns for s in states], dtype=np.int64)
            t_live = (stamp - stamp[0]) * 1e-9 + float(np.median((lt - (stamp - stamp[0])) * 1e-9))
            ee = np.array([s[1].ee_measured[:2] for s in states])
            live, live_source = np.column_stack([t_live, ee]), "camera"
    params: list[tuple[float, dict]] = []
    preset = ""
    if plist:
        first = plist[0][1]
        preset = first.preset
        current = {**first.values, **first.previous}  # a change first: the values before it
        params.append((0.0, dict(current)))
        for t, pv in plist:
            t_s = (t - origin_ns) * 1e-9
            diff = {k: v for k, v in pv.values.items() if current.get(k) != v}
            current.update(pv.values)
            if not diff:
                continue
            if t_s <= 0.0:
                params[0][1].update(diff)
            else:
                params.append((t_s, diff))
    return _Session(start, start_from, preset, tuple(params), live, live_source)


def rigid_ee(cfg: RigConfig, q_a: np.ndarray) -> np.ndarray:
    """(n, 2) EE positions [m] of the undeformed links at actuator rows (a [m], b [m], gamma
    [rad], ...): :func:`rigsim.exact_beam.rigid_pose`'s gripper."""
    from rigsim.exact_beam import rigid_pose

    q = np.asarray(q_a, dtype=float).reshape(-1, np.shape(q_a)[-1])
    return np.array([rigid_pose(cfg, float(r[0]), float(r[1]), float(r[2])).gripper for r in q]).reshape(-1, 2)


def scenario_from_recording(
    recording: str | Path | Recording, *, preset: str | None = None, rig: RigConfig | None = None
) -> Scenario:
    """:func:`replay_input`'s scenario: the accepted operator input and hands of a recording."""
    return replay_input(recording, preset=preset, rig=rig).scenario


def recorded_ee_path(recording: str | Path | Recording) -> np.ndarray:
    """(N, 4) rows [t, x, y, theta] of the camera EE poses in a recording: from the rig's
    measurements (a rig on the bus; t its capture time [s]) or, where the simulated rig ran inside
    the controller (``flexteleop up``'s default), from the controller states' ``ee_measured`` (the
    newest camera pose, 50 Hz; t the state's stamp [s])."""
    rig, states = [], []
    for name, _, data in as_recording(recording).messages():
        if name == "rig/measurement":
            m = json.loads(data)
            if m.get("camera"):
                rig.append([m["camera"]["t_capture_s"], *m["camera"]["ee_pose"]])
        elif name == "controller/state":
            m = json.loads(data)
            states.append([m["stamp_ns"] * 1e-9, *m["ee_measured"]])
    return np.asarray(rig or states).reshape(-1, 4)
