"""``flexteleop up``: start the system.

Today this runs the simulated rig in real time (1 kHz on the wall clock), holding the middle
pose, and prints its state once a second; the controller and console processes join here as
they are built (distributed runtime and console issues). Ctrl-C or SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import signal
import time

import numpy as np


def run_up(args: argparse.Namespace) -> int:
    from rigsim.config import load_rig_config
    from rigsim.plant import Setpoint
    from rigsim.simulator import RigSim

    cfg = load_rig_config(args.rig)
    sim = RigSim(cfg)
    meas = sim.reset()
    stop = {"flag": False}

    def _stop(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print("flexteleop up: simulated rig running in real time (controller and console: not built yet)", flush=True)
    hold = Setpoint.hold(meas.encoders[:3])
    period_ns = int(round(sim.period_s * 1e9))
    t0 = time.perf_counter_ns()
    k = 0
    last_print = 0
    while not stop["flag"]:
        k += 1
        meas = sim.step(hold)
        if args.duration is not None and k * sim.period_s >= args.duration:
            break
        if k - last_print >= 1000:
            last_print = k
            x, y, th = sim.true_ee_pose()
            print(
                f"t = {meas.t_s:7.2f} s  EE = ({x:.4f} m, {y:.4f} m, {np.degrees(th):.2f} deg)  "
                f"status: {'holding: ' + meas.status.reason if meas.status.holding else 'ok'}",
                flush=True,
            )
        delay = t0 + k * period_ns - time.perf_counter_ns()
        if delay > 0:
            time.sleep(delay * 1e-9)
    print("flexteleop up: stopped", flush=True)
    return 0
