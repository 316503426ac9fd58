"""The console's authority on the secure bus (issue 25), end to end: the real ``flexteleop up
--secure`` (controller with the simulated rig and the console, each with its certificate), a
real headless Chromium on the console's loopback page, and this test's bus session with the
tool certificate reading the controller's state (what the robot did, who holds the lease).

1. A loopback page of the secure console asks for the operator token: without it the tab
   cannot take control, drag the target, add a hand, reset or change parameters (its E-STOP
   acts); with it the same clicks and drag do act.
2. Two consoles on one bus: while console A operates, console B's Take control is refused and
   B shows "waiting: <A> operates", never "You operate"; after A releases, B does not take the
   lease until its operator presses Take control again.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from processes import Bus, free_port, stop, wait_for_page
from test_browser import CHROMIUM, FLAGS, _pixel, _require_interactive, wait

from console.app import ConsoleApp
from console.inputs import holder_name
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow
START_S = 600.0  # the first start of a session compiles the kernels into numba's cache


class Up:
    """``flexteleop up --secure DIR`` with its output collected line by line."""

    def __init__(self, certs: str, *extra: str) -> None:
        self.port, self.web = free_port(), free_port()
        self.prefix = f"flexteleop/authority{self.port}"
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "controller.cli", "up", "--secure", certs, "--listen", self.endpoint,
             "--prefix", self.prefix, "--port", str(self.web), "--no-pin", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def line(self, pattern: str, timeout: float) -> re.Match:
        def found():
            assert self.proc.poll() is None, "up ended:\n" + "\n".join(self.lines)
            return next((m for line in list(self.lines) if (m := re.search(pattern, line))), None)

        return wait(found, timeout, lambda: f"a line matching {pattern!r} in up's output:\n" + "\n".join(self.lines))

    def close(self) -> None:
        stop([self.proc], grace_s=15.0)  # up stops its children within 2 s of SIGTERM
        self._reader.join(timeout=5.0)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("authority") / "certs"
    made = subprocess.run(
        [sys.executable, "-m", "controller.cli", "certs", str(d)], capture_output=True, text=True, timeout=120
    )
    assert made.returncode == 0, made.stderr
    return str(d)


@pytest.fixture(scope="module")
def system(certs):
    """(up, tool bus session): the secure system, its console's page served, the rig connected."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"no chromium at {CHROMIUM}: 'make test' installs Debian's chromium")
    up = Up(certs)
    try:
        tool = Bus(up.endpoint, up.prefix, secure=certs, role="tool", sender="test-tool")
        try:
            tool.wait_for(lambda s: s.rig_connected, timeout=START_S)
            wait_for_page(up.web, 60.0)
            yield up, tool
        finally:
            tool.close()
    finally:
        up.close()


@pytest.fixture(scope="module")
def page(system):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            pg = b.new_page(viewport={"width": 1280, "height": 800})
            pg.set_default_timeout(60_000)  # software WebGL on a loaded 2-core machine is slow
            yield pg
        finally:
            b.close()


def _open(page, url: str) -> None:
    page.goto(url)
    page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=90_000)
    _require_interactive(page)


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def _drag_target(page, tool: Bus, hold_s: float) -> None:
    """Drag the target gizmo's x arrow (the EE's own x axis: the gizmo turns with it) 0.15 m
    back along itself and hold it there ``hold_s`` [s] (the default top view:
    console.scene.CAMERA_PRESETS)."""
    x, y, th = tool.latest().y_desired
    c, s = math.cos(th), math.sin(th)
    sx, sy = _pixel(page, x + 0.13 * c, y + 0.13 * s)  # on the x arrow (the gizmo's scale is 0.2 m)
    ex, ey = _pixel(page, x - 0.02 * c, y - 0.02 * s)
    page.mouse.move(sx, sy)
    page.mouse.down()
    for i in range(1, 11):
        page.mouse.move(sx + (ex - sx) * i / 10, sy + (ey - sy) * i / 10)
        time.sleep(0.05)
    time.sleep(hold_s)
    page.mouse.up()


def _moved_mm(tool: Bus, since: float, measured: bool = False) -> float:
    """The end-effector's largest distance [mm] from where it was at ``since`` (monotonic): the
    desired EE (``y_desired``, what the controller makes of the operator's command: constant at
    rest), or with ``measured`` the rig's measured EE (which carries ~0.5 mm of sensor noise)."""
    with tool.lock:
        pts = [s.ee_measured if measured else s.y_desired for t, s in tool.states if t >= since]
    x0, y0 = pts[0][0], pts[0][1]
    return 1e3 * max(math.hypot(p[0] - x0, p[1] - y0) for p in pts)


def _holders(tool: Bus, since: float) -> set[str]:
    with tool.lock:
        return {s.authority for t, s in tool.states if t >= since}


def test_a_loopback_page_of_the_secure_console_operates_only_with_the_operator_token(system, page):
    up, tool = system
    token = up.line(r"operator token (\S+)", 30.0).group(1)  # printed by the console at its start
    assert not any("--trust-loopback" in line for line in up.lines)
    _open(page, f"http://127.0.0.1:{up.web}")
    body = lambda: page.inner_text("body")  # noqa: E731
    field = page.locator("xpath=//label[contains(., 'Operator token')]/ancestor::div[.//input][1]//input")
    field.wait_for(timeout=30_000)  # the loopback page asks for the token
    page.get_by_role("button", name="Table 2", exact=True).wait_for(timeout=30_000)  # the parameter panel
    rho0 = tool.latest().zone_radius_m
    assert rho0 != pytest.approx(0.29)  # Table 2's rho: what the click below would set

    t0 = time.monotonic()
    _click(page, "Take control")
    wait(lambda: "enter the operator token" in body(), 10.0, "a token-less tab is told to give the token")
    _drag_target(page, tool, hold_s=1.0)
    _click(page, "Add hand")
    _click(page, "Table 2")
    time.sleep(1.0)
    s = tool.latest()
    assert not s.hands and s.zone_radius_m == rho0  # no hand, no parameter set
    assert _moved_mm(tool, t0) < 1.0  # the robot did not move
    _click(page, "E-STOP")  # every press acts, token or not
    wait(lambda: tool.latest().estop, 5.0, "the token-less tab's E-STOP latched")
    time.sleep(0.3)
    _click(page, "Reset e-stop")
    time.sleep(1.5)
    assert tool.latest().estop  # not reset
    assert _holders(tool, t0) == {""}  # nobody held the lease all along
    assert "You operate" not in body()

    # the same tab with the token: every one of those acts (so the clicks and the drag above hit)
    field.fill(token)
    wait(lambda: "Operator token accepted" in body(), 10.0, "the token accepted")
    _click(page, "Take control")
    s = tool.wait_for(lambda s: s.authority.startswith("console-"), 10.0)
    wait(lambda: "You operate" in body(), 10.0, "the tab is told it operates")
    _click(page, "Reset e-stop")
    tool.wait_for(lambda s: not s.estop, 10.0)
    _click(page, "Table 2")
    tool.wait_for(lambda s: s.zone_radius_m == pytest.approx(0.29), 10.0)
    t1 = time.monotonic()
    _drag_target(page, tool, hold_s=1.5)
    wait(lambda: _moved_mm(tool, t1) > 10.0, 10.0, lambda: f"the EE moves with the drag ({_moved_mm(tool, t1):.1f} mm)")
    wait(lambda: _moved_mm(tool, t1, measured=True) > 10.0, 5.0, "the rig follows")
    _click(page, "Release control")
    tool.wait_for(lambda s: s.authority == "", 5.0)


def test_a_second_console_waits_for_the_one_that_operates_and_takes_over_only_when_pressed(system, page, certs):
    """Console A operates (driven through its Python object); console B's page presses Take
    control: refused, "waiting: <A> operates" shown, no "You operate". A releases: B does not
    take the lease. B's operator presses again: B holds it."""
    up, tool = system
    bus = BusOptions(prefix=up.prefix, connect=(up.endpoint,), secure=certs)
    a = ConsoleApp(bus, port=free_port(), gamepad=False).start()
    b = ConsoleApp(bus, port=free_port(), gamepad=False).start()
    try:
        a.take(1)  # a tab of A (the id of a client viser would give it)
        tool.wait_for(lambda s: s.authority == a.link.sender, 10.0)
        wait(lambda: a.authority.granted, 5.0, "A operates")
        who = holder_name(a.link.sender, b.link.sender)
        assert who.startswith("another console (pid ")
        _open(page, b.url)
        shown: list[str] = []

        def body() -> str:
            shown.append(page.inner_text("body"))
            return shown[-1]

        wait(lambda: f"waiting: {who} operates" in body(), 10.0, "B shows who operates")
        _click(page, "Take control")
        wait(lambda: f"{who} operates — ask them to release" in body(), 10.0, "B's press is refused, naming A")
        assert b.authority.operator is None and not b.link.operating
        time.sleep(1.0)
        assert f"waiting: {who} operates" in body()

        t0 = time.monotonic()
        a.release(1)
        tool.wait_for(lambda s: s.authority == "", 5.0)
        wait(lambda: "nobody (take control)" in body(), 10.0, "B shows that nobody operates")
        time.sleep(2.0)  # longer than the 0.5 s lease and B's 2 s grant window
        assert _holders(tool, t0) <= {a.link.sender, ""}  # B never took the lease by itself
        assert tool.latest().authority == "" and b.authority.operator is None and not b.link.operating
        assert not any("You operate" in text for text in shown)

        _click(page, "Take control")  # pressed again, now that the lease is free
        tool.wait_for(lambda s: s.authority == b.link.sender, 10.0)
        wait(lambda: "You operate" in body(), 10.0, "B's tab is told it operates")
        assert b.authority.granted
        a.take(1)  # and now A waits for B
        assert a.authority.operator is None
        _click(page, "Release control")
        tool.wait_for(lambda s: s.authority == "", 5.0)
    finally:
        a.close()
        b.close()


def test_up_passes_trust_loopback_to_the_console_which_says_so(certs):
    """``up --secure DIR --trust-loopback``: the console asks no token of its loopback page and
    says so at its start (and prints no token)."""
    up = Up(certs, "--trust-loopback")
    try:
        up.line(r"flexteleop console: --trust-loopback: no operator token on loopback", 60.0)
        assert not any("operator token " in line and "no operator token" not in line for line in up.lines)
    finally:
        up.close()
