"""The console's control panel (viser GUI): e-stop, authority, status, parameters, plots, jobs.

Parameters are built from the controller's own specs (``params_reply.specs``): one slider per
float (one per element of a list), grouped as in the paper (avoidance Sec. 3.2, braking Sec. 3.1, the feasibility stage,
filters, redefinition Sec. 4.3, inversion). A change is sent as a ``set``; a refusal shows its
reason under the group and the control snaps back to the value in force. Weight sliders send a
``check`` first and show the zero-dynamics verdict; "apply weights" sets them.
"""

from __future__ import annotations

import html
import math
import time
import tomllib
from collections import deque
from pathlib import Path

import numpy as np
import viser

from console import words as W
from console.drawn import DRAWN_HTML
from controller.wire import protocol as P

PRESETS = Path(__file__).resolve().parents[1] / "assets" / "presets"
GROUPS = ("avoidance", "braking", "feasibility", "filters", "redefinition")
SAFETY_SWITCHES = ("avoidance.enabled", "braking.enabled", "feasibility.enabled")  # their own folder, confirmed
PLOT_S = 10.0
_COLOURS = {"green": "#282", "blue": "#226", "amber": "#b60", "red": "#c22"}
SECONDS = {"x": {"time": False}}  # uPlot reads x as a Unix time unless told: seconds before now


def preset_values(name: str) -> dict[str, object]:
    """The ``[avoidance]`` table of ``assets/presets/<name>.toml`` as parameter values (the
    controller's types: the normal rotation is the integer +1 or -1)."""
    with open(PRESETS / f"{name}.toml", "rb") as f:
        table = tomllib.load(f)["avoidance"]
    return {f"avoidance.{k}": v for k, v in table.items()}


def actuator_bars_html(q: tuple[float, float, float], ranges: tuple[float, ...], braking: tuple[float, ...]) -> str:
    """One bar per actuator: position within +-range (marker), braking factor as the bar's fill."""
    rows = []
    for name, v, r, f in zip(("a", "b", "gamma"), q, ranges, braking, strict=True):
        if r <= 0:
            continue
        x = 50.0 + 50.0 * max(-1.0, min(1.0, v / r))
        unit = "rad" if name == "gamma" else "m"
        colour = "#3a3" if f > 0.5 else ("#d90" if f > 0.1 else "#c22")
        rows.append(
            f'<div style="font:12px sans-serif;margin:2px 0">{name} {v:+.3f} {unit} (±{r:g}) · speed {100 * f:.0f} %'
            f'<div style="position:relative;height:10px;background:#eee;border:1px solid #999">'
            f'<div style="position:absolute;left:0;top:0;bottom:0;width:{100 * f:.0f}%;'
            f'background:{colour};opacity:.35"></div>'
            f'<div style="position:absolute;left:{x:.1f}%;top:-2px;width:3px;height:14px;background:#222"></div>'
            "</div></div>"
        )
    return "".join(rows)


class Panels:
    def __init__(self, server, app) -> None:
        self.server = server
        self.app = app
        gui = server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_share_button=False)
        # the safety panel is its own docked window above the main panel: the e-stop stays on
        # screen however far the parameter panel below is scrolled
        main = gui.main_panel
        main.dock_right()
        main.set_width(400)
        safety = gui.add_panel()
        with safety.add_tab("Safety"):
            self.estop = gui.add_button("E-STOP", color="red", hint="latch the controller's emergency stop")
            self.estop.on_click(lambda ev: app.estop(ev.client_id))
            self.status = gui.add_markdown("waiting for the controller ...")
            self.drawn = gui.add_html(DRAWN_HTML)  # the page's own frames drawn (console.drawn)
            # secondary, and only while an e-stop is latched (show_state)
            self.reset = gui.add_button(
                "Reset e-stop", color="gray", disabled=True, hint="clears the e-stop once the robot stands still"
            )
            self.reset.on_click(lambda ev: app.reset(ev.client_id))
        safety.dock_above(main)
        with gui.add_folder("Operator"):
            self.take = gui.add_button("Take control")
            self.take.on_click(lambda ev: app.take(ev.client_id))
            self.release = gui.add_button("Release control")
            self.release.on_click(lambda ev: app.release(ev.client_id))
            self.source = gui.add_dropdown("Input", ("mouse", "gamepad"), initial_value="mouse")
            self.source.on_update(lambda ev: app.set_source(ev.client_id, self.source.value))
            self.input_notice = gui.add_markdown("")  # the pad, and its live sticks/deadman (console.inputs)
            self.gamepad_map = gui.add_markdown("")  # the mapping (GamepadMapping.describe)
            # buttons, not a dropdown: choosing "top" again after an orbit must act
            views = gui.add_button_group("Camera", ("top", "oblique"))
            views.on_click(lambda ev: app.set_camera(ev.client, ev.target.value))
        with gui.add_folder("Robot"):
            self.b_pi = gui.add_progress_bar(100.0, color="green")
            self.b_pi_text = gui.add_markdown("b_Π = 1.00")
            self.bars = gui.add_html("")
        with gui.add_folder("Hands"):
            add = gui.add_button("Add hand")
            add.on_click(lambda ev: app.add_hand(ev.client_id))
            rm = gui.add_button("Remove last hand")
            rm.on_click(lambda ev: app.remove_hand(ev.client_id))
            self.hand_script = gui.add_dropdown("Hand script", ("(none)", *app.scenario_names), initial_value="(none)")
            play = gui.add_button("Play hand script")
            play.on_click(lambda ev: app.play_hand_script(ev.client_id, self.hand_script.value))
        self._plots(gui)
        with gui.add_folder("Event log", expand_by_default=False):
            self.event_log = gui.add_markdown("no events yet")
        self._events_shown = -1
        with gui.add_folder("Diagnostics", expand_by_default=False):
            self.diagnostics = gui.add_markdown("")
        self.param_folder = gui.add_folder("Parameters")
        self.param_handles: dict[str, list] = {}
        self.param_notes: dict[str, viser.GuiMarkdownHandle] = {}
        self._confirm: dict[str, viser.GuiButtonHandle] = {}  # a safety switch's "really off?"
        self.values: dict[str, object] = {}
        self._quiet = False  # set while the console itself writes controls
        with gui.add_folder("Record, replay, scenarios"):
            self.rec_button = gui.add_button("Start recording")
            self.rec_button.on_click(lambda ev: app.toggle_recording(ev.client_id))
            self.replay_file = gui.add_dropdown("Recording", ("(none)",), initial_value="(none)")
            rp = gui.add_button("Replay recording (lockstep)")
            rp.on_click(lambda ev: app.replay(ev.client_id, self.replay_file.value))
            self.scenario = gui.add_dropdown("Scenario", tuple(app.scenario_names), initial_value=app.scenario_names[0])
            self.scenario_inv = gui.add_dropdown("Inversion", ("flexible", "rigid"), initial_value="flexible")
            run = gui.add_button("Run scenario (lockstep)")
            run.on_click(lambda ev: app.run_scenario(ev.client_id, self.scenario.value, self.scenario_inv.value))
            self.job_progress = gui.add_progress_bar(0.0, visible=False)
            self.job_text = gui.add_markdown("")

    # --- plots ------------------------------------------------------------------------------
    def _plots(self, gui) -> None:
        self._t: deque[float] = deque(maxlen=2000)
        self._series: dict[str, deque[float]] = {k: deque(maxlen=2000) for k in ("err_mm", "d_cm", "b_pi")}
        self._last_plot = 0.0
        empty = (np.zeros(2), np.zeros(2))
        with gui.add_folder("Live plots (10 s)"):
            self.plot_err = gui.add_uplot(
                empty, ({"label": "t [s]"}, {"label": "tracking error [mm]", "stroke": "#c22"}), height=140, title=None,
                scales=SECONDS,
            )
            self.plot_d = gui.add_uplot(
                empty, ({"label": "t [s]"}, {"label": "critical distance [cm]", "stroke": "#26c"}), height=140,
                scales=SECONDS,
            )
            self.plot_b = gui.add_uplot(
                empty,
                ({"label": "t [s]"}, {"label": "b_Π", "stroke": "#393"}),
                height=120,
                scales={**SECONDS, "y": {"auto": False, "range": (0.0, 1.05)}},
            )

    def add_sample(self, now: float, s: P.ControllerState) -> None:
        err = math.hypot(s.ee_measured[0] - s.y_desired[0], s.ee_measured[1] - s.y_desired[1])
        self._t.append(now)
        self._series["err_mm"].append(1e3 * err)
        self._series["d_cm"].append(100.0 * s.critical_distance_m if s.critical_distance_m < 1e5 else math.nan)
        self._series["b_pi"].append(s.b_pi)
        while self._t and now - self._t[0] > PLOT_S:
            self._t.popleft()
            for d in self._series.values():
                d.popleft()
        if now - self._last_plot < 0.1 or len(self._t) < 2:  # plots at 10 Hz
            return
        self._last_plot = now
        t = np.array(self._t) - now
        self.plot_err.data = (t, np.array(self._series["err_mm"]))
        self.plot_d.data = (t, np.array(self._series["d_cm"]))
        self.plot_b.data = (t, np.array(self._series["b_pi"]))

    # --- status -----------------------------------------------------------------------------
    def show_state(self, s: P.ControllerState | None, age_s: float, info: dict) -> None:
        """The status panel at ~5 Hz: the headline in operator words, the operator's figures,
        the REC indicator; the developer's detail in "Diagnostics" (:mod:`console.words`)."""
        rec = f"  \n{info['recording']}" if info.get("recording") else ""
        if s is None or age_s > 0.5:
            if math.isfinite(age_s):  # it was there: the picture froze
                head = f"### Picture frozen: no state from the controller for {age_s:.1f} s"
                body = "Your commands are stopped. Is the controller running?"
            else:
                head, body = "### Controller not connected", "Nothing moves until it is; is it running?"
            self.status.content = f"{head}  \n{body}{rec}"
            self.reset.disabled = True
            return
        seen: W.Seen = info["seen"]
        line, colour = W.headline(s, seen)
        figures = W.numbers(s, info["speed_m_s"], info.get("commanded_m_s"), info.get("v_max"), info["preset"], seen)
        self.status.content = (
            f'<div style="font:bold 15px sans-serif;color:{_COLOURS[colour]}">{html.escape(line)}</div>\n\n'
            f"operator: {info['operator']}  \n{figures}{rec}"
        )
        self.reset.disabled = not s.estop
        self.diagnostics.content = html.escape(W.diagnostics(s, info["state_hz"], info["screen_hz"]))
        self.b_pi.value = 100.0 * s.b_pi
        self.b_pi.color = "green" if s.b_pi > 0.5 else ("yellow" if s.b_pi > 0.1 else "red")
        self.b_pi_text.content = f"speed allowed near the range ends: {100 * s.b_pi:.0f} %"
        qa = (s.q[0], s.q[1], s.q[4]) if len(s.q) >= 5 else (0.0, 0.0, 0.0)
        self.bars.content = actuator_bars_html(qa, s.ranges, s.braking)

    def preset_in_force(self) -> str:
        """The paper's table the avoidance parameters in force match ("Table 3"), or the closest
        one and "modified" (fewest values that differ); "?" before the first parameter reply."""
        if not self.values:
            return "?"
        best, diff = "", 10**9
        for name in ("table2", "table3", "table4"):
            want = preset_values(name)
            n = sum(1 for k, v in want.items() if not _same(self.values.get(k), v))
            if n < diff:
                best, diff = name, n
        label = best.replace("table", "Table ")
        return label if diff == 0 else f"modified from {label}"

    def show_events(self, events: list[P.ControllerEvent], seen: int) -> None:
        """The event log, newest first, with the controller's wall-clock time (redrawn only when
        an event came)."""
        if seen == self._events_shown:
            return
        self._events_shown = seen
        # the texts carry labels anybody on the bus may write (an e-stop's sender and reason), and
        # viser renders raw HTML in markdown: escaped, they are only text
        rows = [
            f"`{time.strftime('%H:%M:%S', time.localtime(e.wall_time_s))}` {html.escape(e.text)}"
            for e in reversed(events)
        ]
        self.event_log.content = "  \n".join(rows) if rows else "no events yet"

    # --- parameters ---------------------------------------------------------------------------
    def build_params(self, reply: P.ParamsReply) -> None:
        """Controls for every parameter the controller described (once, on the first reply)."""
        if self.param_handles:
            self.apply_values(reply.values)
            return
        gui = self.server.gui
        self.values = dict(reply.values)
        with self.param_folder:
            with gui.add_folder("Presets (paper Tables 2-4)"):
                for name in ("table2", "table3", "table4"):
                    b = gui.add_button(name.replace("table", "Table "))
                    b.on_click(
                        lambda ev, name=name: self.app.set_params(ev.client_id, preset_values(name), "avoidance")
                    )
            # the safety functions' switches on their own, and switching one off asks first
            with gui.add_folder("Safety functions"):
                for name in SAFETY_SWITCHES:
                    if name in reply.specs:
                        self.param_handles[name] = self._control(name, reply.specs[name], reply.values.get(name))
                        confirm = gui.add_button(
                            f"Really switch {reply.specs[name].label.removesuffix(' on')} off?", color="red",
                            visible=False,
                        )  # fmt: skip
                        confirm.on_click(lambda ev, name=name: self._confirmed_off(ev, name))
                        self._confirm[name] = confirm
                self.param_notes["safety"] = gui.add_markdown("")
            for group in GROUPS:
                with gui.add_folder(group.capitalize()):
                    for name, spec in reply.specs.items():
                        if spec.group == group and name not in SAFETY_SWITCHES:
                            self.param_handles[name] = self._control(name, spec, reply.values.get(name))
                    if group == "redefinition":
                        self.force = gui.add_checkbox("force (not minimum phase)", initial_value=False)
                        apply = gui.add_button("Apply weights")
                        apply.on_click(
                            lambda ev: self.app.apply_weights(ev.client_id, self.weights(), self.force.value)
                        )
                        self.verdict = gui.add_markdown("")
                    self.param_notes[group] = gui.add_markdown("")
            mode_spec = reply.specs.get("inversion.mode")
            if mode_spec is not None:
                self.param_handles["inversion.mode"] = self._control(
                    "inversion.mode", mode_spec, reply.values.get("inversion.mode")
                )
                self.param_notes["inversion"] = gui.add_markdown("")

    def _control(self, name: str, spec: P.ParamSpec, value) -> list:
        gui = self.server.gui
        label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
        if spec.kind == "bool":
            h = [gui.add_checkbox(label, initial_value=bool(value))]
        elif spec.kind == "choice":
            h = [gui.add_dropdown(label, tuple(spec.choices), initial_value=str(value))]
        elif spec.kind == "float":
            h = [gui.add_slider(label, spec.minimum, spec.maximum, spec.step, float(value))]
        else:  # floats: one slider per element
            vals = list(value or [])
            h = [
                gui.add_slider(f"{label} [{i}]", spec.minimum, spec.maximum, spec.step, float(v))
                for i, v in enumerate(vals)
            ]
        for handle in h:
            handle.on_update(lambda ev, name=name, spec=spec: self._changed(ev, name, spec))
        return h

    def _read(self, name: str, spec: P.ParamSpec):
        h = self.param_handles[name]
        if spec.kind == "floats":
            return [float(x.value) for x in h]
        if spec.kind == "choice":
            v = h[0].value
            return int(v) if name == "avoidance.normal_rotation" else v
        if spec.kind == "bool":
            return bool(h[0].value)
        return float(h[0].value)

    def weights(self) -> list[float]:
        return [float(x.value) for x in self.param_handles["redefinition.weights"]]

    def _changed(self, ev, name: str, spec: P.ParamSpec) -> None:
        if self._quiet:
            return
        value = self._read(name, spec)
        if name in SAFETY_SWITCHES and value is False:  # not yet: back on, and ask (_confirmed_off)
            self._quiet = True
            try:
                self.param_handles[name][0].value = True
            finally:
                self._quiet = False
            self._confirm[name].visible = True
            return
        if name in SAFETY_SWITCHES:
            self._confirm[name].visible = False
        if name == "redefinition.weights":
            self.app.check_weights(ev.client_id, value)
        else:
            self.app.set_params(ev.client_id, {name: value}, spec.group)

    def _confirmed_off(self, ev, name: str) -> None:
        self._confirm[name].visible = False
        self.app.set_params(ev.client_id, {name: False}, name.split(".")[0])

    def show_reply(self, reply: P.ParamsReply | None, group: str, skip: frozenset = frozenset()) -> None:
        """Refusal reasons under the group; every control to the value in force, except those in
        ``skip`` (the operator has moved them on since: a newer value is on its way)."""
        note = self.param_notes.get(group)
        if reply is None:
            if note is not None:
                note.content = "**no answer from the controller**"
            self.apply_values(self.values)
            return
        if note is not None:
            note.content = (
                "" if reply.ok else "**refused:** " + "; ".join(f"`{k}`: {v}" for k, v in reply.errors.items())
            )
        self.apply_values(reply.values, skip=skip)

    def refuse(self, group: str, text: str) -> None:
        note = self.param_notes.get(group)
        if note is not None:
            note.content = f"**refused:** {text}"
        self.apply_values(self.values)

    def show_verdict(self, reply: P.ParamsReply | None) -> None:
        if not hasattr(self, "verdict"):
            return
        if reply is None or reply.zero_dynamics is None:
            self.verdict.content = (
                "zero dynamics: no answer" if reply is None else "zero dynamics: " + "; ".join(reply.errors.values())
            )
            return
        zd = reply.zero_dynamics
        eig = ", ".join(f"{re:+.2f}{im:+.2f}j" for re, im in zd.eigenvalues[:6])
        verdict = "minimum phase ✓" if zd.minimum_phase else "**NOT minimum phase**"
        self.verdict.content = f"{verdict} (max Re {zd.max_real_part:+.3f} 1/s)  \neigenvalues [1/s]: {eig}"

    def apply_values(self, values: dict, *, skip: frozenset = frozenset()) -> None:
        self.values = dict(values)
        self._quiet = True
        try:
            for name, handles in self.param_handles.items():
                if name not in values or name in skip:
                    continue
                v = values[name]
                if isinstance(v, list):
                    for h, x in zip(handles, v, strict=False):
                        if h.value != x:
                            h.value = float(x)
                elif isinstance(v, bool):
                    if handles[0].value != v:
                        handles[0].value = v
                elif isinstance(v, str) or name == "avoidance.normal_rotation":
                    if handles[0].value != str(v):
                        handles[0].value = str(v)
                elif handles[0].value != v:
                    handles[0].value = float(v)
        finally:
            self._quiet = False

    def show_job(self, label: str, progress: float | None, text: str) -> None:
        self.job_progress.visible = progress is not None
        if progress is not None:
            self.job_progress.value = 100.0 * progress
        self.job_text.content = f"**{label}**  \n{text}" if label else text

    def set_recordings(self, files: list[str]) -> None:
        options = tuple(files) or ("(none)",)
        if tuple(self.replay_file.options) != options:
            self.replay_file.options = options


def _same(a: object, b: object) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b
