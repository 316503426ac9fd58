"""Recording the bus to MCAP and replaying a recording through the lockstep runner.

``flexteleop record FILE``: every valid message on every key of the prefix, one MCAP channel per
key, JSON-encoded with its JSON Schema (from the protocol's types), so Foxglove opens the file.
``flexteleop replay FILE``: the recorded *raw operator input* (``console/cmd``) and *hands*
(``console/hands``) become a scenario -- samples held until the next one, as the controller
sees them -- that runs through the lockstep runner with either inversion: the paper's way of
comparing controllers on identical input.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import msgspec
import numpy as np

from controller.offline.scenario import Hand, Scenario
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session
from rigsim.errors import ConfigError


def record(path: str | Path, opts: BusOptions, duration_s: float | None, stop: threading.Event | None = None) -> dict:
    """Record until ``duration_s`` passes or ``stop`` is set; returns message counts per key."""
    from mcap.writer import Writer

    stop = stop or threading.Event()
    counts: dict[str, int] = {}
    lock = threading.Lock()
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="flexteleop")
        channels = {}
        for name, cls in P.KEYS.items():
            schema = writer.register_schema(cls.__name__, "jsonschema", msgspec.json.encode(msgspec.json.schema(cls)))
            channels[name] = writer.register_channel(P.key(opts.prefix, name), "json", schema)
        session = open_session(opts, listener=False)

        def make_cb(name: str):
            expected = P.KEYS[name]

            def cb(sample) -> None:
                try:
                    msg = P.decode(bytes(sample.payload.to_bytes()), expected)
                except P.ProtocolError:
                    return
                now = time.time_ns()
                with lock:
                    writer.add_message(channels[name], now, msgspec.json.encode(msg), now, counts.get(name, 0))
                    counts[name] = counts.get(name, 0) + 1

            return cb

        subs = [session.declare_subscriber(P.key(opts.prefix, n), make_cb(n)) for n in P.KEYS]
        t0 = time.monotonic()
        try:
            while not stop.is_set() and (duration_s is None or time.monotonic() - t0 < duration_s):
                time.sleep(0.05)
        finally:
            for s in subs:
                s.undeclare()
            session.close()
            with lock:
                writer.finish()
    return counts


def scenario_from_recording(path: str | Path, *, preset: str = "table3") -> Scenario:
    """The operator commands and hands of a recording as a lockstep scenario (time from the
    first operator message; the robot starts at the middle pose)."""
    from mcap.reader import make_reader

    cmds: list[tuple[float, dict]] = []
    hands: list[tuple[float, dict]] = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            name = channel.topic.rsplit("/", 2)[-2] + "/" + channel.topic.rsplit("/", 1)[-1]
            if name == "console/cmd":
                cmds.append((message.log_time * 1e-9, json.loads(message.data)))
            elif name == "console/hands":
                hands.append((message.log_time * 1e-9, json.loads(message.data)))
    if not cmds:
        raise ConfigError("recording", f"{path} holds no operator command (console/cmd)")
    # command times from the sender's own stamps (its monotonic clock): the recorder's receive
    # times carry the recorder's scheduling jitter, bunched when it is busy
    t0 = cmds[0][0]
    s0 = cmds[0][1]["stamp_ns"]
    samples = np.array(
        [[(m["stamp_ns"] - s0) * 1e-9, *(m["velocity"] if m["deadman"] else (0.0, 0.0, 0.0))] for _, m in cmds]
    )
    if np.any(np.diff(samples[:, 0]) < 0):  # several senders (clocks): fall back to receive times
        samples[:, 0] = [t - t0 for t, _ in cmds]
    sources = {m["source"] for _, m in cmds}
    source = "gamepad" if "gamepad" in sources else sources.pop()
    # the controller's watchdog: a gap longer than 0.2 s means zero input from 0.2 s after the last sample
    rows = []
    for i, row in enumerate(samples):
        rows.append(row)
        gap = samples[i + 1, 0] - row[0] if i + 1 < len(samples) else np.inf  # after the last: silence
        if gap > 0.2:
            rows.append([row[0] + 0.2, 0.0, 0.0, 0.0])
    by_id: dict[int, list[list[float]]] = {}
    radius: dict[int, float] = {}
    for t, m in hands:
        for h in m["hands"]:
            by_id.setdefault(h["hand_id"], []).append([max(t - t0, 0.0), *h["position"]])
            radius[h["hand_id"]] = h["radius"]
    duration = float(max(samples[-1, 0] + 1.5, 0.5))
    return Scenario(
        name=f"replay:{Path(path).name}",
        description="replayed recording",
        duration_s=duration,
        preset=preset,
        start=np.zeros(3),
        rest_s=1.0,
        source=source,
        segments=np.zeros((0, 5)),
        samples=np.asarray(rows),
        ellipse=None,
        hands=tuple(Hand(i, radius[i], np.asarray(w)) for i, w in sorted(by_id.items())),
    )


def recorded_ee_path(path: str | Path) -> np.ndarray:
    """(N, 4) rows [t, x, y, theta] of the camera EE poses in a recording's rig measurements."""
    from mcap.reader import make_reader

    rows = []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("rig/measurement"):
                m = json.loads(message.data)
                if m.get("camera"):
                    rows.append([m["camera"]["t_capture_s"], *m["camera"]["ee_pose"]])
    return np.asarray(rows).reshape(-1, 4)
