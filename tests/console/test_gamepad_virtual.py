"""The gamepad end to end with a virtual pad: SDL2's virtual joystick (``SDL_JoystickAttachVirtualEx``
of the very SDL library pygame loaded, through ctypes), announced as a game controller of the
standard layout, read by the real console (in this process: a virtual device lives in the
process that made it), over the real bus, by a real controller and simulated rig; what the
robot did is read from this test's own bus session (the controller's state).

1. "gamepad" chosen without a pad is refused: the input stays "mouse" and the panel says so.
2. With the pad: the stick moves nothing without the deadman (LB); held, the EE moves the
   stick's way (desired and measured); released, the desired EE comes to rest smoothly (no
   jump in its velocity); RB held scales the command by the precision factor; the pad pulled
   out while moving stops the robot and the panel says "gamepad lost"; B latches the e-stop.
"""

from __future__ import annotations

import ctypes
import math
import time

import pytest
from processes import Bus, controller_and_rig, free_port
from test_browser import wait

from console.app import ConsoleApp
from console.inputs import AXIS_NAMES, BUTTON_NAMES
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow
START_S = 600.0  # the first start of a session compiles the kernels into numba's cache
PAD_NAME = "flexteleop virtual pad"


class _Desc(ctypes.Structure):  # SDL_VirtualJoystickDesc, SDL_VIRTUAL_JOYSTICK_DESC_VERSION 1 (SDL 2.24+)
    _fields_ = [
        *((f, ctypes.c_uint16) for f in ("version", "type", "naxes", "nbuttons", "nhats", "vendor_id",
                                          "product_id", "padding")),
        ("button_mask", ctypes.c_uint32),
        ("axis_mask", ctypes.c_uint32),
        ("name", ctypes.c_char_p),
        *((f, ctypes.c_void_p) for f in ("userdata", "Update", "SetPlayerIndex", "Rumble", "RumbleTriggers",
                                         "SetLED", "SendEffect")),
    ]  # fmt: skip


def _loaded_sdl() -> ctypes.CDLL:
    """The libSDL2 this process has loaded (pygame's own copy), found in /proc/self/maps."""
    import pygame  # noqa: F401 - the console has imported it already; its SDL is the one mapped

    with open("/proc/self/maps") as f:
        paths = {line.split()[-1] for line in f if "/libSDL2-2" in line}
    assert len(paths) == 1, f"expected pygame's one libSDL2 mapped, got {paths}"
    sdl = ctypes.CDLL(paths.pop())
    sdl.SDL_JoystickAttachVirtualEx.argtypes = [ctypes.POINTER(_Desc)]
    sdl.SDL_JoystickOpen.argtypes, sdl.SDL_JoystickOpen.restype = [ctypes.c_int], ctypes.c_void_p
    sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
    sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    sdl.SDL_GetError.restype = ctypes.c_char_p
    return sdl


class VirtualPad:
    """A virtual game controller of SDL's standard layout (every axis and the first 15
    buttons, in SDL's order, so axis/button i is SDL_CONTROLLER_AXIS/BUTTON i)."""

    def __init__(self, sdl: ctypes.CDLL) -> None:
        self.sdl = sdl
        self.index = -1
        self.handle = None

    def attach(self) -> VirtualPad:
        d = _Desc(version=1, type=1, naxes=len(AXIS_NAMES), nbuttons=len(BUTTON_NAMES),  # 1: GAMECONTROLLER
                  axis_mask=(1 << len(AXIS_NAMES)) - 1, button_mask=(1 << len(BUTTON_NAMES)) - 1,
                  name=PAD_NAME.encode())  # fmt: skip
        self.index = self.sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(d))
        assert self.index >= 0, self.sdl.SDL_GetError()
        self.handle = self.sdl.SDL_JoystickOpen(self.index)
        assert self.handle, self.sdl.SDL_GetError()
        return self

    def axis(self, name: str, value: float) -> None:
        raw = max(-32768, min(32767, round(value * 32767)))
        assert self.sdl.SDL_JoystickSetVirtualAxis(self.handle, AXIS_NAMES.index(name), raw) == 0

    def button(self, name: str, pressed: bool) -> None:
        assert self.sdl.SDL_JoystickSetVirtualButton(self.handle, BUTTON_NAMES.index(name), int(pressed)) == 0

    def detach(self) -> None:
        self.sdl.SDL_JoystickClose(self.handle)
        assert self.sdl.SDL_JoystickDetachVirtual(self.index) == 0, self.sdl.SDL_GetError()
        self.handle, self.index = None, -1


@pytest.fixture(scope="module")
def system():
    """(console app, this test's bus session): controller + rig processes, the console in-process."""
    with controller_and_rig("--rig-timeout", "0.5", "--clock", "sleep") as (port, prefix):
        endpoint = f"tcp/127.0.0.1:{port}"
        app = ConsoleApp(BusOptions(prefix=prefix, connect=(endpoint,)), port=free_port(), gamepad=True).start()
        try:
            bus = Bus(endpoint, prefix, role="tool", sender="test-tool")
            try:
                bus.wait_for(lambda s: s.rig_connected, timeout=START_S)
                yield app, bus
            finally:
                bus.close()
        finally:
            app.close()


def _notice(app) -> str:
    return app.panels.input_notice.content


def _xy(s) -> tuple[float, float]:
    return s.y_desired[0], s.y_desired[1]


def _speeds(bus: Bus, t0: float, t1: float) -> list[tuple[float, float]]:
    """(controller time [s], desired EE speed [m/s]) between states received in [t0, t1]."""
    with bus.lock:
        states = [s for t, s in bus.states if t0 <= t <= t1]
    out = []
    for a, b in zip(states, states[1:], strict=False):
        dt = (b.stamp_ns - a.stamp_ns) * 1e-9
        if dt > 0:
            out.append((b.stamp_ns * 1e-9, math.dist(_xy(a), _xy(b)) / dt))
    return out


def _take(app) -> None:
    wait(lambda: app._holder() is not None, 10.0, "the console sees the controller's state")
    app.take(1)  # a tab of this console (the id viser would give it; no browser needed)
    wait(lambda: app.authority.granted, 10.0, "the controller grants the console the lease")


def test_gamepad_without_a_pad_is_refused_and_the_input_stays_mouse(system):
    app, _ = system
    assert app.gamepad is not None and not app.gamepad.connected, f"a pad is already there: {app.gamepad.notice}"
    _take(app)
    app.set_source(1, "gamepad")
    assert app.source == "mouse" and app.panels.source.value == "mouse"
    shown = lambda: f"the refusal shown: {_notice(app)!r}"  # noqa: E731
    wait(lambda: "no gamepad found: staying on mouse" in _notice(app), 3.0, shown)
    mapping = app.panels.gamepad_map.content
    assert "hold **LB** (deadman)" in mapping and "**B: E-STOP**" in mapping


def test_a_virtual_pad_drives_the_robot_stops_it_and_latches_the_estop(system):
    app, bus = system
    pad = VirtualPad(_loaded_sdl()).attach()
    try:
        found = f"gamepad: {PAD_NAME} (game controller)"
        wait(lambda: found in _notice(app), 3.0, lambda: f"the pad: {_notice(app)!r}")
        _take(app)
        app.set_source(1, "gamepad")
        assert app.source == "gamepad"

        # the stick deflected without the deadman: nothing moves
        pad.axis("leftx", 0.5)
        pad.axis("lefty", 0.1)  # a little down: -y (a diagonal from the middle pose soon meets a range end)
        time.sleep(0.5)
        p0 = _xy(bus.latest())
        time.sleep(0.5)
        assert math.dist(_xy(bus.latest()), p0) < 2e-4, "moved without the deadman"
        assert app.link.command.velocity == (0.0, 0.0, 0.0) and not app.link.command.deadman

        # deadman held: the EE goes the stick's way (+x, a little -y), desired and measured
        m0 = bus.latest().ee_measured[:2]
        pad.button("leftshoulder", True)
        wait(lambda: "**LB held**" in _notice(app), 2.0, lambda: f"the indicator shows the deadman: {_notice(app)!r}")
        assert "left stick x +0.50" in _notice(app) and "left stick y +0.10" in _notice(app)
        time.sleep(1.2)
        s = bus.latest()
        d = (s.y_desired[0] - p0[0], s.y_desired[1] - p0[1])
        dm = (s.ee_measured[0] - m0[0], s.ee_measured[1] - m0[1])
        assert math.hypot(*d) > 0.02, f"the desired EE moved only {d}"
        # the dead zone: (0.1 - 0.08) / 0.92 of full stick in -y against 0.5 in +x: -2.5 deg
        angle = math.degrees(math.atan2(d[1], d[0]))
        assert -10.0 < angle < 0.0, f"the desired EE went {d} ({angle:.1f} deg), not +x, a little -y"
        assert math.hypot(*dm) > 0.01 and dm[0] > 0, f"the measured EE went {dm}"

        # RB with the deadman: the precision factor on the command
        full = math.hypot(*app.link.command.velocity[:2])
        pad.button("rightshoulder", True)
        wait(lambda: "precision x0.3" in _notice(app), 2.0, lambda: f"precision shown: {_notice(app)!r}")
        assert math.hypot(*app.link.command.velocity[:2]) == pytest.approx(0.3 * full, rel=1e-6)
        pad.button("rightshoulder", False)
        time.sleep(0.3)

        # deadman released: the desired EE comes to rest without a jump in its speed
        t_release = time.monotonic()
        pad.button("leftshoulder", False)
        time.sleep(2.5)
        v = _speeds(bus, t_release - 0.3, time.monotonic())
        peak = max(x for _, x in v)
        steps = [abs(b - a) for (_, a), (_, b) in zip(v, v[1:], strict=False)]
        assert peak > 0.03, f"not moving at the release ({peak:.4f} m/s)"
        assert max(steps) < 0.15 * peak, f"the speed jumped by {max(steps):.4f} m/s (peak {peak:.4f})"
        assert all(x < 1e-3 for _, x in v[-10:]), f"not at rest 2.5 s after the release: {v[-10:]}"
        assert app.link.command.velocity == (0.0, 0.0, 0.0) and not app.link.command.deadman
        assert "LB released: stopped" in _notice(app)

        # moving again, then the pad pulled out: stopped, "gamepad lost"
        pad.button("leftshoulder", True)
        wait(lambda: bus.latest() is not None and _speeds(bus, time.monotonic() - 0.2, time.monotonic())[-1][1] > 0.02,
             3.0, lambda: f"moving again: {bus.latest().status_detail}, {app.link.command}")  # fmt: skip
        t_lost = time.monotonic()
        pad.detach()
        # the pad's read sets the notice, the input loop then zeroes the command in the same
        # iteration (a test thread starved by make test's load once saw the notice between the two)
        wait(lambda: "gamepad lost" in _notice(app), 2.0, lambda: f"the loss shown: {_notice(app)!r}")
        wait(lambda: app.link.command.velocity == (0.0, 0.0, 0.0) and not app.link.command.deadman, 2.0,
             lambda: f"the command stopped: {app.link.command}")  # fmt: skip
        time.sleep(2.5)
        v = _speeds(bus, t_lost, time.monotonic())
        assert all(x < 1e-3 for _, x in v[-10:]), f"not at rest 2.5 s after the pad was lost: {v[-10:]}"
        assert app.source == "gamepad"  # still the input: the robot waits for the pad, nothing else steers

        # back, and B: the e-stop latches
        pad.attach()
        wait(lambda: app.gamepad.connected, 3.0, "the pad is back")
        assert not bus.latest().estop
        pad.button("b", True)
        s = bus.wait_for(lambda s: s.estop, 2.0)
        assert "gamepad e-stop" in s.estop_reason, s.estop_reason
        pad.button("b", False)
    finally:
        if pad.handle is not None:
            pad.detach()
        app.release(1)
