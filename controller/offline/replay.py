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

Both readers take a path or an opened :class:`~controller.offline.recording_file.Recording`: a file
whose recorder was killed has no footer and is read by a stream walk of its records (with a
warning, :mod:`controller.offline.recording_file`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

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
    preset: str = "table3",
    rig: RigConfig | None = None,
    watchdog_s: float | None = None,
) -> ReplayInput:
    """The accepted operator input and hands of a recording as a lockstep scenario (time 0 at
    the first command that acted; the robot starts at the middle pose). ``rig`` gives the servo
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
    sc = Scenario(
        name=f"replay:{Path(rec.path).name}",
        description="replayed recording (the input the controller accepted)",
        duration_s=duration,
        preset=preset,
        start=np.zeros(3),
        rest_s=1.0,
        source=acc.source,
        segments=np.zeros((0, 5)),
        samples=samples,
        ellipse=None,
        hands=tuple(Hand(i, radius[i], np.asarray(w)) for i, w in sorted(by_id.items())),
    )
    return ReplayInput(sc, acc, rec.warning)


def scenario_from_recording(
    recording: str | Path | Recording, *, preset: str = "table3", rig: RigConfig | None = None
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
