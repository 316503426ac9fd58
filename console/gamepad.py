"""The gamepad through SDL's GameController API (pygame._sdl2.controller), with hot-plug.

:class:`Gamepad` reads the first connected pad in SDL's standard layout: named axes and buttons
(``leftx``, ``leftshoulder``, ``b`` ...), whatever the device's own numbering, through SDL's
controller database (Xbox, PlayStation, Switch Pro, most USB pads). A device SDL does not know as
a game controller is read as a raw joystick, its indices named by ``[raw_joystick]`` of
``assets/gamepad.toml`` (the Linux xpad order unless told otherwise), and :attr:`Gamepad.notice`
says so. A pad plugged in or out while the console runs is picked up on the next read; a pad
that goes away is "lost" until one appears again.

Without a display SDL runs with its dummy video driver (set before pygame is imported), so a
headless console can still read a USB pad. The device's motion events are blocked (SDL keeps
the state; nothing reads the events): a read costs a few microseconds.
"""

from __future__ import annotations

import os
from typing import Any

from console.inputs import AXIS_NAMES, BUTTON_NAMES, RAW_AXES, RAW_BUTTONS, GamepadReading

_FULL = 32767.0  # SDL's controller axes are int16


class Gamepad:
    """``read()`` -> the newest :class:`console.inputs.GamepadReading`, or None without a pad
    (``notice`` says why, in words for the panel; ``connected``: a pad is open)."""

    def __init__(self, raw_axes: dict[str, int] | None = None, raw_buttons: dict[str, int] | None = None) -> None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        self.raw_axes = dict(raw_axes or RAW_AXES)
        self.raw_buttons = dict(raw_buttons or RAW_BUTTONS)
        self._pg: Any = None
        self._ctl: Any = None  # pygame._sdl2.controller
        self._dev: Any = None  # the open Controller or Joystick
        self._is_controller = False
        self._instance = -1
        self._name = ""
        self._count_seen = -1  # devices present at the last attempt to open one
        self.notice = "no gamepad found"
        try:
            import pygame
            from pygame._sdl2 import controller

            pygame.display.init()  # the event queue needs the (dummy) video subsystem
            pygame.joystick.init()
            controller.init()
            pygame.event.set_blocked(
                [
                    pygame.JOYAXISMOTION, pygame.JOYBALLMOTION, pygame.JOYHATMOTION, pygame.JOYBUTTONDOWN,
                    pygame.JOYBUTTONUP, pygame.CONTROLLERAXISMOTION, pygame.CONTROLLERBUTTONDOWN,
                    pygame.CONTROLLERBUTTONUP, pygame.CONTROLLERSENSORUPDATE,
                ]
            )  # fmt: skip
            self._pg, self._ctl = pygame, controller
        except Exception as exc:  # noqa: BLE001 - no SDL here is a notice, not a crash
            self.notice = f"gamepad unavailable ({type(exc).__name__}: {exc})"

    @property
    def connected(self) -> bool:
        return self._dev is not None

    def read(self) -> GamepadReading | None:
        pg = self._pg
        if pg is None:
            return None
        removed = {
            ev.instance_id for ev in pg.event.get() if ev.type in (pg.JOYDEVICEREMOVED, pg.CONTROLLERDEVICEREMOVED)
        }  # the pump: SDL updates the devices' state and its device list here
        if self._dev is not None and (self._instance in removed or (self._is_controller and not self._dev.attached())):
            self._drop()
            self.notice = f"**gamepad lost** ({self._name}): stopped — plug it in again, or choose mouse"
        if self._dev is None:
            n = pg.joystick.get_count()
            if n != self._count_seen:  # try again only when the device list changed
                self._count_seen = n
                self._open(n)
            if self._dev is None:
                return None
        try:
            return self._reading()
        except Exception as exc:  # noqa: BLE001 - a device that fails mid-read is a lost pad
            self._drop()
            self.notice = f"**gamepad lost** ({self._name}: {exc}): stopped"
            return None

    def _reading(self) -> GamepadReading:
        d = self._dev
        if self._is_controller:
            axes = {name: max(-1.0, min(1.0, d.get_axis(i) / _FULL)) for i, name in enumerate(AXIS_NAMES)}
            buttons = {name: bool(d.get_button(i)) for i, name in enumerate(BUTTON_NAMES)}
            return GamepadReading(self._name, axes, buttons, True)
        na, nb = d.get_numaxes(), d.get_numbuttons()
        axes = {name: float(d.get_axis(i)) for name, i in self.raw_axes.items() if i < na}
        for t in ("lefttrigger", "righttrigger"):  # a raw trigger reads -1 released .. 1 pressed
            if t in axes:
                axes[t] = 0.5 * (axes[t] + 1.0)
        buttons = {name: bool(d.get_button(i)) for name, i in self.raw_buttons.items() if i < nb}
        return GamepadReading(self._name, axes, buttons, False)

    def _open(self, count: int) -> None:
        """The first game controller among the devices, else the first joystick (raw)."""
        pg, ctl = self._pg, self._ctl
        if count == 0:
            return
        try:
            index = next((i for i in range(count) if ctl.is_controller(i)), None)
            if index is not None:
                self._dev, self._is_controller = ctl.Controller(index), True
                self._name = str(self._dev.name)
                self._instance = self._dev.as_joystick().get_instance_id()
                self.notice = f"gamepad: {self._name} (game controller)"
            else:
                self._dev, self._is_controller = pg.joystick.Joystick(0), False
                self._dev.init()
                self._name = self._dev.get_name()
                self._instance = self._dev.get_instance_id()
                self.notice = (
                    f"gamepad: {self._name} — **not a recognised game controller**: read as a raw joystick by "
                    "the indices of assets/gamepad.toml [raw_joystick]; check the indicator below"
                )
        except Exception as exc:  # noqa: BLE001
            self._dev = None
            self.notice = f"gamepad could not be opened ({exc})"

    def _drop(self) -> None:
        d, self._dev, self._instance = self._dev, None, -1
        self._count_seen = -1
        try:
            d.quit()
        except Exception:  # noqa: BLE001 - a device already gone
            pass

    def close(self) -> None:
        if self._pg is not None:
            if self._dev is not None:
                self._drop()
            self._ctl.quit()
            self._pg.joystick.quit()
