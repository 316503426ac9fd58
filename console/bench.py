"""Console benchmark (``python -m console.bench``; ``flexteleop bench --only console``).

A real controller and simulated rig (child processes on a loopback Zenoh bus), this console in
process with 3 hands placed around the robot (5 control points, every zone, label and trail
live), and a headless Chromium showing the page. Measured over ``--duration`` seconds:

- ``console_state_hz``: controller states drawn per second (scene + panel updates sent);
- ``console_state_in_hz``: controller states received per second (the controller sends 50);
- ``console_ws_frames_hz``: websocket frames per second the browser received from the console;
- ``console_cpu_share``: this process's CPU time over wall time (1.0 = one full core), which
  is the console's cost (the Playwright driver and the browser run in other processes).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

from console.app import ConsoleApp
from controller.wire.bus import BusOptions

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spawn(kind: str, port: int, prefix: str) -> subprocess.Popen:
    bus = ["--listen" if kind == "controller" else "--connect", f"tcp/127.0.0.1:{port}"]
    extra = ["--rig-timeout", "0.5"] if kind == "controller" else []  # the browser shares the cores
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", kind, "--prefix", prefix, *bus, *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def run(duration_s: float = 20.0, browser: bool = True) -> dict:
    port = _free_port()
    prefix = f"flexteleop/consolebench{port}"
    procs = [_spawn("controller", port, prefix), _spawn("rigsim", port, prefix)]
    app = None
    try:
        app = ConsoleApp(
            BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), port=_free_port(), gamepad=False
        )
        app.start()
        t_end = time.monotonic() + 120.0
        while time.monotonic() < t_end and not ((s := app.link.latest()[0]) is not None and s.rig_connected):
            time.sleep(0.1)
        for xy in ((1.7, 0.9), (0.8, 0.9), (1.6, 0.2)):  # near enough for zones and the label, no push
            app.add_hand(None, xy)
        frames = {"n": 0}
        stop = threading.Event()
        shown = threading.Event()
        chromium = shutil.which("chromium") or "/usr/bin/chromium"
        browser_thread = None
        if browser and os.path.exists(chromium):
            browser_thread = threading.Thread(
                target=_browse, args=(app.url, chromium, frames, stop, shown), daemon=True
            )
            browser_thread.start()
            shown.wait(60.0)
        time.sleep(2.0)  # settle
        f0 = frames["n"]
        c0, w0 = _cpu(), time.monotonic()
        drawn0, recv0 = app.screen_count, app.link.state_count
        time.sleep(duration_s)
        c1, w1 = _cpu(), time.monotonic()
        drawn1, recv1 = app.screen_count, app.link.state_count
        f1 = frames["n"]
        stop.set()
        if browser_thread is not None:
            browser_thread.join(timeout=10.0)
        wall = w1 - w0
        state = app.link.latest()[0]
        return {
            "console_state_hz": (drawn1 - drawn0) / wall,
            "console_state_in_hz": (recv1 - recv0) / wall,
            "console_ws_frames_hz": (f1 - f0) / wall if browser_thread is not None else None,
            "console_cpu_share": (c1 - c0) / wall,
            "console_bench_hands": 3,
            "console_bench_control_points": len(state.control_points) if state is not None else 0,
            "console_bench_browser": browser_thread is not None,
            "console_bench_seconds": wall,
        }
    finally:
        if app is not None:
            app.close()
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _browse(url: str, chromium: str, frames: dict, stop: threading.Event, shown: threading.Event) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        page = b.new_page(viewport={"width": 1280, "height": 800})

        def on_ws(ws) -> None:
            ws.on("framereceived", lambda _payload: frames.__setitem__("n", frames["n"] + 1))

        page.on("websocket", on_ws)
        page.goto(url)
        page.wait_for_selector("canvas", timeout=60_000)
        shown.set()
        while not stop.is_set():
            page.wait_for_timeout(200)  # keeps Playwright's event loop (frame events) running
        b.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m console.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0, help="measured seconds (default %(default)s)")
    p.add_argument("--no-browser", action="store_true", help="measure without a browser attached")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    result = run(args.duration, browser=not args.no_browser)
    print(json.dumps(result) if args.json else "\n".join(f"  {k:<32} {v}" for k, v in result.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
