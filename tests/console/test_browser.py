"""End to end: a real headless Chromium against the real viser console, connected over Zenoh
to a real controller and simulated rig (three processes' worth of system in two processes plus
this one). Debian's chromium is installed by ``make test``; Playwright drives it."""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from processes import controller_and_rig, free_port

from console.app import ConsoleApp
from controller.bus import BusOptions

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "test-artifacts"
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def wait(predicate, timeout: float, what: str):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = predicate()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"{what}: not within {timeout} s")


@pytest.fixture(scope="module")
def console():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"no chromium at {CHROMIUM}: 'make test' installs Debian's chromium")
    # this test is about the console: a software-rendering browser shares the two cores with the
    # 1 kHz processes, so the rig-lost time is relaxed (its own test is in tests/runtime)
    with controller_and_rig("--rig-timeout", "0.5") as (port, prefix):
        app = ConsoleApp(
            BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), port=free_port(), gamepad=False
        ).start()
        try:
            wait(lambda: (s := app.link.latest()[0]) is not None and s.rig_connected, 120.0, "controller + rig up")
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
    pg.wait_for_selector("canvas", timeout=30_000)
    pg.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=30_000)
    return pg


def _state(app):
    return app.link.latest()[0]


def test_the_page_renders_the_robot(console, page):
    """The 3D canvas shows the robot: link 2's blue and link 3's orange are on screen."""
    from PIL import Image

    wait(lambda: console.screen_rate_hz() > 20, 20.0, "the console draws states")
    time.sleep(3.0)  # the browser builds the scene from the first messages
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "console.png"
    page.screenshot(path=str(shot))
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    # hue tests, not exact colours: lighting shades them
    blue = np.mean((b - r > 90) & (b - g > 50))  # link 2 (40, 90, 200)
    orange = np.mean((r - b > 120) & (r - g > 50) & (g - b > 40))  # link 3 (230, 120, 30)
    assert img.std() > 20, "the screenshot is blank"
    assert blue > 1e-4 and orange > 2e-5, (blue, orange)


def test_clicking_estop_latches_it_in_the_controller_and_reset_clears_it(console, page):
    page.get_by_role("button", name="E-STOP", exact=True).click()
    s = wait(lambda: (s := _state(console)) is not None and s.estop and s, 5.0, "e-stop latched")
    assert "console e-stop" in s.estop_reason
    page.get_by_role("button", name="Take control", exact=True).click()
    wait(lambda: console.authority.operator is not None, 5.0, "authority taken")
    page.get_by_role("button", name="Reset e-stop", exact=True).click()
    wait(lambda: (s := _state(console)) is not None and not s.estop, 5.0, "e-stop reset")


def test_a_second_tab_only_watches(console, browser, page):
    operator = console.authority.operator
    ctx = browser.new_context(viewport={"width": 700, "height": 500})  # small: software rendering is slow
    other = ctx.new_page()
    other.set_default_timeout(60_000)
    other.goto(console.url)
    other.bring_to_front()
    other.get_by_role("button", name="Take control", exact=True).click()
    other.get_by_text("Another tab operates").wait_for()
    assert console.authority.operator == operator
    ctx.close()
    page.bring_to_front()


def test_moving_a_slider_changes_the_controller_parameter(console, page):
    before = console.link.params("get").values["avoidance.rho_m"]
    slider_id = page.locator("label", has_text="zone radius rho").get_attribute("for")
    slider = page.locator(f'[id="{slider_id}"] [role="slider"]')  # the Mantine slider's thumb
    slider.scroll_into_view_if_needed()
    slider.focus()
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    expected = round(before + 0.03, 6)
    wait(lambda: abs(console.link.params("get").values["avoidance.rho_m"] - expected) < 1e-9, 10.0, "rho set")
    wait(lambda: abs(_state(console).zone_radius_m - expected) < 1e-9, 5.0, "state shows the new rho")


def test_a_hand_moved_through_the_viser_api_changes_the_critical_distance_shown(console, page):
    hid = console.add_hand(None, (1.9, 0.57))  # far outside every zone: no repulsion to speak of
    try:
        s1 = wait(lambda: (s := _state(console)).critical_distance_m < 1e5 and s, 5.0, "a critical distance")
        console.scene.hands[hid].control.position = (1.8, 0.57, 0.02)  # the viser handle, 10 cm closer
        s2 = wait(
            lambda: (s := _state(console)).critical_distance_m < s1.critical_distance_m - 0.08 and s, 5.0, "closer"
        )
        shown = f"{100 * s2.critical_distance_m:.0f}"
        text = wait(
            lambda: re.search(r"critical distance ([\d.]+) cm", page.inner_text("body")), 5.0, "distance on the page"
        )
        assert abs(float(text.group(1)) - float(shown)) < 2.0  # what the page shows is the controller's figure
    finally:
        console.scene.remove_hand(hid)
