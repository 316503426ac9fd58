"""End to end: a real headless Chromium against the real viser console, connected over Zenoh
to a real controller and simulated rig (three processes' worth of system in two processes plus
this one). Debian's chromium is installed by ``make test``; Playwright drives it."""

from __future__ import annotations

import math
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from processes import controller_and_rig, free_port

from console.app import ConsoleApp
from console.drawn import SPAN_ID
from controller.benchmarks.system import CHROMIUM_FLAGS
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "test-artifacts"
FLAGS = CHROMIUM_FLAGS  # software WebGL (no GPU here), as the system benchmark drives it


def wait(predicate, timeout: float, what):
    """predicate's first truthy value within timeout [s]; ``what`` (text or a callable giving
    it, evaluated at the failure) names the condition."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = predicate()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"{what() if callable(what) else what}: not within {timeout} s")


@pytest.fixture(scope="module")
def console():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"no chromium at {CHROMIUM}: 'make test' installs Debian's chromium")
    # this test is about the console: a software-rendering browser shares the two cores with the
    # 1 kHz processes, so the rig-lost time is relaxed (its own test is in tests/runtime)
    with controller_and_rig("--rig-timeout", "0.5", "--clock", "sleep") as (port, prefix):
        app = ConsoleApp(
            BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), port=free_port(), gamepad=False
        ).start()
        try:
            # the first start of a session compiles the kernels into numba's cache: minutes on a fresh clone
            wait(lambda: (s := app.link.latest()[0]) is not None and s.rig_connected, 600.0, "controller + rig up")
            wait(lambda: app._params_built, 10.0, "parameter panel built")
            yield app
        finally:
            app.close()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(console, browser):
    pg = browser.new_page(viewport={"width": 1280, "height": 800})
    pg.set_default_timeout(60_000)  # software WebGL on a loaded 2-core machine is slow
    pg.goto(console.url)
    pg.wait_for_selector("canvas", timeout=90_000)
    pg.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=90_000)
    _require_interactive(pg)
    return pg


def _require_interactive(pg, budget_s: float = 0.25) -> None:
    """The floor of these tests, measured first: how long the page takes to answer a trivial
    script while the system runs. A page that cannot answer within ``budget_s`` (median of 5)
    cannot take a click in any test's time; the tests then xfail with the measured figures
    instead of timing out (issue 13: on a slow day of this 2-core VM the console's scene
    updates keep a software-rendering Chromium busy). On a page that answers, they run and
    must pass."""
    latencies = []
    for _ in range(5):
        t0 = time.monotonic()
        pg.evaluate("1")
        latencies.append(time.monotonic() - t0)
        time.sleep(0.5)
    median = float(np.median(latencies))
    if median > budget_s:
        pytest.xfail(
            f"the page is not interactive: evaluate('1') median {median:.2f} s, max {max(latencies):.1f} s "
            f"(budget {budget_s} s) with controller, rig and console running (issue 13)"
        )


def _state(app):
    return app.link.latest()[0]


def test_the_page_renders_the_robot(console, page):
    """The 3D canvas shows the robot: link 2's blue and link 3's orange are on screen."""
    from PIL import Image

    wait(lambda: console.screen_rate_hz() > 20, 20.0, "the console draws states")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "console.png"

    def robot_on_screen() -> tuple[float, float, float] | None:
        page.screenshot(path=str(shot))
        img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        # hue tests, not exact colours: lighting shades them
        blue = np.mean((b - r > 90) & (b - g > 50))  # link 2 (40, 90, 200)
        orange = np.mean((r - b > 120) & (r - g > 50) & (g - b > 40))  # link 3 (230, 120, 30)
        seen = (float(img.std()), float(blue), float(orange))
        return seen if seen[0] > 20 and blue > 1e-4 and orange > 2e-5 else None

    # the page fades the scene in while it builds it from the first messages
    wait(robot_on_screen, 30.0, "the robot's links on the screenshot (not blank)")


def test_an_idle_page_reads_as_idle(console, page):
    """Issue 27: a healthy idle page (nobody operates, at rest) says so in operator words, with
    the banner of a tab that does not operate, and no developer detail in the headline."""
    body = wait(lambda: (t := page.inner_text("body")) and "Idle: nobody operates" in t and t, 20.0,
                lambda: f"the idle headline in {page.inner_text('body')[:600]!r}")  # fmt: skip
    assert "Nobody operates: press Take control to steer" in body
    assert "ramping to rest" not in body and "input stale" not in body


def test_clicking_estop_latches_it_in_the_controller_and_reset_clears_it(console, page):
    page.get_by_role("button", name="E-STOP", exact=True).click()
    s = wait(lambda: (s := _state(console)) is not None and s.estop and s, 5.0, "e-stop latched")
    assert "console e-stop" in s.estop_reason
    page.get_by_role("button", name="Take control", exact=True).click()
    wait(lambda: console.authority.granted, 5.0, "authority taken (the controller names this console)")
    page.get_by_role("button", name="Reset e-stop", exact=True).click()
    wait(lambda: (s := _state(console)) is not None and not s.estop, 5.0, "e-stop reset")


def test_one_tab_operates_and_the_others_watch(console, page):
    """Authority per browser client, through the console's own handlers (a second software
    rendered page is too slow for this machine; the page's own click took control above)."""
    operator = console.authority.operator
    assert operator is not None
    watcher = operator + 1000
    console.take(watcher)
    assert console.authority.operator == operator
    before = console.link.params("get").values["avoidance.sigma"]
    console.set_params(watcher, {"avoidance.sigma": before + 1.0}, "avoidance")
    assert console.link.params("get").values["avoidance.sigma"] == before  # a watcher changes nothing
    assert "only the operating tab" in console.panels.param_notes["avoidance"].content
    console.release(watcher)
    assert console.authority.operator == operator  # only the operator releases


def test_moving_a_slider_changes_the_controller_parameter(console, page):
    before = console.link.params("get").values["avoidance.rho_m"]
    slider_id = page.locator("label", has_text="zone radius rho").get_attribute("for")
    thumb = page.locator(f'[id="{slider_id}"] [role="slider"]')  # the Mantine slider's thumb
    thumb.scroll_into_view_if_needed()
    box = thumb.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)  # drag the thumb (arrow keys would also turn viser's camera)
    page.mouse.down()
    for i in range(5):
        page.mouse.move(x + 4.0 * (i + 1), y)
        time.sleep(0.05)
    page.mouse.up()
    shown = lambda: float(thumb.get_attribute("aria-valuenow"))  # noqa: E731
    rho = lambda: console.link.params("get").values["avoidance.rho_m"]  # noqa: E731
    # the page may still be catching up with the drag: the controller must end where the slider does
    expected = wait(
        lambda: (v := shown()) > before and abs(rho() - v) < 1e-9 and v,
        10.0,
        lambda: f"the slider shows {shown()}, the controller has {rho()} (before {before})",
    )
    wait(lambda: abs(_state(console).zone_radius_m - expected) < 1e-9, 5.0, "state shows the new rho")


def test_a_preset_button_sets_the_papers_table(console, page):
    page.get_by_role("button", name="Table 2", exact=True).click()
    wait(lambda: console.link.params("get").values["avoidance.rho_m"] == 0.29, 10.0, "Table 2 in force")
    values = console.link.params("get").values
    assert values["avoidance.sigma"] == 5.0 and values["avoidance.v_max_m_per_s"] == 0.6
    # and the page's sliders show the preset (a preset is written back to the controls)
    slider_id = page.locator("label", has_text="zone radius rho").get_attribute("for")
    thumb = page.locator(f'[id="{slider_id}"] [role="slider"]')
    wait(lambda: float(thumb.get_attribute("aria-valuenow")) == 0.29, 10.0, "the rho slider shows Table 2")


def _pixel(page, x: float, y: float) -> tuple[float, float]:
    """Screen position of world point (x, y, ~0) in the default top view: camera 1.43 m above
    the plane at (0.62, 0.12), vertical field of view 75 deg, on the page's canvas."""
    box = page.locator("canvas").first.bounding_box()
    k = 0.5 * box["height"] / (1.43 * math.tan(math.radians(37.5)))  # [px/m]
    return box["x"] + 0.5 * box["width"] + (x - 0.62) * k, box["y"] + 0.5 * box["height"] - (y - 0.12) * k


def test_dragging_a_hand_in_the_page_reports_its_positions(console, page):
    """The operator drags a hand's x arrow with the mouse: the console sees the new position
    during the drag and sends it to the controller (viser is pinned for this; see pyproject)."""
    page.get_by_role("button", name="Take control", exact=True).click()  # (again: idempotent)
    for client in console.server.get_clients().values():
        console.scene.set_camera(client, "top")  # the view _pixel assumes
    hid = console.add_hand(None, (0.3, 0.6))  # an empty corner of the workspace
    try:
        time.sleep(2.0)  # the gizmo reaches the page
        page.screenshot(path=str(ARTIFACTS / "before-drag.png"))
        sx, sy = _pixel(page, 0.3 + 0.1, 0.6)  # on the x arrow
        k = _pixel(page, 1.0, 0.0)[0] - _pixel(page, 0.0, 0.0)[0]  # [px/m]
        page.mouse.move(sx, sy)
        page.mouse.down()
        seen = []
        for i in range(10):
            page.mouse.move(sx + 6.0 * (i + 1), sy)
            time.sleep(0.05)
            seen.append(dict((h, p) for h, p, _ in console.scene.hand_list())[hid][0])
        page.mouse.up()
        moved = 60.0 / k  # 60 px in metres
        x = wait(lambda: (x := console.scene.hand_list()[-1][1][0]) > 0.3 + 0.5 * moved and x, 5.0, "moved")
        assert x == pytest.approx(0.3 + moved, abs=0.03)
        assert len(set(seen)) >= 3  # positions arrived while dragging, not only at the release
        wait(lambda: any(abs(h[0] - x) < 1e-6 for h in _state(console).hands), 5.0, "the controller has it")
    finally:
        console.scene.remove_hand(hid)


def _clearance(state, hand_xy) -> float:
    """The geometric critical distance of a point hand to the state's control points [m]."""
    cps = np.array(state.control_points)
    return float(np.min(np.hypot(cps[:, 0] - hand_xy[0], cps[:, 1] - hand_xy[1])))


def test_a_hand_moved_through_the_viser_api_changes_the_critical_distance_shown(console, page):
    """Moved with the viser handle API (not a drag), the hand reaches the controller: its
    critical distance becomes the geometric one, and the page shows that figure."""
    hid = console.add_hand(None, (0.6, 0.8))  # outside every zone: no repulsion to speak of
    try:
        for xy in ((0.6, 0.8), (0.7, 0.75)):  # clearance 0.61 m, then 0.51 m (rho 0.38 m)
            console.scene.hands[hid].control.position = (*xy, 0.02)  # the viser handle
            s = wait(
                lambda xy=xy: (
                    (s := _state(console)).critical_distance_m < 1e5
                    and abs(s.critical_distance_m - _clearance(s, xy)) < 2e-3
                    and s
                ),
                10.0,
                lambda: f"critical distance of the hand; state {_state(console)}",
            )

            def shown() -> float | None:
                m = re.search(r"nearest hand ([\d.]+) cm", page.inner_text("body"))
                return m and float(m.group(1))

            wait(lambda s=s: (v := shown()) and abs(v - 100 * s.critical_distance_m) < 0.5, 10.0, "shown")
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click()  # the toasts would hide part of the README's picture
        time.sleep(1.0)
        page.screenshot(path=str(ARTIFACTS / "console-hand.png"))  # the README's picture
    finally:
        console.scene.remove_hand(hid)


def _controller_pid(prefix: str) -> int:
    """The controller process of this module's bus (its command line names the prefix)."""
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                argv = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"controller" in argv and prefix.encode() in argv:
                return int(d.name)
    raise AssertionError(f"no controller process on {prefix}")


def test_the_operators_page_shows_its_mode_latency_and_the_event_log(console, page):
    """Issue 27: the operating tab's banner, the picture's age and the command -> setpoint
    latency in ms, and the event log listing the e-stop of an earlier test with its time; a
    second tab watches, and says who operates."""
    if console.authority.operator is None:
        page.get_by_role("button", name="Take control", exact=True).click()
    wait(lambda: console.authority.granted, 10.0, "this page operates")
    body = wait(lambda: (t := page.inner_text("body")) and "You operate (mouse)" in t and t, 10.0,
                lambda: f"the operator's banner in {page.inner_text('body')[:600]!r}")  # fmt: skip
    assert re.search(r"picture \d+ ms old", body), body[:800]
    page.get_by_text("Event log", exact=True).click()  # the folder opens
    log = wait(lambda: (t := page.inner_text("body")) and re.search(r"\d\d:\d\d:\d\d\s+E-STOP latched", t) and t,
               10.0, lambda: f"the e-stop in the event log: {page.inner_text('body')[-1500:]!r}")  # fmt: skip
    assert "reset by" in log
    # the command's latency: the page steers (a drag of 2 cm, through the console's own handler)
    x, y, th = _state(console).y_desired
    console._drag_pose = ((x + 0.02, y, 0.0), (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)))
    console._dragging = True
    try:
        wait(lambda: re.search(r"command → setpoint [\d.]+ / [\d.]+ ms", page.inner_text("body")), 10.0,
             lambda: f"the latency in {page.inner_text('body')[:900]!r}")  # fmt: skip
    finally:
        console._dragging = False
    other = page.context.browser.new_page(viewport={"width": 1280, "height": 800})
    try:
        other.set_default_timeout(60_000)
        other.goto(console.url)
        wait(lambda: re.search(r"Watching: tab \d+ of this console operates", other.inner_text("body")), 60.0,
             lambda: f"the watcher's banner in {other.inner_text('body')[:600]!r}")  # fmt: skip
        assert "You operate" not in other.inner_text("body")
    finally:
        other.close()


def test_the_page_counts_the_frames_it_draws_and_folds_the_software_webgl_notice(console, page):
    """Issue 27: the status panel shows the frames the page itself drew in the last second (not
    the scene updates the server sent): more than viser's 1 s heartbeat while the robot moves
    under a drag (measured here: 5/s, 3/s with a second tab open). This headless Chromium
    renders with SwiftShader: the line says "software WebGL", and viser's notice about it
    (shown when the page opened, some tests ago) was closed by the page's script."""
    from console.drawn import NOTICE_S

    if console.authority.operator is None:
        page.get_by_role("button", name="Take control", exact=True).click()
    wait(lambda: console.authority.granted, 10.0, "this page operates")
    span = page.locator(f"#{SPAN_ID}")
    x, y, th = _state(console).y_desired
    console._drag_pose = ((x - 0.03, y, 0.0), (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)))
    console._dragging = True
    try:
        moving = wait(lambda: (m := re.search(r"page: frames drawn (\d+)/s", span.inner_text())) and int(m[1]) >= 2
                      and m, 15.0, lambda: f"frames drawn while moving: {span.inner_text()!r}")  # fmt: skip
    finally:
        console._dragging = False
    assert int(moving[1]) <= 120, moving[0]  # the frames of one second, not a running total
    assert "software WebGL" in span.inner_text(), span.inner_text()
    wait(lambda: page.evaluate("window.__flexteleopDrawn.folded"), NOTICE_S + 10.0, "the notice folded")
    assert page.locator(".mantine-Notification-title", has_text="Software WebGL").count() == 0


def test_a_frozen_picture_stops_the_operators_commands(console, page):
    """Issue 27: the controller's state frozen for 0.5 s (the controller stopped): from 0.25 s on
    no command with motion leaves the console, and the page says why; then it steers again."""
    import os
    import signal
    import threading

    from controller.wire import protocol as P
    from controller.wire.bus import open_session

    if not console.authority.granted:  # (run alone: the tests before it took control)
        page.get_by_role("button", name="Take control", exact=True).click()
    wait(lambda: console.authority.granted, 10.0, "this page operates")
    seen: list[tuple[float, P.OperatorCommand]] = []
    lock = threading.Lock()
    session = open_session(console.bus, "console")

    def on(sample) -> None:
        msg = P.decode(bytes(sample.payload.to_bytes()), P.OperatorCommand)
        with lock:
            seen.append((time.monotonic(), msg))

    sub = session.declare_subscriber(P.key(console.bus.prefix, "console/cmd"), on)
    pid = _controller_pid(console.bus.prefix)
    x, y, th = _state(console).y_desired
    console._drag_pose = ((x - 0.03, y, 0.0), (math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)))
    console._dragging = True
    try:
        wait(lambda: any(m.deadman and abs(m.velocity[0]) > 1e-3 for _, m in seen[-5:]), 5.0, "the drag commands")
        os.kill(pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            wait(lambda: "Picture frozen" in page.inner_text("body"), 3.0, "the page says the picture is frozen")
            time.sleep(max(0.0, t_stop + 0.5 - time.monotonic()))
        finally:
            os.kill(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        with lock:
            frozen = [m for t, m in seen if t_stop + 0.3 <= t <= t_cont]
        assert frozen, "no command while frozen (the lease would lapse)"
        assert all(not m.deadman and m.velocity == (0.0, 0.0, 0.0) for m in frozen), frozen[:3]
        wait(lambda: any(m.deadman and abs(m.velocity[0]) > 1e-3 for t, m in seen if t > t_cont + 0.1), 5.0,
             "it steers again once the picture is fresh")  # fmt: skip
    finally:
        console._dragging = False
        sub.undeclare()
        session.close()
    # the stopped controller also missed its rig's measurements for 0.5 s: rig_lost latched, as
    # it must; the operator resets it once the robot stands (the next tests start unlatched)
    t_end = time.monotonic() + 10.0
    while _state(console).estop and time.monotonic() < t_end:
        console.reset(console.authority.operator)
        time.sleep(0.3)
    assert not _state(console).estop, _state(console).estop_reason


def test_a_console_served_beyond_loopback_lets_a_tab_operate_only_with_the_operator_token(console, page):
    """Issue 15, item 7: a console with an operator token (what one served beyond loopback, or
    on the secure bus, gets: console.app.operator_token): the tab's Take control does nothing
    until the tab typed the token into its own field; a wrong token is refused. Its E-STOP acts
    all the same (issue 25: every press of it acts). (Last in the module: the page leaves the
    module's console for this one.)"""
    token = "the-operator-token-of-this-test"
    app = ConsoleApp(console.bus, port=free_port(), gamepad=False, operator_token=token).start()
    try:
        page.goto(app.url)
        page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=90_000)
        _require_interactive(page)
        # the text input of the row that holds the label (viser's label names another id)
        field = page.locator("xpath=//label[contains(., 'Operator token')]/ancestor::div[.//input][1]//input")
        page.get_by_role("button", name="Take control", exact=True).click()
        page.get_by_role("button", name="E-STOP", exact=True).click()
        s = wait(lambda: (s := _state(console)).estop and s, 5.0, "the token-less tab's e-stop latched")
        assert "console e-stop" in s.estop_reason
        time.sleep(1.0)
        assert app.authority.operator is None  # watching: no control
        page.get_by_role("button", name="Reset e-stop", exact=True).click()
        time.sleep(1.0)
        assert _state(console).estop  # ... and no reset
        field.fill("not-the-operator-token")
        field.press("Enter")
        page.get_by_role("button", name="Take control", exact=True).click()
        wait(lambda: "enter the operator token" in page.inner_text("body"), 10.0, "a wrong token: still watching")
        assert app.authority.operator is None
        field.fill(token)  # viser sends the text as it is typed: the field goes once it matches
        wait(lambda: "Operator token accepted" in page.inner_text("body"), 10.0, "the token accepted")
        page.get_by_role("button", name="Take control", exact=True).click()
        wait(lambda: app.authority.granted, 10.0, "control taken with the token")
        assert page.locator("label", has_text="Operator token").count() == 0  # the field is gone
        page.get_by_role("button", name="Reset e-stop", exact=True).click()
        wait(lambda: not _state(console).estop, 10.0, "the operator's reset clears the e-stop")
    finally:
        app.close()
