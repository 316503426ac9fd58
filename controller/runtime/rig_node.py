"""``flexteleop rigsim``: the simulated rig as a bus process, replaceable by a real rig adapter.

Every servo period (1 ms on the wall clock) it steps :class:`rigsim.simulator.RigSim` with the
latest ``actuator_setpoint`` (holding its position until the first one arrives) and publishes a
``rig_measurement``. The virtual hands of ``console/hands`` are what its simulated camera sees.
Malformed payloads are dropped and counted; refused setpoints make the rig hold (the reason goes
out with every measurement).
"""

from __future__ import annotations

import signal
import threading
import time
from typing import cast

import numpy as np
import zenoh

from controller.runtime.clock import PeriodicClock
from controller.runtime.scheduling import realtime_setup, realtime_teardown
from controller.runtime.zenoh_plant import measurement_message
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, Inbox, new_sender_id, open_session
from rigsim.config import RigConfig
from rigsim.plant import Setpoint
from rigsim.simulator import RigSim


def run_rig_node(
    cfg: RigConfig,
    opts: BusOptions,
    *,
    duration_s: float | None = None,
    stop: threading.Event | None = None,
    clock_mode: str = "sleep",
    realtime: bool = True,
) -> int:
    """The rig loop until ``stop`` (or ``duration_s`` simulated seconds); ``clock_mode``: see
    :mod:`controller.runtime.clock` (``sleep`` leaves the core to others between periods; a late
    period is caught up: the simulated time stays the wall time); ``realtime``: ask for
    SCHED_FIFO and locked memory (:mod:`controller.runtime.scheduling`)."""
    stop = stop or threading.Event()
    sim = RigSim(cfg)
    meas = sim.reset()
    hold = Setpoint.hold(meas.encoders[:3])
    session = open_session(opts, listener=False)
    inbox = Inbox()
    sender = new_sender_id("rig-sim")
    inbox.subscribe(session, opts, "controller/setpoint")
    # hands only feed the simulated camera (360 Hz): only the newest payload is kept and decoded,
    # so a flood of garbage on the key costs the loop one failed decode per period at most
    hands_sub = session.declare_subscriber(P.key(opts.prefix, "console/hands"), zenoh.handlers.RingChannel(1))
    pub = session.declare_publisher(P.key(opts.prefix, "rig/measurement"))
    clock = PeriodicClock(sim.period_s, clock_mode)
    seq = 0
    last_sp = None
    setpoint = hold
    latest = inbox.latest
    granted = realtime_setup(realtime, spinning=clock_mode == "busy")
    print(f"flexteleop rigsim: simulated rig on {opts.prefix}; clock {clock_mode}; {granted}", flush=True)
    try:
        while not stop.is_set():
            inbox.poll(time.monotonic_ns())
            sp = latest.get("controller/setpoint")
            sample = hands_sub.try_recv()
            if sample is not None:
                try:
                    hands = P.decode(sample.payload.to_bytes(), P.Hands)
                    sim.set_hands({h.hand_id: np.array(h.position) for h in hands.hands})
                except P.ProtocolError:
                    pass  # garbage: the camera keeps the hands it had
            if sp is not last_sp:  # a new setpoint message (until the first: hold where the rig is)
                last_sp = sp
                new = cast(P.ActuatorSetpoint, sp)  # not None (last_sp was); the inbox decodes this key as one
                setpoint = Setpoint(np.array(new.position), np.array(new.velocity))
            meas = sim.step(setpoint)
            pub.put(P.encode(measurement_message(meas, sender, seq)))
            seq += 1
            if duration_s is not None and sim.time_s >= duration_s:
                break
            clock.wait()
    finally:
        realtime_teardown()
        inbox.close()
        hands_sub.undeclare()
        pub.undeclare()
        session.close()
    return 0


def main_rig(
    cfg: RigConfig, opts: BusOptions, duration_s: float | None, clock_mode: str = "sleep", realtime: bool = True
) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return run_rig_node(cfg, opts, duration_s=duration_s, stop=stop, clock_mode=clock_mode, realtime=realtime)
