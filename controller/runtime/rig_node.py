"""``flexteleop rigsim``: the simulated rig as a bus process, replaceable by a real rig adapter.

Every servo period (1 ms on the wall clock) it steps :class:`rigsim.simulator.RigSim` with the
setpoint of its controller (holding its position until the first one arrives) and publishes a
``rig_measurement``. It obeys one controller (:mod:`controller.runtime.rig_claim`): the first
whose setpoint reaches it claims it; setpoints of others are dropped and counted (reported in
every measurement); without a setpoint of its controller for ``claim_timeout_s`` it holds the
last accepted position with zero velocity, reason ``controller_lost``, until a controller claims
it again. Setpoints are taken in order, several a period when the rig is behind (a stall), so a
catch-up is shaped instead of refused as a jump. The virtual hands the controller accepted (the
lease holder's, forwarded on ``controller/hands``) are what its simulated camera sees. Malformed
payloads are dropped and counted; refused setpoints make the rig hold (the reason goes out with
every measurement).
"""

from __future__ import annotations

import signal
import threading
import time
from typing import cast

import numpy as np
import zenoh

from controller.runtime.clock import PeriodicClock
from controller.runtime.rig_claim import CATCH_UP_FRACTION, CLAIM_TIMEOUT_S, RigClaim, SetpointQueue
from controller.runtime.scheduling import PROMOTE_EVERY, promote_new_threads, realtime_setup, realtime_teardown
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
    claim_timeout_s: float = CLAIM_TIMEOUT_S,
) -> int:
    """The rig loop until ``stop`` (or ``duration_s`` simulated seconds); ``clock_mode``: see
    :mod:`controller.runtime.clock` (``sleep`` leaves the core to others between periods; a late
    period is caught up: the simulated time stays the wall time); ``realtime``: ask for
    SCHED_FIFO and locked memory (:mod:`controller.runtime.scheduling`); ``claim_timeout_s``:
    the rig holds (``controller_lost``) after this long without a setpoint of its controller."""
    stop = stop or threading.Event()
    sim = RigSim(cfg)
    meas = sim.reset()
    hold = Setpoint.hold(meas.encoders[:3])
    session = open_session(opts, "rig")
    inbox = Inbox()
    sender = new_sender_id("rig-sim")
    claim = RigClaim(claim_timeout_s)
    s, dt = cfg.simulation, CATCH_UP_FRACTION * sim.period_s  # a catch-up within the rig's jump bound
    m, rad = dt * s.setpoint_speed_max_m_per_s, dt * s.setpoint_speed_max_rad_per_s
    queue = SetpointQueue((m, m, rad))
    now_ns = 0  # the poll's time: the claim's clock
    lost_reason = f"controller_lost: no setpoint of its controller for {1e3 * claim_timeout_s:g} ms"

    def accept(msg: P.Message) -> str | None:
        assert isinstance(msg, P.ActuatorSetpoint)
        why = claim.accept(msg.sender, msg.token, now_ns)
        if why is None:
            queue.put(msg, msg.position)
        return why

    inbox.subscribe(session, opts, "controller/setpoint", accept)
    # hands only feed the simulated camera (360 Hz): only the newest payload is kept and decoded,
    # so a flood of garbage on the key costs the loop one failed decode per period at most
    hands_sub = session.declare_subscriber(P.key(opts.prefix, "controller/hands"), zenoh.handlers.RingChannel(1))
    pub = session.declare_publisher(P.key(opts.prefix, "rig/measurement"))
    seq = 0
    setpoint = hold
    h = meas.encoders
    acted: tuple[float, float, float] = (float(h[0]), float(h[1]), float(h[2]))  # the last accepted position
    granted = realtime_setup(realtime, spinning=clock_mode == "busy")
    clock = PeriodicClock(sim.period_s, clock_mode)  # after locking the memory (~0.2 s): on time from now
    print(f"flexteleop rigsim: simulated rig on {opts.prefix}; clock {clock_mode}; {granted}", flush=True)
    try:
        while not stop.is_set():
            now_ns = time.monotonic_ns()
            inbox.poll(now_ns)
            if not claim.expire(now_ns) and claim.lost:  # its controller went silent: hold
                queue.clear()
                setpoint = Setpoint(np.array(acted), np.zeros(3))
            new = cast("P.ActuatorSetpoint | None", queue.take(acted))
            if new is not None:
                setpoint = Setpoint(np.array(new.position), np.array(new.velocity))
            sample = hands_sub.try_recv()
            if sample is not None:
                try:
                    hands = P.decode(sample.payload.to_bytes(), P.Hands)
                    sim.set_hands({h.hand_id: np.array(h.position) for h in hands.hands})
                except P.ProtocolError:
                    pass  # garbage: the camera keeps the hands it had
            meas = sim.step(setpoint)
            if new is not None and not meas.status.holding:
                acted = new.position
            lost = lost_reason if claim.lost else ""
            pub.put(P.encode(measurement_message(meas, sender, seq, claim.controller, claim.foreign, lost)))
            seq += 1
            if seq % PROMOTE_EVERY == 0:  # Zenoh's threads of links opened since (scheduling)
                promote_new_threads()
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
    cfg: RigConfig,
    opts: BusOptions,
    duration_s: float | None,
    clock_mode: str = "sleep",
    realtime: bool = True,
    claim_timeout_s: float = CLAIM_TIMEOUT_S,
) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return run_rig_node(
        cfg,
        opts,
        duration_s=duration_s,
        stop=stop,
        clock_mode=clock_mode,
        realtime=realtime,
        claim_timeout_s=claim_timeout_s,
    )
