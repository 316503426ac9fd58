"""Secure bus benchmark (``flexteleop bench --only secure_bus``): what mutual TLS and the hub's
access control (:mod:`controller.wire.secure`) cost, against plain TCP in the same run.

A controller and a rig process, probed by this process as their operator
(:func:`controller.benchmarks.runtime.probe_run`): command -> first changed setpoint back here
(the command goes to the controller, the setpoint comes back: both ways over the bus, through
the hub's router on the secure bus), and the two processes' CPU. Plain and secure runs
alternate, ``ROUNDS`` of each, so that the VM's drift (3-5x between days, minutes within one)
falls on both alike; the ratios pool each kind's probes. Certificates are made for the run in a
temporary directory (``flexteleop certs``).
"""

from __future__ import annotations

import tempfile
from typing import Any

import numpy as np

from controller.benchmarks.runtime import probe_run
from controller.wire.certs import make_certs

ROUNDS = 2  # plain, secure, plain, secure


def bench_secure_bus(quick: bool = False, seconds: float | None = None) -> dict[str, Any]:
    """``seconds``: the probed time of each kind (default 120 s, 10 s quick), split over the
    rounds."""
    if seconds is None:
        seconds = 10.0 if quick else 120.0
    if not 2.0 <= seconds <= 3600.0:
        raise ValueError(f"secure bus benchmark length must be in [2, 3600] s, got {seconds!r}")
    runs: dict[str, list[dict[str, Any]]] = {"plain": [], "secure": []}
    with tempfile.TemporaryDirectory(prefix="flexteleop-certs-") as d:
        make_certs(d)
        for _ in range(ROUNDS):
            for kind in ("plain", "secure"):
                runs[kind].append(probe_run(seconds / ROUNDS, secure=d if kind == "secure" else None))
    out: dict[str, Any] = {"secure_bus_seconds_each": seconds, "secure_bus_rounds": ROUNDS}
    for kind, rs in runs.items():
        lat = np.concatenate([r["_latencies_ms"] for r in rs])
        out[f"{kind}_cmd_to_setpoint_ms_p50"] = float(np.median(lat))
        out[f"{kind}_cmd_to_setpoint_ms_p99"] = float(np.percentile(lat, 99))
        out[f"{kind}_cmd_to_setpoint_samples"] = int(lat.size)
        out[f"{kind}_bus_cpu_cores"] = float(np.mean([r["bus_cpu_cores"] for r in rs]))
        out[f"{kind}_overruns_per_minute"] = float(np.mean([r["overruns_per_minute"] for r in rs]))
        out[f"{kind}_estop_reasons"] = [r["estop_reason"] for r in rs if r["estop_reason"]]
    out["secure_cmd_to_setpoint_p99_ratio"] = out["secure_cmd_to_setpoint_ms_p99"] / out["plain_cmd_to_setpoint_ms_p99"]
    out["secure_cmd_to_setpoint_p50_ratio"] = out["secure_cmd_to_setpoint_ms_p50"] / out["plain_cmd_to_setpoint_ms_p50"]
    out["secure_bus_cpu_ratio"] = out["secure_bus_cpu_cores"] / out["plain_bus_cpu_cores"]
    return out


BENCHMARKS = {"secure_bus": bench_secure_bus}
