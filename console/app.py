"""The console process: a viser server that shows the controller's state and sends the
operator's input (``flexteleop console``; ``python -m console``).

A UI thread runs at ``ui_hz``: it draws the newest controller state (scene, panel, plots) at
most ``draw_hz`` (30) times a second, and only where something drawn moved (a robot at rest
costs the browser no frames: in a software-rendering browser every frame is a full render and
a read-back of the canvas),
reads the operator's input (gamepad or the mouse target) and hands the command to
:class:`console.link.ConsoleLink`, which publishes it at 100 Hz with the lease. The console
computes no control: velocities come from the input mapping (:mod:`console.inputs`), the
controller filters, avoids, brakes and inverts.

Who may act: a tab operates once it pressed Take control and the controller's state names this
console as the lease holder (:class:`console.inputs.Authority`: a press while another console
or tool holds the lease is refused, and nothing is left pending). On the secure bus, and for a
page served beyond loopback, a tab must first give the operator token
(:class:`console.inputs.TabTokens`; ``--trust-loopback`` waives it for a page on loopback). The
E-STOP acts from every tab.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
import secrets
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Literal

import viser

from console import jobs
from console import words as W
from console.drawn import install as install_frame_counter
from console.gamepad import Gamepad
from console.hand_script import load_hand_script, scenario_names
from console.inputs import Authority, GamepadInput, GamepadMapping, InputConfigError, MouseLaw, TabTokens, holder_name
from console.link import ConsoleLink
from console.panels import Panels
from console.scene import Z_LINKS, RobotScene
from controller.wire import protocol as P
from controller.wire.bus import BusOptions
from rigsim.errors import FlexTeleopError

RECORDINGS = Path("recordings")
STATE_FRESH_S = 0.5  # an older controller state names no holder (the panel says "not connected")
BANNER = {"green": "#2a7a2a", "blue": "#2a4f8a", "amber": "#a86400", "red": "#b02020"}  # the mode banner's colours
RESET_ANSWER_S = 1.0  # [s]: the controller answers a reset in its next state (20 ms); after this, nobody did
# the controller's answer to a reset (controller_state.reset_verdict), for the tab that pressed it
RESET_WORDS = {
    "cleared": ("E-stop reset", "the robot follows your commands again", "green"),
    "not_latched": ("Nothing to reset", "no e-stop is latched", "blue"),
    "too_soon": ("Reset refused: the e-stop has only just latched", "press Reset again in a moment", "yellow"),
    "moving": ("Reset refused: the robot is still moving", "{detail}; wait until it stands, then Reset", "yellow"),
    "no_rig": ("Reset refused: no rig measurement", "the rig is not connected; check it, then Reset", "red"),
    "estop_after_reset": ("Reset refused: an E-STOP came at the same moment", "press Reset again", "yellow"),
}


def _yaw_of(wxyz) -> float:
    w, x, y, z = (float(v) for v in wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class ConsoleApp:
    def __init__(
        self,
        bus: BusOptions,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        ui_hz: float = 60.0,
        draw_hz: float = 30.0,
        gamepad: bool = True,
        mapping: GamepadMapping | None = None,
        mouse: MouseLaw | None = None,
        operator_token: str | None = None,
    ) -> None:
        self.bus = bus
        self.tokens = TabTokens(operator_token)
        self.link = ConsoleLink(bus)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        if port and self.server.get_port() != port:  # viser moves on to the next free port, silently
            self.server.stop()
            self.link.close()
            raise FlexTeleopError(f"the web port {port} on {host} is in use (another console?); choose one with --port")
        self.server.gui.set_panel_label("flexteleop")
        self.authority = Authority(self.link.sender)
        self._reset_asked: tuple[int | None, int, float] | None = None  # (tab, reset seq, when [s]) awaiting an answer
        self.mapping = mapping or GamepadMapping.load()
        self.mouse = mouse or MouseLaw()
        self.gamepad = Gamepad(self.mapping.raw_axes, self.mapping.raw_buttons) if gamepad else None
        self.pad = GamepadInput(self.mapping)  # deadman arming, e-stop presses, the live indicator
        self.source: Literal["mouse", "gamepad"] = "mouse"
        self.scenario_names = scenario_names()
        self.scene = RobotScene(self.server, may_operate=self.authority.may_operate)
        self.panels = Panels(self.server, self)
        self.panels.gamepad_map.content = self.mapping.describe()
        self.ui_dt = 1.0 / ui_hz
        # the scene is redrawn with the newest state at most this often: every update is a render
        # of the whole scene in the browser (software rendering on this project's 2-core target)
        self.draw_hz = draw_hz
        self._credit, self._last_tick = 1.0, time.monotonic()
        self.screen_times: deque[float] = deque(maxlen=200)
        self.screen_count = 0  # controller states drawn so far
        self._last_seq = -1
        self._last_state_sender = ""
        self._params_built = False
        self._stop = threading.Event()
        self._job: jobs.Job | None = None
        self._recording: jobs.Job | None = None
        self._hand_script: tuple[list, float, float] | None = None
        self._target = self.server.scene.add_transform_controls(
            "/target",
            scale=0.2,
            active_axes=(True, True, False),
            depth_test=False,
            position=(0.0, 0.0, Z_LINKS),
        )
        self._dragging = False
        self._drag_pose: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # the operator's handle
        self._target.on_update(self._on_target)
        self.server.on_client_disconnect(lambda client: self._client_lost(client.client_id))
        self._banners: dict[int, list] = {}  # tab -> [its banner's handle, the html it shows]
        self._banner_lock = threading.Lock()
        self.server.on_client_connect(self._client_seen)
        self._ee_track: deque[tuple[float, float, float]] = deque()  # (t [s], x, y [m]) of the drawn states
        self._rec_t0 = 0.0
        if self.tokens.required:
            self.server.on_client_connect(self._ask_token)
        self._thread = threading.Thread(target=self._run, name="console-ui", daemon=True)
        self._params_lock = threading.Lock()
        self._params_pending: dict[str, tuple[object, str]] = {}
        self._params_wake = threading.Event()
        self._params_thread = threading.Thread(target=self._send_params, name="console-params", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def start(self) -> ConsoleApp:
        self._thread.start()
        self._params_thread.start()
        return self

    # --- authority --------------------------------------------------------------------------
    def _notify(
        self,
        client_id: int | None,
        title: str,
        body: str,
        colour: Literal["blue", "green", "red", "yellow"] = "blue",
    ) -> None:
        client = self.server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification(title, body, auto_close_seconds=4.0, color=colour)

    def _operator_only(self, client_id: int | None, what: str) -> bool:
        if self.authority.may_operate(client_id) or client_id is None:
            return True
        self._notify(client_id, "Watching", f"take control to {what}", "yellow")
        return False

    def _trusted_only(self, client_id: int | None, what: str) -> bool:
        if client_id is None or self.tokens.trusted(client_id):
            return True
        self._notify(client_id, "Watching", f"enter the operator token to {what}", "yellow")
        return False

    def _ask_token(self, client) -> None:
        """A tab of a console that asks for the operator token (the secure bus, or a page served
        beyond loopback): a field of its own (no other tab sees what is typed); until the token
        is given, the tab only watches (and may press E-STOP)."""
        field = client.gui.add_text("Operator token", initial_value="", hint="given at the console's start")

        def _offered(event) -> None:
            # the text arrives as it is typed: say nothing until it matches (a "wrong" per
            # keystroke would be noise, and would tell a guesser how far it got)
            if self.tokens.offer(client.client_id, field.value):
                field.remove()
                self._notify(client.client_id, "Operator token accepted", "this tab may take control", "green")

        field.on_update(_offered)

    def _holder(self) -> str | None:
        """The lease holder the newest controller state names ("" nobody; None: no fresh state)."""
        s, age = self.link.latest()
        return s.authority if s is not None and age <= STATE_FRESH_S else None

    def _holder_words(self, holder: str | None) -> str:
        return holder_name(holder or "", self.link.sender)

    def take(self, client_id: int | None) -> None:
        """Take control for this tab (see :class:`console.inputs.Authority`). While another
        console or tool holds the controller's lease the press is refused, saying who operates,
        and nothing is left pending: this console asks for the lease only in answer to a press
        while it is free, so when the holder releases nobody here takes over unasked. "You
        operate" is said only once the controller's state names this console as the holder."""
        if client_id is None:
            return
        if not self.tokens.trusted(client_id):
            self._notify(client_id, "Watching", "enter the operator token (given at the console's start)", "yellow")
            return
        holder = self._holder()
        verdict = self.authority.take(client_id, holder, time.monotonic())
        if verdict in ("operating", "taking"):
            self._dragging = False
            self.link.set_operating(True)
            if verdict == "operating":
                self._notify(client_id, "You operate", "other tabs watch; release control when done", "green")
            else:
                self._notify(client_id, "Taking control", "waiting for the controller to grant the lease", "blue")
        elif verdict == "held":
            self._notify(
                client_id,
                f"{self._holder_words(holder)} operates — ask them to release",
                "this console takes the lease only when Take control is pressed while nobody holds it",
                "yellow",
            )
        elif verdict == "other_tab":
            self._notify(client_id, "Another tab operates", "it must release control first", "yellow")
        else:
            self._notify(client_id, "No controller", "no controller state: control cannot be taken", "red")

    def _observe_lease(self, now: float) -> None:
        """Each UI tick: the controller's word on this console's take (granted, or someone else
        holds the lease: this console stops asking)."""
        holder = self._holder()
        event = self.authority.observe(holder, now)
        if event is None:
            return
        what, client_id = event
        if what == "granted":
            self._notify(client_id, "You operate", "other tabs watch; release control when done", "green")
            return
        self._dragging = False
        if what == "lost":
            self.link.set_operating(False, release=False)  # the lease is another's: nothing to release
            self._notify(
                client_id,
                f"{self._holder_words(holder)} operates — ask them to release",
                "this console does not hold the lease; press Take control once it is free",
                "yellow",
            )
        else:
            self.link.set_operating(False)
            self._notify(
                client_id, "Control not granted", f"the controller did not grant the lease in {Authority.GRANT_S:g} s"
            )

    def release(self, client_id: int | None) -> None:
        if client_id is not None and self.authority.release(client_id):
            self._dragging = False
            self.link.set_operating(False)

    def _client_lost(self, client_id: int) -> None:
        self.tokens.forget(client_id)
        with self._banner_lock:
            self._banners.pop(client_id, None)
        if self.authority.lost(client_id):
            self._dragging = False
            self.link.set_operating(False)  # the command stops; the controller ramps to zero

    def set_source(self, client_id: int | None, source: str) -> None:
        if self._operator_only(client_id, "change the input"):
            # "gamepad" without a pad is refused: the input stays "mouse" and the panel says so
            why = "no gamepad found" if self.gamepad is not None else "gamepad disabled (--no-gamepad)"
            self.source = self.pad.choose(source, self.gamepad is not None and self.gamepad.connected, why)
            if self.source != source:
                self._notify(client_id, why.capitalize(), "staying on mouse", "yellow")
        if self.panels.source.value != self.source:
            self.panels.source.value = self.source

    def set_camera(self, client, preset: str) -> None:
        if client is not None:
            self.scene.set_camera(client, preset)

    # --- safety -----------------------------------------------------------------------------
    def estop(self, client_id: int | None) -> None:
        """Every press acts: any tab may stop the robot, watchers and tabs without the operator
        token included (a stop is never the wrong thing to let a watcher do)."""
        self.link.estop(f"console e-stop (client {client_id})")

    def reset(self, client_id: int | None) -> None:
        if self._operator_only(client_id, "reset the e-stop"):
            self._reset_asked = (client_id, self.link.reset(), time.monotonic())

    def _answer_reset(self, state: P.ControllerState | None, now: float) -> None:
        """Tell the tab that pressed Reset what the controller made of it, in words."""
        if self._reset_asked is None:
            return
        client_id, seq, t = self._reset_asked
        v = state.reset_verdict if state is not None else None
        if v is None or (v.sender, v.seq) != (self.link.sender, seq):
            if now - t > RESET_ANSWER_S:
                self._reset_asked = None
                self._notify(client_id, "No answer to the reset", "is the controller running?", "red")
            return
        self._reset_asked = None
        title, body, colour = RESET_WORDS.get(v.result, ("Reset refused", v.detail, "yellow"))
        self._notify(client_id, title, body.format(detail=v.detail), colour)  # type: ignore[arg-type]

    # --- parameters -------------------------------------------------------------------------
    def set_params(self, client_id: int | None, values: dict, group: str) -> None:
        """Queue a parameter set. A dragged slider sends many values from viser's thread pool,
        in no guaranteed order: one sender thread sends them in order, the newest value of
        each parameter winning, so the controller ends at the value the slider shows."""
        if not self._operator_only(client_id, "change parameters"):
            self.panels.refuse(group, "only the operating tab changes parameters")
            return
        with self._params_lock:
            for name, v in values.items():
                self._params_pending[name] = (v, group)
        self._params_wake.set()

    def _send_params(self) -> None:
        while not self._stop.is_set():
            self._params_wake.wait(0.2)
            self._params_wake.clear()
            with self._params_lock:
                pending, self._params_pending = self._params_pending, {}
            if not pending:
                continue
            reply = self.link.params("set", {k: v for k, (v, _) in pending.items()})
            with self._params_lock:
                newer = frozenset(self._params_pending)  # moved on while this set was under way
            for group in dict.fromkeys(g for _, g in pending.values()):
                self.panels.show_reply(reply, group, skip=newer)

    def check_weights(self, client_id: int | None, weights: list[float]) -> None:
        reply = self.link.params("check", {"redefinition.weights": weights})
        self.panels.show_verdict(reply)

    def apply_weights(self, client_id: int | None, weights: list[float], force: bool) -> None:
        if not self._operator_only(client_id, "change parameters"):
            self.panels.refuse("redefinition", "only the operating tab changes parameters")
            return
        reply = self.link.params("set", {"redefinition.weights": weights}, force=force)
        self.panels.show_verdict(reply)
        self.panels.show_reply(reply, "redefinition")

    # --- hands ------------------------------------------------------------------------------
    def add_hand(self, client_id: int | None, position: tuple[float, float] | None = None) -> int | None:
        if not self._operator_only(client_id, "add hands"):
            return None
        s, _ = self.link.latest()
        if position is None:  # beside the EE, outside its zone, for the operator to drag in
            x, y = (s.y_desired[0], s.y_desired[1]) if s is not None else (1.2, 0.5)
            position = (x + 0.15, y + 0.45)
        return self.scene.add_hand(position)

    def remove_hand(self, client_id: int | None) -> None:
        if self._operator_only(client_id, "remove hands") and self.scene.hands:
            self.scene.remove_hand(max(self.scene.hands))

    def play_hand_script(self, client_id: int | None, name: str) -> None:
        if name == "(none)" or not self._operator_only(client_id, "play hand scripts"):
            return
        try:
            hands, t_end = load_hand_script(name)
        except ValueError as exc:
            self._notify(client_id, "Hand script", str(exc), "red")
            return
        for hid in list(self.scene.hands):
            self.scene.remove_hand(hid)
        ids = [self.scene.add_hand(h.position(0.0), h.radius_m) for h in hands]
        self._hand_script = (list(zip(ids, hands, strict=True)), time.monotonic(), t_end)

    # --- jobs -------------------------------------------------------------------------------
    def _bus_args(self) -> list[str]:
        out = ["--prefix", self.bus.prefix]
        for e in self.bus.connect:
            out += ["--connect", e]
        if self.bus.secure:
            out += ["--secure", self.bus.secure]
        return out

    def toggle_recording(self, client_id: int | None) -> None:
        if not self._trusted_only(client_id, "record"):
            return
        if self._recording is not None and not self._recording.done:
            self._recording.stop()
            self.panels.rec_button.label = "Start recording"
            self.panels.show_job("", None, f"saved {self._recording.label.removeprefix('record ')}")
            self._recording = None
            return
        RECORDINGS.mkdir(exist_ok=True)
        path = RECORDINGS / time.strftime("session-%Y%m%d-%H%M%S.mcap")
        self._recording = jobs.Job(f"record {path}", jobs.flexteleop("record", str(path), *self._bus_args())).start()
        self._rec_t0 = time.monotonic()
        self.panels.rec_button.label = "Stop recording"

    def replay(self, client_id: int | None, path: str) -> None:
        if path != "(none)" and self._trusted_only(client_id, "start a replay"):
            self._start_job(jobs.replay_job(str(RECORDINGS / path), self.panels.scenario_inv.value))

    def run_scenario(self, client_id: int | None, name: str, inversion: str) -> None:
        if self._trusted_only(client_id, "run a scenario"):
            self._start_job(jobs.scenario_job(name, inversion))

    def _start_job(self, job: jobs.Job) -> None:
        if self._job is not None and not self._job.done:
            self.panels.show_job(self._job.label, self._job.progress, "busy: one job at a time")
            return
        self._job = job.start()

    def _show_job(self) -> None:
        j = self._job
        if j is None:
            return
        if not j.done:
            self.panels.show_job(j.label, j.progress, "running ...")
            return
        if j.error:
            self.panels.show_job(j.label, None, f"failed: {j.error}")
        elif j.result is not None:
            keys: tuple[str, ...] = (
                "max_tracking_error_m",
                "rms_tracking_error_m",
                "min_critical_distance_m",
                "collisions",
            )
            keys += ("min_braking_factor", "residual_oscillation_m", "sim_time_s", "wall_time_s")
            lines = [f"`{k}` {j.result[k]:.4g}" for k in keys if isinstance(j.result.get(k), (int, float))]
            if j.result.get("warning"):  # e.g. a recording whose recorder was killed (no footer)
                lines.append(f"warning: {j.result['warning']}")
            self.panels.show_job(j.label, 1.0, "  \n".join(lines))

    # --- the UI loop --------------------------------------------------------------------------
    def _on_target(self, event) -> None:
        """The operator's drag of the target. The handle is one for all tabs: a watcher's drag
        moves it too, so the pose is kept from the operator's own events (a watcher's is
        ignored, and snapped back to the EE while the operator does not drag)."""
        if not self.authority.may_operate(event.client_id):
            if event.phase == "end":  # once a drag, not per event: why the robot did not follow
                self._notify(event.client_id, "Watching: your drag does nothing", "take control to steer", "yellow")
            return
        self._drag_pose = (
            tuple(float(v) for v in self._target.position),
            tuple(float(v) for v in self._target.wxyz),
        )
        self._dragging = event.phase != "end"

    def _mouse_command(self, state) -> tuple[float, float, float]:
        if state is None:
            return (0.0, 0.0, 0.0)
        x, y, th = state.y_desired
        if not self._dragging or self._drag_pose is None:
            self._target.position = (x, y, Z_LINKS)
            self._target.wxyz = (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2))
            return (0.0, 0.0, 0.0)
        p, wxyz = self._drag_pose
        return self.mouse.velocity((p[0] - x, p[1] - y), _wrap(_yaw_of(wxyz) - th))

    def _input(self, state) -> None:
        reading = self.gamepad.read() if self.gamepad is not None else None
        pad = self.pad.step(reading, self.source == "gamepad")
        notice = self.gamepad.notice if self.gamepad is not None else "gamepad disabled (--no-gamepad)"
        if (text := self.pad.panel(notice, time.monotonic())) is not None:  # <= 5 Hz, when changed
            self.panels.input_notice.content = text
        if pad.estop:
            self.link.estop(f"gamepad e-stop button ({self.mapping.estop})")
        mouse = self._mouse_command(state)  # also keeps the idle target on the EE
        if not self.authority.granted:
            if self.authority.operator is not None:  # taking control: nothing moves until granted
                self.link.set_command((0.0, 0.0, 0.0), self.source, False)
            return
        if self.source == "gamepad":  # no pad, a lost one or no deadman: zero, the controller ramps to rest
            self.link.set_command(pad.velocity, "gamepad", pad.deadman)
        else:
            self.link.set_command(mouse, "mouse", True)

    def _run(self) -> None:
        next_t = time.monotonic()
        last_status = last_params_try = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            state, age = self.link.latest()
            try:
                new = state is not None and (state.seq != self._last_seq or state.sender != self._last_state_sender)
                # draw credit: draw_hz a second, up to two saved (50 Hz states -> 30 drawn; with
                # one, every other state: 25)
                self._credit = min(2.0, self._credit + (now - self._last_tick) * self.draw_hz)
                self._last_tick = now
                # the newest state, at most draw_hz a second, and only for a page that shows it;
                # a state the screen already shows (nothing drawn moved by a fraction of a pixel,
                # console.scene.DRAW_TOL_M) costs no frame: it counts as shown, undrawn
                if state is not None and new and self.server.get_clients():
                    shown = self.scene.on_screen(state)
                    if not shown and self._credit >= 1.0:
                        self._credit -= 1.0
                        self.scene.update(state, now)
                        shown = True
                    if shown:
                        self._last_seq, self._last_state_sender = state.seq, state.sender
                        self.panels.add_sample(now, state)
                        self._ee_track.append((now, state.ee_measured[0], state.ee_measured[1]))
                        while now - self._ee_track[0][0] > 0.3:
                            self._ee_track.popleft()
                        self.screen_times.append(now)
                        self.screen_count += 1
                self.scene.expire_trails(now)
                self._answer_reset(state, now)
                if now - last_status > 0.2:
                    last_status = now
                    self.panels.show_state(state, age, self.info())
                    self._show_banners()
                    self.panels.show_events(*self.link.events_snapshot())
                    self._show_job()
                    if RECORDINGS.is_dir():
                        self.panels.set_recordings(sorted(p.name for p in RECORDINGS.glob("*.mcap")))
                if not self._params_built and state is not None and now - last_params_try > 1.0:
                    last_params_try = now
                    reply = self.link.params("get")
                    if reply is not None:
                        self.panels.build_params(reply)
                        self._params_built = True
                self._observe_lease(now)
                self._play_script(now)
                self._input(state)
                self.link.set_hands(self.scene.hand_list())
            except Exception as exc:  # noqa: BLE001 - a UI fault must not stop the command stream silently
                self.link.set_command((0.0, 0.0, 0.0), self.source, False)
                print(f"flexteleop console: UI error: {type(exc).__name__}: {exc}", flush=True)
            next_t += self.ui_dt
            if next_t < time.monotonic():
                next_t = time.monotonic()
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _play_script(self, now: float) -> None:
        if self._hand_script is None:
            return
        pairs, t0, t_end = self._hand_script
        t = now - t0
        for hid, h in pairs:
            if hid in self.scene.hands:
                self.scene.move_hand(hid, h.position(t))
        if t > t_end:
            self._hand_script = None

    def screen_rate_hz(self) -> float:
        t = list(self.screen_times)
        if len(t) < 2 or time.monotonic() - t[-1] > 1.0:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])

    def info(self) -> dict:
        """``operator``: who operates, in words for the panel: a tab here, ``waiting: <who>
        operates`` while another console or tool holds the lease, or nobody."""
        holder = self._holder() or ""
        op = self.authority.operator
        if op is not None:
            who = f"tab {op} of this console" + ("" if self.authority.granted else " (taking the lease)")
        elif holder and holder != self.link.sender:
            who = f"waiting: {self._holder_words(holder)} operates"
        elif holder:
            who = "this console (releasing the lease)"
        else:
            who = "nobody (take control)"
        s, _ = self.link.latest()
        age_ms = (time.monotonic_ns() - s.stamp_ns) * 1e-6 if s is not None else math.nan
        operating = op is not None and self.authority.granted
        c = self.link.command
        v_max = self.mapping.v_max_m_per_s if self.source == "gamepad" else self.mouse.v_max_m_per_s
        return {
            "operator": who,
            "state_hz": self.link.state_rate_hz(),
            "screen_hz": self.screen_rate_hz(),
            "seen": W.Seen(operating, self.link.view_stale, age_ms if 0.0 <= age_ms < 1e5 else math.nan),
            "speed_m_s": self._ee_speed(),
            "commanded_m_s": math.hypot(c.velocity[0], c.velocity[1]) if operating and c.deadman else None,
            "v_max": v_max,
            "preset": self.panels.preset_in_force(),
            "recording": self._rec_words(),
        }

    def _ee_speed(self) -> float:
        """The measured EE's speed [m/s] over the last ~0.3 s of drawn states (the camera's
        ~0.2 mm noise is ~1 mm/s over that span)."""
        t = self._ee_track
        if len(t) < 2 or t[-1][0] - t[0][0] < 0.1:
            return 0.0
        (t0, x0, y0), (t1, x1, y1) = t[0], t[-1]
        return math.hypot(x1 - x0, y1 - y0) / (t1 - t0)

    def _rec_words(self) -> str:
        if self._recording is None or self._recording.done:
            return ""
        elapsed = int(time.monotonic() - self._rec_t0)
        return f'<span style="color:#c22;font-weight:bold">● REC {elapsed // 60:02d}:{elapsed % 60:02d}</span>'

    def _client_seen(self, client) -> None:
        """A new tab: its own mode banner, at the top of the panel (only it sees its own)."""
        handle = client.gui.add_markdown("", order=-1000.0)
        install_frame_counter(client)
        with self._banner_lock:
            self._banners[client.client_id] = [handle, ""]

    def _show_banners(self) -> None:
        """Each tab's mode (:func:`console.words.banner`), sent only when it changed."""
        holder = self._holder() or ""
        op, granted = self.authority.operator, self.authority.granted
        with self._banner_lock:
            items = list(self._banners.items())
        for cid, entry in items:
            if op is not None and op != cid:
                who = f"tab {op} of this console"
            else:
                who = self._holder_words(holder) if holder and holder != self.link.sender else ""
            text, colour = W.banner(op == cid, granted, who, self.source)
            style = f"font:bold 16px sans-serif;padding:4px;color:#fff;background:{BANNER[colour]}"
            html = f'<div style="{style}">{text}</div>'
            if html != entry[1]:
                entry[0].content, entry[1] = html, html

    def close(self) -> None:
        self._stop.set()
        self._params_wake.set()
        for t in (self._thread, self._params_thread):
            if t.is_alive():
                t.join(timeout=2.5)
        for j in (self._job, self._recording):
            if j is not None:
                j.stop()
        self.link.close()
        if self.gamepad is not None:
            self.gamepad.close()
        self.server.stop()


TOKEN_ENV = "FLEXTELEOP_OPERATOR_TOKEN"


def is_loopback(host: str) -> bool:
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name other than localhost: reachable from elsewhere


def operator_token(host: str, path: str | None, *, secure: bool = False, trust_loopback: bool = False) -> str | None:
    """The token a tab must give (:class:`console.inputs.TabTokens`), None when none is asked.

    ``trust_loopback`` (``--trust-loopback``, a page on loopback only): none. Else the one read
    from ``path`` or ``$FLEXTELEOP_OPERATOR_TOKEN`` when given; else a new random one on the
    ``secure`` bus (loopback included: every local process reaches a loopback page, and the
    bus's certificates would mean nothing if any of them could steer through it) and for a page
    served beyond loopback; else (the plain bus, on loopback) none."""
    loopback = is_loopback(host)
    if trust_loopback:
        if not loopback:
            raise InputConfigError(
                "--trust-loopback", f"the page is served on {host}, beyond loopback: every tab must give the token"
            )
        if path is not None:
            raise InputConfigError("--trust-loopback", "asks for no token: it does not go with --operator-token-file")
        return None
    if path is not None:
        try:
            return Path(path).read_text().strip()
        except OSError as exc:
            raise InputConfigError("--operator-token-file", f"cannot read {path}: {exc.strerror}") from None
    if os.environ.get(TOKEN_ENV):
        return os.environ[TOKEN_ENV].strip()
    return None if loopback and not secure else secrets.token_urlsafe(18)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="flexteleop console", description="the operator's browser console (viser)")
    BusOptions.add_arguments(p)
    p.add_argument("--host", default="127.0.0.1", help="address the web page is served on (default %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="web port (default %(default)s)")
    p.add_argument("--no-gamepad", action="store_true", help="do not open a gamepad (mouse only)")
    p.add_argument("--gamepad-map", default=None, metavar="FILE", help="gamepad mapping TOML (assets/gamepad.toml)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument(
        "--operator-token-file",
        default=None,
        metavar="FILE",
        help="the operator token a tab must enter before it may take control (default: on the secure bus and "
        f"beyond loopback ${TOKEN_ENV} or a new token printed at start; none on loopback of the plain bus)",
    )
    p.add_argument(
        "--trust-loopback",
        action="store_true",
        help="ask no operator token of a page served on loopback, even on the secure bus (any process on "
        "this machine may then operate from the page)",
    )
    args = p.parse_args(argv)
    try:
        bus = BusOptions.from_args(args)
        token = operator_token(
            args.host, args.operator_token_file, secure=bool(bus.secure), trust_loopback=args.trust_loopback
        )
        mapping = GamepadMapping.load(args.gamepad_map)
    except FlexTeleopError as exc:
        print(f"flexteleop console: error: {exc}", file=sys.stderr)
        return 2
    if bus.secure:
        print(
            f"flexteleop console: reaching the controller over the secure bus ({', '.join(bus.connect) or 'loopback'})"
        )
    if args.trust_loopback:
        print(
            "flexteleop console: --trust-loopback: no operator token on loopback; any process on this machine "
            "that opens the page may take control",
            flush=True,
        )
    try:
        app = ConsoleApp(
            bus, host=args.host, port=args.port, gamepad=not args.no_gamepad, mapping=mapping, operator_token=token
        ).start()
    except FlexTeleopError as exc:
        print(f"flexteleop console: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"flexteleop console: open {app.url}", flush=True)
    if token is not None and args.operator_token_file is None and not os.environ.get(TOKEN_ENV):
        print(f"flexteleop console: operator token {token} (a tab enters it to take control)", flush=True)
    stop.wait(args.duration)
    app.close()
    return 0
