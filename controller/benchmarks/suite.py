"""``flexteleop bench``: runs the registered benchmarks and prints their figures.

Every package contributes a ``BENCHMARKS`` mapping of name -> function(quick) -> dict; the
flat JSON object merges their results (each key once).
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

from rigsim.errors import ConfigError

# run only when named with --only: the paper's scenarios on the exact plant take ~35 minutes, the
# random operator sessions ~5 (issue 26)
OPT_IN = ("claims_exact", "operator_sessions")


def _registry() -> dict[str, Any]:
    from controller.benchmarks.claims import BENCHMARKS as CLAIMS
    from controller.benchmarks.exact import BENCHMARKS as EXACT
    from controller.benchmarks.kernels import BENCHMARKS as CONTROL
    from controller.benchmarks.never_stuck import BENCHMARKS as NEVER_STUCK
    from controller.benchmarks.rig import BENCHMARKS as RIG
    from controller.benchmarks.runtime import BENCHMARKS as RUNTIME
    from controller.benchmarks.secure_bus import BENCHMARKS as SECURE
    from controller.benchmarks.system import BENCHMARKS as SYSTEM
    from controller.benchmarks.weaves import BENCHMARKS as WEAVES

    return {**RIG, **EXACT, **CONTROL, **RUNTIME, **SECURE, **SYSTEM, **WEAVES, **NEVER_STUCK, **CLAIMS,
            "console": _console}  # fmt: skip


def _console(quick: bool = False) -> dict[str, Any]:
    """The console's figures (``console/bench.py``), run as its own program: the controller
    never imports the console."""
    import subprocess

    seconds = "5" if quick else "20"
    out = subprocess.run(
        [sys.executable, "-m", "console.bench", "--json", "--duration", seconds],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if out.returncode != 0:
        raise ConfigError("console benchmark", (out.stderr.strip().splitlines() or ["failed"])[-1])
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_benchmarks(
    only: list[str] | None,
    as_json: bool,
    quick: bool,
    out: str | None,
    runtime_seconds: float | None = None,
    hog: bool = False,
    rig_process: bool = False,
) -> int:
    registry = _registry()
    names = only or [n for n in registry if n not in OPT_IN]
    unknown = [n for n in names if n not in registry]
    if unknown:
        raise ConfigError("--only", f"unknown benchmark(s) {unknown}; known: {sorted(registry)}")
    result: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": _cpus()},
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "quick": quick,
    }
    for name in names:
        if not as_json:
            print(f"running {name} ...", file=sys.stderr, flush=True)
        timed = name in ("runtime", "floor", "system", "secure_bus")
        extra: dict[str, Any] = {"seconds": runtime_seconds} if timed and runtime_seconds else {}
        if name == "system" and hog:
            extra["hog"] = True
        if name == "system" and rig_process:
            extra["rig_process"] = True
        figures = registry[name](quick=quick, **extra)
        result.update(figures)
        if not as_json:
            for key, value in figures.items():
                if isinstance(value, (int, float)):
                    print(f"  {key:<32} {value:.4g}")
                elif isinstance(value, dict) and "median" in value:
                    print(f"  {key:<32} median {value['median']:.4g}  [{value['min']:.4g} .. {value['max']:.4g}]")
    text = json.dumps(result, indent=None if as_json else 2)
    if as_json:
        print(text)
    if out:
        Path(out).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


def _cpus() -> int:
    import os

    return os.cpu_count() or 1
