"""System benchmark (``flexteleop bench --only system``): ``flexteleop up`` as an operator runs
it, with and without a browser on the console, measured from outside.

In one run, in this order (the browser phase ``seconds`` long, the others at most a minute):

1. ``floor_*``: a bare 1 kHz clock in this process, in the controller's mode and at its
   priority (:func:`controller.runtime.clock.measure_floor`): what this machine gives a loop
   that does nothing, right now. Overruns are quoted against it (``overruns_ratio_*``).
2. ``flexteleop up`` starts (controller with the simulated rig in its process, console). Idle:
   ``system_cpu_cores_idle`` -- the CPU time of every process of ``up``'s tree over the wall
   time (1.0 = one core), from ``/proc``.
3. Driving: this process takes the lease and sends 100 Hz operator commands (a slow figure of
   eight, |v| <= 4 cm/s, like a gamepad), as the console would: ``system_cpu_cores_driving``,
   ``overruns_per_minute_driving``; e-stops and refused setpoints must stay at 0.
4. With a browser (Debian's chromium through Playwright, if both are there): the page opens,
   ``page_interactive_s`` until the E-STOP button is visible and the page answers a script;
   then driving again with the page drawing: ``system_cpu_cores_browser`` (flexteleop's
   processes), ``browser_cpu_cores`` (Chromium's), ``overruns_per_minute_browser``,
   ``console_state_hz`` (states the console sent to the page per second, as the page's status
   line shows it; viser's websocket lives in a worker, where Playwright sees no frames) and
   ``page_draw_hz`` (frames the page drew, ``requestAnimationFrame``): state-to-screen is the
   smaller of the two.
5. ``rig_process=True`` (``--rig-process``): the simulated rig as its own process on the bus,
   as a real rig is; ``rig_gap_p99_us``, ``rig_gap_max_us``: the rig's silences as the
   controller saw them (what its rig timeout is compared with).
   ``hog=True`` (``--hog``) adds a CPU hog (a normal-priority process spinning) for phases 3-4:
   ``--hog --runtime-seconds 600`` is the issue's soak, 10 minutes of driving with the page open.
6. ``floor_loaded_*``: the bare loop again, as its own process on the controller's CPU, *during*
   phase 4 (and ``floor_loaded_driving_*`` during phase 3: the same minutes, the same vCPU; this
   VM's stalls come from the host and differ from minute to minute and from one vCPU to the
   other; a bare loop in this process would share the GIL with the operator's thread), one
   SCHED_FIFO priority above the controller: a
   catch-up burst of the controller (periods back to back) cannot delay it, so it counts only
   what the machine does to that CPU; it takes the controller ~1 % of its time (its wake-ups,
   ~5 us a period, and the last 50 us before each deadline it spins are preemptions of the
   controller only where they overlap its step). It is set up before the window starts and
   ends after it: its own start at real-time priority once cost the controller ~45 overruns a
   run (session 11; :mod:`controller.runtime.scheduling`). ``overruns_ratio_browser_loaded``
   and ``overruns_ratio_driving_loaded`` quote each phase's overruns against the floor beside it.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from typing import Any

from controller.benchmarks.runtime import BENCH_TOKEN, _free_port
from controller.benchmarks.runtime import proc_stat as _stat
from controller.runtime.clock import measure_floor
from controller.runtime.placement import plan
from controller.runtime.processes import stop_all
from controller.runtime.scheduling import RT_PRIORITY
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session

# Debian's chromium headless with software WebGL (SwiftShader: no GPU on this project's machines);
# the console's browser test drives it with the same flags
CHROMIUM_FLAGS = [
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
PAGE_COUNTERS = """() => { window.__fx = {frames: 0}; const tick = () => { window.__fx.frames++;
requestAnimationFrame(tick); }; requestAnimationFrame(tick); }"""


def tree_cpu(root: int) -> dict[int, float]:
    """CPU seconds of ``root`` and every descendant, by pid."""
    stats = {}
    for name in os.listdir("/proc"):
        if name.isdigit() and (st := _stat(int(name))) is not None:
            stats[int(name)] = st
    out, todo = {}, [root]
    while todo:
        pid = todo.pop()
        if pid in stats:
            out[pid] = stats[pid][1]
            todo += [p for p, (ppid, _) in stats.items() if ppid == pid]
    return out


def _is_browser(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/comm") as f:
            name = f.read()
        return "chrom" in name or "headless" in name
    except OSError:
        return False


def cores_over(pids_of, seconds: float, during=None) -> float:
    """Cores used by the processes ``pids_of()`` names over ``seconds`` of wall time (processes
    alive at both ends), while ``during(t_end)`` runs (or a sleep)."""
    c0, w0 = pids_of(), time.monotonic()
    if during is None:
        time.sleep(seconds)
    else:
        during(w0 + seconds)
    c1, w1 = pids_of(), time.monotonic()
    return sum(c1[p] - c0[p] for p in c1 if p in c0) / (w1 - w0)


class _Operator:
    """This benchmark as the operator on the bus: lease, 100 Hz commands, the controller's state."""

    def __init__(self, endpoint: str, prefix: str) -> None:
        self.session = open_session(BusOptions(prefix=prefix, connect=(endpoint,)), "console")
        self.lock = threading.Lock()
        self.state: P.ControllerState | None = None
        self.estops = 0
        self.sub = self.session.declare_subscriber(P.key(prefix, "controller/state"), self._on_state)
        self.pub_cmd = self.session.declare_publisher(P.key(prefix, "console/cmd"))
        self.pub_lease = self.session.declare_publisher(P.key(prefix, "console/lease"))
        self.seq = 0

    def _on_state(self, sample) -> None:
        s = P.decode(bytes(sample.payload.to_bytes()), P.ControllerState)
        with self.lock:
            if s.estop and (self.state is None or not self.state.estop):
                self.estops += 1
            self.state = s

    def latest(self) -> P.ControllerState | None:
        with self.lock:
            return self.state

    def _header(self) -> dict:
        self.seq += 1
        return {"sender": "bench-operator", "seq": self.seq, "stamp_ns": time.monotonic_ns(), "token": BENCH_TOKEN}

    def drive(self, t_end: float) -> None:
        """A figure of eight (|v| <= 4 cm/s, 8 s round), commands at 100 Hz, lease every 0.2 s."""
        k = 0
        t0 = time.monotonic()
        while (now := time.monotonic()) < t_end:
            if k % 20 == 0:
                self.pub_lease.put(P.encode(P.Lease(**self._header(), action="take", duration_s=0.5)))
            w = 2 * math.pi / 8.0
            t = now - t0
            v = (0.03 * math.sin(w * t), 0.02 * math.sin(2 * w * t), 0.0)
            cmd = P.OperatorCommand(**self._header(), velocity=v, source="gamepad", deadman=True)
            self.pub_cmd.put(P.encode(cmd))
            k += 1
            time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))

    def close(self) -> None:
        self.sub.undeclare()
        self.pub_cmd.undeclare()
        self.pub_lease.undeclare()
        self.session.close()


def _timing(s: P.ControllerState | None) -> tuple[int, int, int]:
    return (s.timing.overruns, s.timing.lost_periods, s.timing.periods) if s is not None else (0, 0, 0)


def _window(op: _Operator, pids_of, seconds: float, drive: bool) -> dict[str, float]:
    before = _timing(op.latest())
    e0 = op.estops
    cores = cores_over(pids_of, seconds, op.drive if drive else None)
    after = _timing(op.latest())
    minutes = max(after[2] - before[2], 1) / 60_000.0  # the controller's own periods
    return {
        "cores": cores,
        "overruns_per_minute": (after[0] - before[0]) / minutes,
        "lost_periods": after[1] - before[1],
        "estops": op.estops - e0,
    }


def bench_system(
    quick: bool = False, seconds: float | None = None, hog: bool = False, rig_process: bool = False
) -> dict[str, Any]:
    seconds = seconds if seconds is not None else (6.0 if quick else 30.0)
    if not 1.0 <= seconds <= 3600.0:
        raise ValueError(f"system benchmark phases must be in [1, 3600] s, got {seconds!r}")
    floor = measure_floor(min(seconds, 30.0), "sleep")
    port, web = _free_port(), _free_port()
    prefix = f"flexteleop/sysbench{port}"
    endpoint = f"tcp/127.0.0.1:{port}"
    up = subprocess.Popen(
        [sys.executable, "-m", "controller.cli", "up", "--prefix", prefix, "--listen", endpoint, "--port", str(web)]
        + (["--rig-process"] if rig_process else []),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    hog_proc = None
    op = _Operator(endpoint, prefix)
    result: dict[str, Any] = {**floor, "system_bench_seconds": seconds, "system_bench_hog": hog,
                              "system_bench_rig_process": rig_process}  # fmt: skip
    try:
        t_end = time.monotonic() + 600.0  # a fresh clone compiles the kernels first
        while time.monotonic() < t_end and not ((s := op.latest()) is not None and s.rig_connected):
            time.sleep(0.1)
        if op.latest() is None:
            raise RuntimeError("flexteleop up did not come up within 600 s")
        time.sleep(2.0)  # the console's first client-less seconds
        flex = lambda: tree_cpu(up.pid)  # noqa: E731
        short = min(seconds, 60.0)  # idle and browser-less driving: at most a minute each
        idle = _window(op, flex, short, drive=False)
        if hog:
            hog_proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        floor_driving = _LoadedFloor(short + 2.0, "floor_loaded_driving_")  # beside it (module doc, 6)
        driving = _window(op, flex, short, drive=True)
        result.update(floor_driving.result())
        result.update(
            system_cpu_cores_idle=idle["cores"],
            system_cpu_cores_driving=driving["cores"],
            overruns_per_minute_idle=idle["overruns_per_minute"],
            overruns_per_minute_driving=driving["overruns_per_minute"],
            lost_periods_driving=driving["lost_periods"],
            estops=idle["estops"] + driving["estops"],
        )
        chromium = shutil.which("chromium") or "/usr/bin/chromium"
        if os.path.exists(chromium):
            result.update(_with_browser(op, flex, seconds, f"http://127.0.0.1:{web}", chromium))
            result["estops"] += result.pop("_estops_browser")
        s = op.latest()
        result["estop_reason"] = s.estop_reason if s is not None else "no state"
        if s is not None:  # the rig's longest silences as the controller saw them, the whole run
            result["rig_gap_p99_us"] = s.timing.rig_gap_p99_us
            result["rig_gap_max_us"] = s.timing.rig_gap_max_us
        result["status_last"] = s.status if s is not None else ""
    finally:
        if hog_proc is not None:
            hog_proc.kill()
            hog_proc.wait()
        op.close()
        stop_all([up], 5.0)
    fl = max(result["floor_overruns_per_minute"], 1.0)  # a floor of 0 in a short run: one a minute
    for key in ("driving", "browser"):
        if f"overruns_per_minute_{key}" in result:
            result[f"overruns_ratio_{key}"] = result[f"overruns_per_minute_{key}"] / fl
    for key, floor_key in (("driving", "floor_loaded_driving_"), ("browser", "floor_loaded_")):
        if f"{floor_key}overruns_per_minute" in result and f"overruns_per_minute_{key}" in result:
            fl_loaded = max(result[f"{floor_key}overruns_per_minute"], 1.0)
            result[f"overruns_ratio_{key}_loaded"] = result[f"overruns_per_minute_{key}"] / fl_loaded
    return result


def _with_browser(op: _Operator, flex, seconds: float, url: str, chromium: str) -> dict[str, Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"browser": "playwright is not installed (pip install -e '.[test]')", "_estops_browser": 0}
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        try:
            page = b.new_page(viewport={"width": 1280, "height": 800})
            t0 = time.monotonic()
            page.goto(url)
            page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=120_000)
            page.evaluate("1")
            interactive = time.monotonic() - t0
            page.evaluate(PAGE_COUNTERS)
            browser_pids = lambda: {p: c for p, c in tree_cpu(os.getpid()).items() if _is_browser(p)}  # noqa: E731
            floor = _LoadedFloor(seconds + 2.0)  # phase 6, around this window (module doc)
            d0, c_br0, w0 = page.evaluate("window.__fx.frames"), browser_pids(), time.monotonic()
            w = _window(op, flex, seconds, drive=True)  # flexteleop's cores, overruns, e-stops
            d1, c_br1, elapsed = page.evaluate("window.__fx.frames"), browser_pids(), time.monotonic() - w0
            # the console's own count of states it sent to the page, as the page shows it (in the
            # folded Diagnostics, issue 27)
            page.get_by_text("Diagnostics", exact=True).first.click()
            page.wait_for_timeout(500)
            shown = re.findall(r"scene updates sent (\d+) Hz", page.inner_text("body"))
            t_answer = time.monotonic()
            page.evaluate("1")
            answer = time.monotonic() - t_answer
            loaded = floor.result()
        finally:
            b.close()
    br_cores = sum(c_br1[p] - c_br0[p] for p in c_br1 if p in c_br0) / elapsed
    return {
        "page_interactive_s": interactive,
        "page_answer_s_after_driving": answer,
        "system_cpu_cores_browser": w["cores"],
        "browser_cpu_cores": br_cores,
        "overruns_per_minute_browser": w["overruns_per_minute"],
        "lost_periods_browser": w["lost_periods"],
        "console_state_hz": float(shown[-1]) if shown else 0.0,
        "page_draw_hz": (d1 - d0) / elapsed,
        "_estops_browser": w["estops"],
        **loaded,
    }


class _LoadedFloor:
    """``floor_loaded_*`` (module doc, phase 6): a bare loop for ``seconds`` in a process of its
    own on the controller's CPU (:mod:`controller.runtime.placement`; unpinned where nothing is
    pinned). Returns once the loop's first period is due: its start (Python, imports, the
    real-time setup) is over before the window it is measured beside begins, and it ends after
    that window (``seconds`` longer than the window), so neither is counted against the
    controller."""

    def __init__(self, seconds: float, prefix: str = "floor_loaded_") -> None:
        self.prefix = prefix
        code = (
            "import json; from controller.runtime.clock import measure_floor; "
            f"r = measure_floor({seconds!r}, rt_priority={RT_PRIORITY + 1}, "
            "on_ready=lambda: print('ready', flush=True)); "
            "print(json.dumps(r))"
        )
        self.seconds = seconds
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, preexec_fn=plan().preexec("controller")
        )
        assert self.proc.stdout is not None
        self.ready = self.proc.stdout.readline().strip() == "ready"  # (blocks until then: a few s)

    def result(self) -> dict[str, Any]:
        out, _ = self.proc.communicate(timeout=self.seconds + 120.0)
        if self.proc.returncode != 0 or not self.ready:
            return {f"{self.prefix}note": f"the loaded floor's process failed ({self.proc.returncode})"}
        return {k.replace("floor_", self.prefix, 1): v for k, v in json.loads(out).items()}


BENCHMARKS = {"system": bench_system}
