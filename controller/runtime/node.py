"""``flexteleop controller``: the 1 kHz controller process on the bus.

Each period (wall clock, :class:`~controller.runtime.clock.PeriodicClock`):

1. take the latest valid inputs (operator command of the lease holder, hands, e-stop, reset) and
   the rig's newest measurement (:meth:`rigsim.plant.Plant.receive`); everything malformed was
   already dropped and counted by reason;
2. watchdog: no operator command for ``watchdog_s`` -> ``stale_input``: the desired velocity
   ramps to zero through the 1.4 Hz input filter (started at the last command, so no jump);
3. the pipeline (:mod:`controller.control.pipeline`) -> desired actuator states;
4. the supervisor (:mod:`controller.runtime.supervisor`, pure): the limit checker (docs/rig.md:
   desired and measured actuators beyond range x (1 - margin), desired speeds beyond their
   limits, strains beyond strain_max), an inversion error, or no rig measurement for
   ``rig_timeout_s`` -> latched e-stop with its reason; the rig is then sent a hold setpoint
   (last position, zero velocity) and commands are ignored until a ``reset`` from the lease
   holder, accepted only at rest. What the rig reports is checked against what was sent
   (:meth:`~controller.runtime.supervisor.Supervisor.check_rig`: foreign setpoints, another
   controller's claim, a refused setpoint, encoders away from the setpoint). A lost rig is sent
   nothing (it holds by its own claim timeout, ``controller_lost``), and nothing either once it
   is back (a stalled rig working through its backlog of setpoints, or a restarted rig) until
   the reset: a hold sent at one of its measurements would lag the position its backlog took it
   to (measured: 2.9 mm behind after a 0.3 s stall of the rig process, refused there as a jump).
   The reset needs the rig measured at rest, so the controller restarts exactly where it stands;
5. send the setpoint to the plant (:meth:`rigsim.plant.Plant.send`); every ``1/state_hz`` the
   controller state (built in the period's slack,
   on this thread: no other Python thread runs at 1 kHz, see :class:`controller.wire.bus.Inbox`).

The plant (``NodeOptions.plant``, ``--plant``): ``bus`` -- a rig process or a real rig on the bus
(:class:`controller.runtime.zenoh_plant.ZenohPlant`); ``inprocess`` -- the simulated rig in this
process (:class:`rigsim.simulator.RigSim`; its camera sees the hands the operator sent; a rig on
the bus gets them from the controller, ``controller/hands``: only the lease holder's); or any
:class:`rigsim.plant.Plant` given to the node (tests: :class:`rigsim.scripted_plant.ScriptedPlant`).
"""

from __future__ import annotations

import itertools
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from controller.control import _pipeline as KP
from controller.control import feasibility as FE
from controller.control.avoidance import load_preset
from controller.control.inversion import InversionError
from controller.control.pipeline import Pipeline
from controller.control.status import period_status
from controller.control.weights import load_default_weights
from controller.runtime.clock import LatenessHistogram, PeriodicClock, StepStats
from controller.runtime.events import EventLog, StateEvents, who
from controller.runtime.params import ParamStore
from controller.runtime.scheduling import PROMOTE_EVERY, promote_new_threads, realtime_setup, realtime_teardown
from controller.runtime.supervisor import Limits, Supervisor
from controller.runtime.zenoh_plant import ZenohPlant
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, Inbox, new_sender_id, open_session
from rigsim.config import RigConfig
from rigsim.model import RobotModel
from rigsim.plant import Plant, Setpoint, SimulatedPlant

LINK_POINTS = 13  # points per link polyline in the state (smooth with a spline on screen)
REST_SPEED = 1e-3  # [m/s, rad/s]: below this the robot counts as at rest (reset, mode switch)
# no measurement for this long is rig_lost: 2.4x the longest silence of a rig process measured
# with a browser on the console and a CPU hog (42 ms in 2 minutes, `flexteleop bench --only
# system --rig-process --hog`; 123 ms before Zenoh's later threads got the loop's priority).
# The robot's own safety does not wait for it: the rig holds 20 ms after its last setpoint.
RIG_TIMEOUT_S = 0.1
# The 50 Hz state is built in the slack of a period, after its setpoint has gone; measured with
# a CPU hog, building it whole took 0.7-0.9 ms and was a third of the loop's overruns (each one
# late-starting the next). So its parts are spread: the links' polylines (~0.2 ms) in the
# period before, and the timing percentiles (~0.16 ms) at a tenth of the state rate (5 Hz).
TIMING_EVERY = 10  # states between two refreshes of each timing percentile (5 Hz)
TIMING_PARTS = 5  # the percentiles are refreshed one part a period (_refresh_timing)
# [s] between two publications of the parameters in force (controller/params_values; ~30 us of a
# period that builds no state part): a recorder started at any time has them within this long
PARAMS_EVERY_S = 1.0


@dataclass
class NodeOptions:
    watchdog_s: float = 0.2
    rig_timeout_s: float = RIG_TIMEOUT_S
    state_hz: float = 50.0
    preset: str = "table3"
    inversion: str = "flexible"
    clock: str = "sleep"  # controller.runtime.clock.PeriodicClock mode
    plant: str = "bus"  # "bus" (a rig process or a real rig) or "inprocess" (module doc)
    realtime: bool = True  # ask the OS for SCHED_FIFO and locked memory (controller.runtime.scheduling)


def _vec3(v) -> tuple[float, float, float]:
    """Three numbers (a sequence or an array) as the message's 3-tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


class ControllerNode:
    def __init__(
        self, cfg: RigConfig, bus: BusOptions, options: NodeOptions | None = None, plant: Plant | None = None
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.opt = options or NodeOptions()
        if self.opt.plant not in ("bus", "inprocess"):
            raise ValueError(f"NodeOptions.plant must be 'bus' or 'inprocess', got {self.opt.plant!r}")
        self._plant = plant
        self.sender = new_sender_id("controller")
        self.pipeline = Pipeline(
            cfg, load_preset(self.opt.preset), load_default_weights(), inversion=self.opt.inversion
        )
        self.inbox = Inbox()
        self.limits = Limits.from_config(cfg)
        self.sup = Supervisor(self.limits, watchdog_s=self.opt.watchdog_s, rig_timeout_s=self.opt.rig_timeout_s)
        self.stats = StepStats()
        self.lateness = StepStats()
        self.lateness_total = LatenessHistogram()
        self.rig_gaps = LatenessHistogram()  # [us] between two measurements, as the loop received them
        self._timing_cache: tuple[float, ...] = (0.0,) * 9
        # [us] from an operator command's stamp to the setpoint it first shaped (the sender's and this
        # process's monotonic clocks: one machine; a remote console's clock is not this one's)
        self.cmd_latency = StepStats(512)
        self.stop = threading.Event()
        self._last_ee: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._last_markers: list = []
        self._at_rest = True
        self._reset_verdict: P.ResetVerdict | None = None  # the last reset acted on, for the state
        self.events = EventLog(self.sender, None)  # published once the loop's session is open
        self._params_seq = itertools.count()  # controller/params_values sequence numbers
        self._draw_models: dict[tuple[int, int], RobotModel] = {}  # for drawing the links
        self.granted = ""  # what the OS granted the loop (controller.runtime.scheduling.realtime_setup)
        self.on_ready: Callable[[ControllerNode], None] | None = None  # called once, right before period 1

    # --- inputs (run on the loop's thread, inside Inbox.poll): the supervisor decides ----------
    @property
    def estop_reason(self) -> str:
        return self.sup.estop_reason

    def _accept_authorized(self, msg: P.Message) -> str | None:
        """Commands and hands: only from the lease holder, with its token."""
        return self.sup.authorize(msg.sender, msg.token, time.monotonic_ns())  # type: ignore[attr-defined]

    def _accept_lease(self, msg: P.Message) -> str | None:
        assert isinstance(msg, P.Lease)
        return self.sup.accept_lease(msg.sender, msg.token, msg.action, msg.duration_s, time.monotonic_ns())

    def _accept_estop(self, msg: P.Message) -> str | None:
        """Latched here, not from ``Inbox.latest``: two e-stops in one period both count."""
        assert isinstance(msg, P.EStop)
        return self.sup.accept_estop(msg.sender, msg.seq, msg.reason)

    def _accept_reset(self, msg: P.Message) -> str | None:
        assert isinstance(msg, P.Reset)
        return self.sup.accept_reset(msg.sender, msg.seq, msg.token, time.monotonic_ns())

    # --- the loop -------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> int:
        session = open_session(self.bus, "controller")
        inbox = self.inbox
        # polled in this order each period: a lease taken in the same period as the first
        # command is in force before that command is checked
        inbox.subscribe(session, self.bus, "console/lease", self._accept_lease)
        inbox.subscribe(session, self.bus, "console/cmd", self._accept_authorized)
        inbox.subscribe(session, self.bus, "console/hands", self._accept_authorized)
        inbox.subscribe(session, self.bus, "controller/estop", self._accept_estop)
        inbox.subscribe(session, self.bus, "controller/reset", self._accept_reset)
        dt = self.cfg.servo_period_s
        plant = self._make_plant(session, dt)
        feed_hands = plant.set_hands if isinstance(plant, SimulatedPlant) else None
        self.params = ParamStore(self.pipeline, lambda: self._at_rest)
        self._pub_params = session.declare_publisher(P.key(self.bus.prefix, "controller/params_values"))
        params_every = max(1, int(round(PARAMS_EVERY_S / dt)))
        queryable = session.declare_queryable(P.key(self.bus.prefix, "controller/params"), self._on_params)
        pub_state = session.declare_publisher(P.key(self.bus.prefix, "controller/state"))
        pub_events = session.declare_publisher(P.key(self.bus.prefix, "controller/events"))
        self.events.attach(pub_events.put)
        state_events = StateEvents()
        # the holder's hands, as accepted, for a rig on the bus whose camera simulates them
        pub_hands = (
            None if feed_hands is not None else session.declare_publisher(P.key(self.bus.prefix, "controller/hands"))
        )
        seq_hands = 0
        # a rig on the bus takes the newest setpoint once a period: catch up at half-period spacing
        burst = 0.0 if isinstance(plant, SimulatedPlant) else 0.5 * dt
        pipe = self.pipeline
        y = pipe.reset(np.zeros(3)).tolist()
        q_a = qd_a = (0.0, 0.0, 0.0)  # last accepted desired actuators (Python floats)
        zero3 = (0.0, 0.0, 0.0)
        out_buf = pipe.out  # the fused step's outputs (controller.control._pipeline OUT_* layout)
        good = np.zeros_like(out_buf)  # the outputs of the last successful period
        have_out = False
        i_sp = KP.OUT_Q_A  # out_buf[i_sp : i_sp + 6] = [q_a, q_a']
        last_reset: object = None  # the reset message acted on last (each accepted one is new)
        last_cmd = zero3
        last_cmd_msg: object = None  # the operator command whose latency was measured last
        stale = True
        state_every = max(1, int(round(1.0 / (self.opt.state_hz * dt))))
        seq_state = 0
        meas = None  # the newest measurement from the plant, received at t_meas [ns]
        t_meas = 0
        k = 0
        rig_seen = False  # the pipeline starts from the rig's first measurement
        was_connected = False
        silent = False  # the rig came back after rig_lost: it holds by itself until the reset (no setpoint)
        me = self.sender
        sup = self.sup
        latest, received, poll = inbox.latest, inbox.received_ns, inbox.poll
        hands_src: object = None
        hands = np.zeros((0, 3))
        perf_ns, mono_ns, encode = time.perf_counter_ns, time.monotonic_ns, P.encode
        receive, send = plant.receive, plant.send
        self.granted = realtime_setup(self.opt.realtime, spinning=self.opt.clock == "busy")
        if self.on_ready is not None:
            self.on_ready(self)
        # the first deadline from now: locking the memory (realtime_setup) takes ~0.2 s here, which
        # would otherwise start the loop 0.2 s behind (100 ms caught up, the rest lost)
        clock = PeriodicClock(dt, self.opt.clock, burst_spacing_s=burst)
        encode(self._state(0, True, False, y, None, None, clock, pipe.inversion.q.copy(), hands, np.array(y), None))
        clock = PeriodicClock(dt, self.opt.clock, burst_spacing_s=burst)  # the state's first build (~6 ms) done
        t_start = time.perf_counter()
        q_next, links_next = None, None  # the next state's coordinates and links (built a period ahead)
        try:
            while not self.stop.is_set():
                t0 = perf_ns()
                now = mono_ns()
                self.params.apply_pending()
                sup.begin(now)
                poll(now)
                reset_msg = latest.get("controller/reset")
                new_meas = receive()
                if new_meas is not None:
                    if meas is not None:
                        self.rig_gaps.add((now - t_meas) * 1e-3)
                    meas, t_meas = new_meas, now
                    sup.measured(new_meas.t_s, new_meas.encoders)
                # the inbox decodes each key as its protocol.KEYS message only
                cmd = cast("P.OperatorCommand | None", latest.get("console/cmd"))
                hands_msg = cast("P.Hands | None", latest.get("console/hands"))
                t_cmd = received.get("console/cmd", 0)
                # rig connection and the measured limits
                rig_connected = sup.rig_link(meas is not None, t_meas, now)
                if rig_connected and meas is not None:  # (never connected without a measurement)
                    if not rig_seen:
                        rig_seen = True
                        y = pipe.reset(meas.encoders[:3].copy()).tolist()
                        q_a = tuple(meas.encoders[:3].tolist())
                    elif not was_connected:  # back after rig_lost (a restarted rig?): checked where it is
                        silent = True
                        q_a, qd_a = tuple(meas.encoders[:3].tolist()), zero3
                    sup.check_measured(meas.encoders, meas.strains)
                    if new_meas is not None:  # what the rig reports against the setpoint sent last
                        sup.check_rig(new_meas.status, me, new_meas.encoders, q_a, new_meas.t_s, now)
                was_connected = rig_connected
                if reset_msg is not last_reset:  # e-stops latched in poll (_accept_estop)
                    last_reset = reset_msg
                    verdict = sup.take_reset(rig_connected)
                    if verdict is None:  # cleared: at rest by the encoders, so start where the rig is
                        silent = False
                        start = meas.encoders[:3].copy() if meas is not None else np.array(q_a)
                        y = pipe.reset(start).tolist()
                        q_a, qd_a = tuple(start.tolist()), zero3
                    elif verdict[0] != "not_latched":
                        inbox.drop(verdict[0] if verdict[0] == "estop_after_reset" else f"reset_refused: {verdict[0]}")
                    self._reset_verdict = self._verdict(cast("P.Reset", reset_msg), verdict)
                    self._say_reset(self._reset_verdict)
                # operator input and watchdog
                # a command acts while its sender still holds the lease (a release stops it now)
                if cmd is not None and sup.command_fresh(cmd.sender, cmd.token, t_cmd, now) and cmd.deadman:
                    u, source = cmd.velocity, cmd.source
                    stale = False
                    last_cmd = u
                else:
                    if not stale:
                        pipe.start_input_ramp(np.array(last_cmd))
                        stale = True
                    u, source = zero3, "gamepad"
                if hands_msg is not hands_src:  # a new hands message: its array, once
                    hands_src = hands_msg
                    rows = [[*h.position, h.radius] for h in hands_msg.hands] if hands_msg is not None else []
                    hands = np.array(rows, dtype=float).reshape(-1, 3)
                    if hands_msg is not None:  # what the simulated camera sees: only the holder's hands
                        if feed_hands is not None:
                            feed_hands({h.hand_id: np.array(h.position) for h in hands_msg.hands})
                        elif pub_hands is not None:
                            pub_hands.put(
                                encode(P.Hands(sender=me, seq=seq_hands, stamp_ns=now, hands=hands_msg.hands))
                            )
                            seq_hands += 1
                if rig_seen and not sup.estop_reason:
                    try:
                        pipe.step_into(u, source, hands)
                        have_out = True
                        good[:] = out_buf
                        a0, a1, a2, d0, d1, d2 = out_buf[i_sp : i_sp + 6].tolist()
                        if sup.check_desired((a0, a1, a2), (d0, d1, d2)):
                            q_a, qd_a = (a0, a1, a2), (d0, d1, d2)
                            y = out_buf[KP.OUT_Y_D : KP.OUT_Y_D + 3].tolist()
                    except InversionError as exc:
                        sup.latch(f"inversion: {exc}")
                if sup.estop_reason:
                    qd_a = zero3
                self._at_rest = abs(qd_a[0]) < REST_SPEED and abs(qd_a[1]) < REST_SPEED and abs(qd_a[2]) < REST_SPEED
                if rig_connected and not silent:  # a lost rig holds by its own claim timeout (module doc)
                    send(Setpoint(q_a, qd_a))
                    if cmd is not last_cmd_msg and not stale:  # this command's first setpoint
                        last_cmd_msg = cmd
                        lat_us = (mono_ns() - cmd.stamp_ns) * 1e-3  # type: ignore[union-attr]
                        if 0.0 <= lat_us < 1e7:
                            self.cmd_latency.add(lat_us)
                self.stats.add((perf_ns() - t0) * 1e-3)
                if k % state_every == state_every - 1:  # the next state's links, this period
                    q_next = pipe.inversion.q.copy()
                    links_next = self._links(q_next)
                if k % state_every == 0:
                    # the state is built here, after the setpoint left, in the period's slack:
                    # a thread of its own would contend for the GIL with this loop (_refresh_timing)
                    out = pipe.output(good) if have_out else None
                    y_user = good[KP.OUT_Y_USER : KP.OUT_Y_USER + 3].copy() if have_out else np.array(y)
                    q, links = (q_next, links_next) if links_next is not None else (pipe.inversion.q.copy(), None)
                    row = good if have_out else None
                    state = self._state(seq_state, stale, rig_connected, y, out, meas, clock, q, hands, y_user, row,
                                        links)  # fmt: skip
                    pub_state.put(encode(state))
                    sup.published(state.estop)
                    for kind, text in state_events.observe(state, now * 1e-9, sup.estop_by):
                        self.events.emit(kind, text)  # transitions only: most states say nothing
                    seq_state += 1
                if (k + state_every // 2) % PROMOTE_EVERY == 0:  # Zenoh's threads of links opened
                    promote_new_threads()  # since (scheduling), in a period that builds no state part
                if k % state_every == state_every // 4 and (part := (k // state_every) % TIMING_EVERY) < TIMING_PARTS:
                    self._refresh_timing(part)  # nor a state part, nor the promotion
                if k % params_every == 3 * state_every // 4:  # nor the timing: the values in force
                    self._put_params()
                k += 1
                if duration_s is not None and time.perf_counter() - t_start >= duration_s:
                    break
                late_us = clock.wait() * 1e-3
                self.lateness.add(late_us)
                self.lateness_total.add(late_us)
        finally:
            realtime_teardown()
            self.stop.set()
            inbox.close()
            queryable.undeclare()
            self._pub_params.undeclare()
            plant.close()
            pub_state.undeclare()
            self.events.attach(None)
            pub_events.undeclare()
            if pub_hands is not None:
                pub_hands.undeclare()
            session.close()
        return 0

    def _put_params(self, changed_by: str = "", before: dict | None = None) -> None:
        """The parameters in force on ``controller/params_values`` (:class:`P.ParamsValues`):
        after a set of ``changed_by`` (``before``: the values before it), or the periodic one."""
        values = {k: _plain(v) for k, v in self.params.snapshot().items()}
        previous = {k: _plain(v) for k, v in (before or {}).items() if values.get(k) != _plain(v)}
        seq = next(self._params_seq)  # the loop's periodic put and a set's (the queryable's thread)
        msg = P.ParamsValues(sender=self.sender, seq=seq, stamp_ns=time.monotonic_ns(), values=values,
                             preset=self.opt.preset[-64:] or "table3", changed_by=changed_by[:64],
                             previous=previous)  # fmt: skip
        self._pub_params.put(P.encode(msg))

    def _say_params(self, sender: str, before: dict, after: dict) -> None:
        changed = [f"{k}: {before.get(k)} -> {v}" for k, v in after.items() if before.get(k) != v]
        if changed:
            self.events.emit("params", f"{who(sender)} set {'; '.join(changed)}")

    def _say_reset(self, v: P.ResetVerdict) -> None:
        if v.result == "cleared":
            self.events.emit("reset", f"reset by {who(v.sender)}: the e-stop is cleared")
        elif v.result != "not_latched":
            self.events.emit("reset", f"reset by {who(v.sender)} refused ({v.result}): {v.detail}")

    @staticmethod
    def _verdict(msg: P.Reset, verdict: tuple[str, str] | None) -> P.ResetVerdict:
        """What the state tells the sender of the reset ``msg`` about it."""
        result, detail = ("cleared", "") if verdict is None else verdict
        return P.ResetVerdict(sender=msg.sender, seq=msg.seq, result=result, detail=detail[:256])  # type: ignore[arg-type]

    def _on_params(self, query) -> None:
        """The parameter queryable (runs in a Zenoh thread): validate, queue, reply."""
        try:
            req = P.decode(bytes(query.payload.to_bytes()) if query.payload else b"", P.ParamsRequest)
        except P.ProtocolError as exc:
            self.inbox.drop(exc.reason)
            errors = {"request": f"{exc.reason}: {exc.detail}"[:512]}
            ok, zd = False, None
        else:
            zd = None
            try:
                refused = self._params_refusal(req) if req.op == "set" else None
                if req.op == "get":
                    errors, zd = {}, None
                elif refused:
                    errors = refused
                else:
                    before = self.params.snapshot() if req.op == "set" else {}
                    errors, zd = self.params.request(dict(req.values), req.force, check=req.op == "check")
                    if req.op == "set" and not errors:
                        self.params.wait_applied(0.1)  # the reply's values: those now in force
                        self._say_params(req.sender, before, self.params.snapshot())
                        self._put_params(req.sender, before)
                if req.op == "set" and errors:
                    self.events.emit("refused", f"parameter set by {who(req.sender)} refused: {_first(errors)}")
            except Exception as exc:  # noqa: BLE001 - a bad request must get an answer, not kill the thread
                errors = {"request": f"{type(exc).__name__}: {exc}"[:512]}
            ok = not errors
        values = {k: (v if not isinstance(v, tuple) else list(v)) for k, v in self.params.snapshot().items()}
        reply = P.ParamsReply(
            sender=self.sender,
            seq=0,
            stamp_ns=time.monotonic_ns(),
            ok=ok,
            values=values,
            errors={k: v[:512] for k, v in errors.items()},
            specs=self.params.specs(),
            zero_dynamics=zd,
        )
        query.reply(query.key_expr, P.encode(reply))

    def _params_refusal(self, req: P.ParamsRequest) -> dict[str, str] | None:
        """The supervisor's verdict on a parameter set (runs in the queryable's thread)."""
        refused = self.sup.params_refusal(req.sender, req.token, req.values, time.monotonic_ns())
        if refused:
            self.inbox.drop("no_authority")
        return refused

    def _draw_model(self, model):
        """A model of the same variant for drawing the links: its workspace is never the one the
        inversion keeps between periods."""
        key = (model.n2, model.n3)
        if key not in self._draw_models:
            self._draw_models[key] = RobotModel(self.cfg, model.n2, model.n3)
        return self._draw_models[key]

    def _make_plant(self, session, period_s: float) -> Plant:
        if self._plant is not None:
            return self._plant
        if self.opt.plant == "inprocess":
            from rigsim.simulator import RigSim  # the compiled rig only where it runs

            return RigSim(self.cfg)
        return ZenohPlant(session, self.bus, self.inbox, self.sender, period_s, self.opt.rig_timeout_s)

    def _links(self, q) -> list:
        """The inverse model's links 1-3 as polylines at coordinates ``q`` (lists of [x, y] [m]:
        lists of lists encode like the schema's tuples, at a fraction of the cost of building them)."""
        model = self._draw_model(self.pipeline.inversion.model)
        return [model.link_polyline(link, q, LINK_POINTS).tolist() for link in (1, 2, 3)]

    def _refresh_timing(self, part: int) -> None:
        """Refresh part ``part`` (0 .. TIMING_PARTS - 1) of the timing's percentiles [us]: the
        step's (p50, p99, max), the lateness's (p50, p99), the whole run's lateness p99, the
        rig's silences p99. Each is a partial sort of up to 2048 values: 0.1-0.5 ms of this VM
        under load, so the loop refreshes one part in a period that builds no part of the state
        (together they made the state's period overrun)."""
        c = list(self._timing_cache)
        if part == 0:
            c[0:3] = self.stats.summary()
        elif part == 1:
            c[3:5] = self.lateness.summary()[:2]
        elif part == 2:
            c[5] = self.lateness_total.percentile(99)
        elif part == 3:
            c[6] = self.rig_gaps.percentile(99)
        else:
            c[7:9] = self.cmd_latency.summary()[:2]
        self._timing_cache = tuple(c)

    def _state(self, seq, stale, rig_connected, y, out, meas, clock, q, hands, y_user, row,
               links=None) -> P.ControllerState:  # fmt: skip
        """The controller state message of this period (``out``: the last good pipeline output
        or None, ``row`` its out row; ``q``: the inverse model's coordinates; ``y_user``: the
        unavoided path; ``links``: :meth:`_links` of ``q`` if already built)."""
        p50, p99, mx, late50, late99, late_total99, gap99, cmd50, cmd99 = self._timing_cache
        inv = self.pipeline.inversion
        links = links if links is not None else self._links(q)
        if meas is not None and meas.camera is not None:  # the newest frame's markers stay on screen
            self._last_markers = [(int(k), float(p[0]), float(p[1])) for k, p in meas.camera.hands.items()]
        markers = self._last_markers
        cps = out.control_points if out is not None else np.zeros((0, 2))
        d = out.critical_distance_m if out is not None and np.isfinite(out.critical_distance_m) else 1e6
        if meas is not None and meas.camera is not None:
            self._last_ee = tuple(meas.camera.ee_pose.tolist())
        ee = self._last_ee
        with self.inbox.lock:
            dropped = dict(self.inbox.dropped)
        status, detail, scale = self._status(stale, row)
        return P.ControllerState(
            sender=self.sender,
            seq=seq,
            stamp_ns=time.monotonic_ns(),
            mode=inv.mode,
            estop=bool(self.estop_reason),
            estop_reason=self.estop_reason[:512],
            stale_input=stale,
            rig_connected=bool(rig_connected),
            authority=self.sup.lease.holder(time.monotonic_ns()),
            y_desired=_vec3(y),
            y_model=_vec3(out.y_model if out else y),
            ee_measured=_vec3(ee),
            q=[float(v) for v in q],
            control_points=cast("list[tuple[float, float]]", np.asarray(cps, dtype=float).reshape(-1, 2).tolist()),
            critical_distance_m=float(min(d, 1e6)),
            critical_pair=out.critical_pair if out is not None else (-1, -1),
            b_pi=float(out.b_pi) if out is not None else 1.0,
            braking=_vec3(out.braking if out is not None else np.ones(3)),
            residuals=(0.0, 0.0),
            timing=P.StepTiming(
                p50_us=min(p50, 1e7),
                p99_us=min(p99, 1e7),
                max_us=min(mx, 1e7),
                period_error_p50_us=min(late50, 1e7),
                period_error_p99_us=min(late99, 1e7),
                overruns=clock.overruns,
                periods=self.lateness_total.n,
                period_error_p99_total_us=min(late_total99, 1e7),
                caught_up=clock.caught_up,
                lost_periods=clock.lost_periods,
                rig_gap_p99_us=min(gap99, 1e7),
                rig_gap_max_us=min(self.rig_gaps.max_us, 1e7),
                command_latency_p50_us=min(cmd50, 1e7),
                command_latency_p99_us=min(cmd99, 1e7),
            ),
            dropped=dropped,
            links=links,
            y_unavoided=_vec3(y_user),
            hands=hands[:32].tolist(),
            markers=markers[:32],
            zone_radius_m=float(self.pipeline.avoidance.params.rho_m),
            joints=[
                (float(q[0]), 0.0),
                (float(self.cfg.geometry.slider_b_offset_m + q[1]), 0.0),
                links[0][-1],
                links[1][-1],
                links[2][-1],
            ],
            ranges=self.limits.full_range,
            status=status,  # type: ignore[arg-type]  # one of P.STATUS_CODES (controller.control.status)
            status_detail=detail[:512],
            command_scale=scale,
            reset_verdict=self._reset_verdict,
        )

    def _status(self, stale: bool, row) -> tuple[str, str, float]:
        """The period's status code, its detail and the feasibility stage's factor s * mu."""
        if self.estop_reason:
            return "estop", self.estop_reason, 0.0
        if row is None:
            return "ok", "", 1.0
        f = row[KP.OUT_FEAS : KP.OUT_FEAS + FE.OUT_SIZE]
        scale = float(min(max(f[FE.OUT_SCALE] * f[FE.OUT_RATE], 0.0), 1.0))
        if stale:
            return "stale_input", f"no operator command for {self.opt.watchdog_s:g} s (or the lease ended)", scale
        prm = self.pipeline.avoidance.params
        code, detail = period_status(row, prm.rho_m, prm.v_max_m_per_s)
        return code, detail, scale


def _plain(v):
    """A parameter value as the message carries it (a tuple of numbers as a list)."""
    return list(v) if isinstance(v, tuple) else v


def _first(errors: dict[str, str]) -> str:
    k, v = next(iter(errors.items()))
    return f"{k}: {v}" + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")


def main_controller(cfg: RigConfig, bus: BusOptions, options: NodeOptions, duration_s: float | None) -> int:
    node = ControllerNode(cfg, bus, options)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop.set())
    plant = "the simulated rig in this process" if options.plant == "inprocess" else "the rig on the bus"
    node.on_ready = lambda n: print(
        f"flexteleop controller: 1 kHz on {bus.prefix}, {plant}; clock {options.clock}; {n.granted}", flush=True
    )
    return node.run(duration_s)
