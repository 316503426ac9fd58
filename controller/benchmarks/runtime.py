"""Runtime benchmark (``flexteleop bench --only runtime``): controller + simulated rig as real
processes on a loopback Zenoh bus, measured from a third process like a console would.

- command-to-setpoint latency: at rest, one operator command is sent; the time until the first
  setpoint that differs from the resting one arrives back here (so it includes the way back);
- the controller's period error (lateness of each period start) and overruns, from its state;
- bus throughput per key;
- first, the machine's floors: the same 1 kHz clock with no work and nothing else running
  (:func:`controller.runtime.clock.measure_floor`), sleeping (``floor_*``, the controller's default
  mode) and spinning (``floor_busy_*``), up to 30 s each.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

from controller.runtime.clock import measure_floor
from controller.runtime.placement import plan
from controller.runtime.processes import stop_all
from controller.wire import protocol as P
from controller.wire.bus import BusOptions, open_session

BENCH_TOKEN = "bench-console-lease-token"  # the bench is its own operator (controller.runtime.authority)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_runtime(quick: bool = False, seconds: float | None = None) -> dict[str, Any]:
    """``seconds``: the measured run (default 60 s, 10 s quick); the controller's own figures
    are read from its state every ~0.55 s (each a window of its last 2048 periods)."""
    if seconds is None:
        seconds = 10.0 if quick else 60.0
    if not 1.0 <= seconds <= 3600.0:
        raise ValueError(f"runtime benchmark length must be in [1, 3600] s, got {seconds!r}")
    floor_s = min(seconds / 2.0, 30.0)
    floor = measure_floor(floor_s, "sleep")  # the controller's default clock
    floor.update({k.replace("floor_", "floor_busy_"): v for k, v in measure_floor(floor_s, "busy").items()})
    run = probe_run(seconds)
    del run["bus_cpu_cores"], run["_latencies_ms"]
    return {**run, **floor}


def probe_run(seconds: float, secure: str | None = None) -> dict[str, Any]:
    """A controller and a rig process on a bus of their own, probed for ``seconds`` by this
    process as their operator (module doc): the runtime figures, and ``bus_cpu_cores``, the two
    processes' CPU over the probed time [cores], and ``_latencies_ms``, every probe's latency.
    ``secure``: a certificate directory
    (:mod:`controller.wire.certs`) for the secure bus, else plain TCP on loopback."""
    port = _free_port()
    prefix = f"flexteleop/bench{port}"
    endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"
    sec = ["--secure", secure] if secure else []
    base = [sys.executable, "-m", "controller.cli"]
    place = plan()  # as flexteleop up places them; this observer runs with the others
    procs = [
        subprocess.Popen(
            [*base, "controller", "--prefix", prefix, "--listen", endpoint, *sec],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=place.preexec("controller"),
        ),
        subprocess.Popen(
            [*base, "rigsim", "--prefix", prefix, "--connect", endpoint, *sec],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=place.preexec("rig"),
        ),
    ]
    own_cpus = os.sched_getaffinity(0) if place.others is not None else None
    if place.others is not None:
        os.sched_setaffinity(0, place.others)
    opts = BusOptions(prefix=prefix, connect=(endpoint,), secure=secure)
    sessions = []
    try:
        sessions.append(open_session(opts, "console", 180.0))  # the operator's messages
        # what it watches: on the secure bus setpoints reach only the rig and the tools
        sessions.append(open_session(opts, "tool", 180.0) if secure else sessions[0])
        return _probe(sessions[0], sessions[1], prefix, seconds, procs)
    finally:
        for s in dict.fromkeys(sessions):
            s.close()
        stop_all(procs)
        if own_cpus is not None:
            os.sched_setaffinity(0, own_cpus)


TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def proc_stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, CPU seconds: user + system) of a live process, from /proc/<pid>/stat."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / TICKS


def _cpu_s(pids: list[int]) -> float:
    """CPU seconds of the live processes ``pids``."""
    return sum(st[1] for pid in pids if (st := proc_stat(pid)) is not None)


def _probe(session, watch, prefix: str, seconds: float, procs: list[subprocess.Popen]) -> dict[str, Any]:
    """The probes of :func:`probe_run`: commands from ``session``, state and setpoints seen by
    ``watch`` (the same session on the plain bus)."""
    lock = threading.Lock()
    bytes_by_key: dict[str, int] = {}
    states: list[P.ControllerState] = []
    setpoints: list[tuple[int, tuple[float, ...]]] = []

    def counter(name: str):
        def cb(sample) -> None:
            payload = bytes(sample.payload.to_bytes())
            with lock:
                bytes_by_key[name] = bytes_by_key.get(name, 0) + len(payload)
                if name == "controller/state":
                    states.append(P.decode(payload, P.ControllerState))
                elif name == "controller/setpoint":
                    setpoints.append((time.perf_counter_ns(), P.decode(payload, P.ActuatorSetpoint).position))

        return cb

    subs = [
        watch.declare_subscriber(P.key(prefix, n), counter(n))
        for n in ("controller/state", "controller/setpoint", "rig/measurement")
    ]
    pub_cmd = session.declare_publisher(P.key(prefix, "console/cmd"))
    pub_lease = session.declare_publisher(P.key(prefix, "console/lease"))
    try:
        t_end = time.monotonic() + 180.0
        while time.monotonic() < t_end:
            with lock:
                if states and states[-1].rig_connected:
                    break
            time.sleep(0.05)
        else:
            raise RuntimeError("controller and rig did not come up within 180 s")
        with lock:
            bytes_by_key.clear()
            setpoints.clear()
            overruns_before = states[-1].timing.overruns
        t0 = time.monotonic()
        cpu0 = _cpu_s([p.pid for p in procs])
        latencies = []
        seq = 0
        windows = []
        while time.monotonic() - t0 < seconds:
            # one latency probe: rest for 0.5 s (watchdog expired, setpoints constant), then a command
            time.sleep(0.5)
            with lock:
                rest = setpoints[-1][1] if setpoints else None
                windows.append(states[-1].timing)
            if rest is None:
                continue
            seq += 1
            lease = P.Lease(
                sender="bench-console",
                seq=seq,
                stamp_ns=time.monotonic_ns(),
                action="take",
                duration_s=1.0,
                token=BENCH_TOKEN,
            )
            pub_lease.put(P.encode(lease))
            time.sleep(0.05)
            seq += 1
            t_send = time.perf_counter_ns()
            pub_cmd.put(
                P.encode(
                    P.OperatorCommand(
                        sender="bench-console",
                        seq=seq,
                        stamp_ns=time.monotonic_ns(),
                        velocity=(-0.001, 0.0, 0.0),
                        source="gamepad",
                        deadman=True,
                        token=BENCH_TOKEN,
                    )
                )
            )
            deadline = time.monotonic() + 0.5
            found = None
            while time.monotonic() < deadline and found is None:
                with lock:
                    for t_sp, pos in setpoints[-50:]:
                        if t_sp > t_send and max(abs(a - b) for a, b in zip(pos, rest, strict=True)) > 0.0:
                            found = t_sp
                            break
                time.sleep(0.0002)
            if found is not None:
                latencies.append((found - t_send) * 1e-6)
        elapsed = time.monotonic() - t0
        with lock:
            final = states[-1]
            throughput = {k: v / elapsed for k, v in bytes_by_key.items()}
        cpu = (_cpu_s([p.pid for p in procs]) - cpu0) / elapsed
    finally:
        for s in subs:
            s.undeclare()
        pub_cmd.undeclare()
        pub_lease.undeclare()
    lat = np.asarray(latencies) if latencies else np.array([np.nan])
    overruns = int(final.timing.overruns) - int(overruns_before)
    p99s = np.array([w.period_error_p99_us for w in windows])
    return {
        "cmd_to_setpoint_ms_p50": float(np.median(lat)),
        "cmd_to_setpoint_ms_p99": float(np.percentile(lat, 99)),
        "cmd_to_setpoint_samples": int(np.sum(np.isfinite(lat))),
        "period_error_us_p99": float(p99s.max()),
        "period_error_us_p99_median_window": float(np.median(p99s)),
        "period_error_us_p99_total": float(final.timing.period_error_p99_total_us),
        "periods_total": int(final.timing.periods),
        "period_error_us_p50": float(np.median([w.period_error_p50_us for w in windows])),
        "step_us_p50": float(np.median([w.p50_us for w in windows])),
        "step_us_p99": float(max(w.p99_us for w in windows)),
        "step_us_p99_median_window": float(np.median([w.p99_us for w in windows])),
        "overruns": overruns,
        "overruns_per_minute": overruns / elapsed * 60.0,
        "overruns_before_run": int(overruns_before),
        "estop_reason": final.estop_reason,  # "" unless the controller latched during the run
        "runtime_seconds": elapsed,
        "bus_bytes_per_s": throughput,
        "bus_cpu_cores": cpu,
        "_latencies_ms": lat[np.isfinite(lat)],  # each probe's [ms] (for benchmarks that pool runs)
    }


def bench_floor(quick: bool = False, seconds: float | None = None) -> dict[str, Any]:
    """The (sleeping) floor alone (keys ``floor_only_*``), as long as a runtime run
    (``--runtime-seconds``, default 60 s): the overruns a loop that does nothing gets on this
    machine, to set a controller run of the same length against."""
    seconds = seconds if seconds is not None else (10.0 if quick else 60.0)
    if not 1.0 <= seconds <= 3600.0:
        raise ValueError(f"floor benchmark length must be in [1, 3600] s, got {seconds!r}")
    return {k.replace("floor_", "floor_only_"): v for k, v in measure_floor(seconds, "sleep").items()}


BENCHMARKS = {"runtime": bench_runtime, "floor": bench_floor}
