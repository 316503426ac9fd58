"""The gamepad through pygame (SDL2 joystick API), with hot-plug.

:class:`Gamepad` polls the first connected joystick; a pad plugged in or out while the console
runs is picked up by SDL's device events. Without a display SDL runs with its dummy video
driver (set before pygame is imported), so a headless console can still read a USB pad.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pygame.joystick


@dataclass(frozen=True)
class GamepadReading:
    name: str
    axes: list[float]
    buttons: list[bool]


class Gamepad:
    """``read()`` -> the newest :class:`GamepadReading`, or None without a pad (``notice`` says
    why in words for the UI)."""

    def __init__(self) -> None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        self._pg = None
        self._stick: pygame.joystick.JoystickType | None = None
        self.notice = "no gamepad: use the mouse target"
        try:
            import pygame

            pygame.display.init()  # the event queue needs the (dummy) video subsystem
            pygame.joystick.init()
            self._pg = pygame
        except Exception as exc:  # noqa: BLE001 - no SDL here is a notice, not a crash
            self.notice = f"gamepad unavailable ({type(exc).__name__}: {exc}); use the mouse target"

    def read(self) -> GamepadReading | None:
        pg = self._pg
        if pg is None:
            return None
        for ev in pg.event.get():
            if ev.type == pg.JOYDEVICEADDED and self._stick is None:
                self._open(ev.device_index)
            elif ev.type == pg.JOYDEVICEREMOVED and self._stick is not None:
                if ev.instance_id == self._stick.get_instance_id():
                    self._stick = None
                    self.notice = "gamepad unplugged: use the mouse target, or plug it in again"
        if self._stick is None and pg.joystick.get_count() > 0:
            self._open(0)
        s = self._stick
        if s is None:
            return None
        axes = [float(s.get_axis(i)) for i in range(s.get_numaxes())]
        buttons = [bool(s.get_button(i)) for i in range(s.get_numbuttons())]
        return GamepadReading(s.get_name(), axes, buttons)

    def _open(self, index: int) -> None:
        if self._pg is None:  # read() opens a pad only with pygame loaded
            return
        try:
            self._stick = self._pg.joystick.Joystick(index)
            self.notice = f"gamepad: {self._stick.get_name()}"
        except Exception as exc:  # noqa: BLE001
            self._stick = None
            self.notice = f"gamepad could not be opened ({exc})"

    def close(self) -> None:
        if self._pg is not None:
            self._pg.joystick.quit()
