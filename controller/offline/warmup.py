"""``flexteleop warmup``: compile every 1 kHz kernel into numba's on-disk cache, in parallel.

A fresh clone (or any edit of a kernel source: :mod:`rigsim.numerics.jit` keys the cache by a
hash of them all) compiles the kernels on first use: minutes on this 2-core machine, paid by
whichever process gets there first -- the first browser test's controller, a scenario, the rig.
This command pays it up front and says how long it took. Two processes (``--jobs 2``): one
compiles the rig's period (the plant's model, servos, sensors), then the rigid inversion's
pipeline and its lockstep block; the other the flexible inversion's pipeline (avoidance, the
feasibility stage, the flexible inversion) and its lockstep block, which links the rig's period,
in the cache by then. The rig's chain is the shorter one, so the rigid one follows it there
(measured cold, same window: 115.6 s against 131.6 s with both inversions in the control
process; what both pipelines share may compile twice). With a warm cache every part takes
about a second.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

PARTS = ("rig", "control")


def warm_rig() -> None:
    """The simulated rig's period (second-order plant, servos, sensors, camera)."""
    from rigsim.config import load_rig_config
    from rigsim.simulator import RigSim

    rig = RigSim(load_rig_config())
    rig.reset(np.zeros(3))
    sp = np.zeros(6)
    for _ in range(3):
        rig.advance(sp)


def warm_control(with_lockstep: bool = True, inversions: tuple[str, ...] = ("flexible", "rigid")) -> None:
    """The controller's fused step for ``inversions``, then (``with_lockstep``) the lockstep
    runner's compiled blocks for them, which link the rig's period too."""
    from controller.control.avoidance import load_preset
    from controller.control.pipeline import Pipeline
    from controller.control.weights import load_default_weights
    from rigsim.config import load_rig_config

    cfg = load_rig_config()
    hands = np.array([[1.275, 0.95, 0.0]])  # a hand 38 cm above the EE at the middle pose
    for inversion in inversions:
        pipe = Pipeline(cfg, load_preset("table4"), load_default_weights(), inversion=inversion)
        pipe.reset(np.zeros(3))
        for _ in range(3):
            pipe.step_into(np.array([0.01, 0.0, 0.0]), "gamepad", hands)
    if not with_lockstep:
        return
    from controller.offline.lockstep import run_scenario
    from controller.offline.scenario import scenario_from_dict

    sc = scenario_from_dict(
        {"name": "warmup", "duration_s": 0.02, "start": [0.0, 0.0, 0.0],
         "operator": {"source": "gamepad", "samples": [[0.0, 0.01, 0.0, 0.0]]},
         "hands": [{"id": 1, "radius_m": 0.0, "waypoints": [[0.0, 1.275, 0.95]]}]}
    )  # fmt: skip
    for inversion in inversions:
        run_scenario(sc, cfg, inversion=inversion, seed=1)


def warm_part(part: str) -> float:
    """Compile one part in this process; the seconds it took."""
    t0 = time.perf_counter()
    if part == "rig":  # then the rigid inversion's chain: the control process has the flexible one
        warm_rig()
        warm_control(inversions=("rigid",))
    elif part == "control":
        warm_control(inversions=("flexible",))
    else:
        raise ValueError(f"unknown part {part!r}, known: {PARTS}")
    return time.perf_counter() - t0


def warmup(jobs: int = 2, out=sys.stdout) -> int:
    """Compile every part, ``jobs`` processes at a time (1: in this process, in order); prints a
    line per part and the total; returns 0, or 1 if a part failed (its error on stderr)."""
    t0 = time.perf_counter()
    if jobs <= 1:
        for part in PARTS:
            print(f"warmup: {part} compiled in {warm_part(part):.1f} s", file=out, flush=True)
        print(f"warmup: done in {time.perf_counter() - t0:.1f} s", file=out, flush=True)
        return 0
    # the rig's chain first in its own process: the control process reaches its lockstep block
    # (which calls the rig's period) last, by when the rig's kernels are in the cache
    procs = {part: subprocess.Popen([sys.executable, "-m", "controller.offline.warmup", part]) for part in PARTS}
    failed = [part for part, p in procs.items() if p.wait() != 0]
    status = f"failed: {', '.join(failed)}" if failed else "done"
    print(f"warmup: {status} in {time.perf_counter() - t0:.1f} s ({jobs} processes)", file=out, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":  # one part, in this process (what ``warmup`` starts)
    print(f"warmup: {sys.argv[1]} compiled in {warm_part(sys.argv[1]):.1f} s", flush=True)
