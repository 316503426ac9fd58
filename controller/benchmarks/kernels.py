"""Benchmarks of the inversion (``flexteleop bench``): the 1 kHz step, its numpy reference, rigid.

The flexible step is timed per call with ``perf_counter_ns`` along the test trajectory (10 cm in
0.5 s, then rest), after a warm-up run, so that p99 includes whatever the machine does.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from controller.benchmarks.inverse_numpy import rk4_step_numpy
from controller.benchmarks.rig import _spread
from controller.control.inversion import FlexibleInversion, RigidInversion
from controller.control.weights import load_default_weights
from controller.offline.weight_search import quintic
from rigsim.config import load_rig_config

MOVE = np.array([-0.10, 0.0, 0.0])
MOVE_S = 0.5


def _trajectory(y0: np.ndarray, n: int, dt: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for k in range(1, n + 1):
        p, v, a = quintic(k * dt, MOVE_S)
        out.append((y0 + MOVE * p, MOVE * v, MOVE * a))
    return out


def bench_inversion(quick: bool = False) -> dict[str, Any]:
    """Flexible RK4 step (compiled: 4 RHS with 2 QRs each, plus the health check), the same step
    through the public Python method, the plain-numpy step, and the rigid Newton step."""
    cfg = load_rig_config()
    flex = FlexibleInversion(cfg, load_default_weights())
    dt = flex.period_s
    y0 = flex.reset(np.zeros(3))
    n = 1000 if quick else 3000
    traj = _trajectory(y0, n, dt)
    kernel_us: list[float] = []
    public_us: list[float] = []
    for rep in range(2 if quick else 4):
        flex.reset(np.zeros(3))
        for y, v, a in traj:
            flex._inp[:6] = flex._prev
            flex._inp[6:9] = v
            flex._inp[9:12] = a
            flex._yd[:] = y
            t0 = time.perf_counter_ns()
            flex._advance()
            t1 = time.perf_counter_ns()
            flex._prev[:3] = v
            flex._prev[3:] = a
            if rep > 0:
                kernel_us.append((t1 - t0) * 1e-3)
        flex.reset(np.zeros(3))
        for y, v, a in traj:
            t0 = time.perf_counter_ns()
            flex.step(y, v, a)
            if rep > 0:
                public_us.append((time.perf_counter_ns() - t0) * 1e-3)
    k = np.asarray(kernel_us)
    # plain-numpy step at the same states (fewer: it is slow)
    flex.reset(np.zeros(3))
    numpy_us = []
    prev = np.zeros(6)
    for y, v, a in traj[: 200 if quick else 600]:
        inputs = np.concatenate([prev, v, a])
        t0 = time.perf_counter_ns()
        rk4_step_numpy(flex, flex.q, flex.qd, inputs, dt)
        numpy_us.append((time.perf_counter_ns() - t0) * 1e-3)
        flex.step(y, v, a)
        prev = np.concatenate([v, a])
    rigid = RigidInversion(cfg)
    rigid.reset(np.zeros(3))
    rigid_us = []
    for y, v, a in traj[: 500 if quick else 2000]:
        t0 = time.perf_counter_ns()
        rigid.step(y, v, a)
        rigid_us.append((time.perf_counter_ns() - t0) * 1e-3)
    ks, ns = _spread(list(k)), _spread(numpy_us)
    return {
        "inversion_step_us_median": ks["median"],
        "inversion_step_us_p99": float(np.percentile(k, 99)),
        "inversion_step_us": ks,
        "inversion_public_step_us": _spread(public_us),
        "inversion_numpy_step_us": ns,
        "inversion_numpy_ratio": ns["median"] / ks["median"],
        "rigid_step_us_median": float(np.median(rigid_us)),
        "rigid_step_us": _spread(rigid_us),
    }


def bench_avoidance(quick: bool = False) -> dict[str, Any]:
    """Avoidance step (5 control points x 2 hands) and its cost over (points x hands)."""
    import dataclasses

    from controller.control.avoidance import Avoidance, AvoidanceParams
    from rigsim.model import RobotModel

    base = load_rig_config()
    model = RobotModel(base, base.modes.controller_link2, base.modes.controller_link3)
    q = model.assemble(0.02, -0.01, 0.3)
    rng = np.random.default_rng(3)

    def timed(n_cp: int, n_hands: int, reps: int) -> float:
        xs = tuple(np.linspace(base.geometry.link3_length_m, 0.0, n_cp))
        cfg = dataclasses.replace(base, control_points=dataclasses.replace(base.control_points, link3_positions_m=xs))
        params = AvoidanceParams(0.35, 5.0, 0.6, 0.35, 5.0, tuple([0.5] * n_cp), -1)
        av = Avoidance(cfg, params, model)
        hands = np.column_stack([rng.uniform(0.9, 1.4, n_hands), rng.uniform(0.2, 0.8, n_hands), np.zeros(n_hands)])
        av.step(q, np.zeros(3), hands)
        samples = []
        for _ in range(reps):
            t0 = time.perf_counter_ns()
            av.step(q, np.zeros(3), hands)
            samples.append((time.perf_counter_ns() - t0) * 1e-3)
        return float(np.median(samples))

    reps = 300 if quick else 2000
    base_us = timed(5, 2, reps * 2)
    grid = []
    for n_cp in (5, 20, 50):
        for n_h in (1, 5, 20):
            grid.append((n_cp * n_h, timed(n_cp, n_h, reps)))
    pairs = np.array([g[0] for g in grid], dtype=float)
    us = np.array([g[1] for g in grid])
    slope, intercept = np.polyfit(pairs, us, 1)
    return {
        "avoidance_step_us_median": base_us,
        "avoidance_us_per_pair": float(slope),
        "avoidance_fixed_us": float(intercept),
        "avoidance_grid_us": {f"{int(p)}": float(u) for p, u in zip(pairs, us, strict=True)},
    }


def bench_lockstep(quick: bool = False) -> dict[str, Any]:
    """One full lockstep scenario (pipeline + flexible inversion + rig, both built in each run) in
    simulated s per wall s; after one untimed run that compiles or loads the kernels."""
    from controller.offline.lockstep import run_scenario
    from controller.offline.scenario import load_scenario

    cfg = load_rig_config()
    sc = load_scenario("limit-braking")
    run_scenario(sc, cfg)
    factors = []
    for _ in range(1 if quick else 5):
        _, m = run_scenario(sc, cfg)
        factors.append(m["sim_time_s"] / m["wall_time_s"])
    s = _spread(factors)
    return {"lockstep_realtime_factor": s["median"], "lockstep_realtime_factor_spread": s}


def bench_feasibility(quick: bool = False) -> dict[str, Any]:
    """The feasibility stage's cost inside the fused 1 kHz step: the same pipeline, the stage off,
    on in the scale mode and on in the closest mode (``feasibility.mode``) in rotating blocks of
    periods on one moving command (same run, same cache state), so the difference of the
    medians is each mode's own cost on this machine today; then both modes where the stage binds
    (slider a 2 mm inside its lower hard bound, a command that drives it there: the closest
    mode's QP runs every period), rotating too; and the pipeline's lockstep speed with and
    without the stage, interleaved run by run."""
    from controller.control import _pipeline as KP
    from controller.control import feasibility as FE
    from controller.control.avoidance import load_preset
    from controller.control.pipeline import Pipeline
    from controller.control.weights import load_default_weights
    from controller.offline.lockstep import run_scenario
    from controller.offline.scenario import load_scenario

    cfg = load_rig_config()
    pipe = Pipeline(cfg, load_preset("table3"), load_default_weights())
    hands = np.zeros((0, 3))
    v = np.array([0.03, 0.02, 0.1])  # inside every limit: the stage computes but passes
    modes = ("off", "scale", "closest")
    samples: dict[str, list[float]] = {m: [] for m in modes}
    blocks = 30 if quick else 150
    for b in range(blocks):
        mode = modes[b % 3]
        pipe.feasibility_on = mode != "off"
        pipe.feasibility_mode = "scale" if mode == "off" else mode
        pipe.reset(np.zeros(3))
        for k in range(300):
            t0 = time.perf_counter_ns()
            pipe.step_into(v if k < 200 else -v, "gamepad", hands)
            samples[mode].append((time.perf_counter_ns() - t0) * 1e-3)
    med = {m: float(np.median(samples[m])) for m in modes}
    # bound: +theta drives slider a towards its lower bound (controller.offline.stuck module doc)
    q_pin = np.array([-pipe._feas_prm[FE.PRM_HI] + 2e-3, 0.0, 0.0])
    v_pin = np.array([0.03, 0.02, 0.25])
    pinned: dict[str, list[float]] = {"scale": [], "closest": []}
    pipe.feasibility_on = True
    for b in range(blocks // 3 * 2):
        mode = ("scale", "closest")[b % 2]
        pipe.feasibility_mode = mode
        pipe.reset(q_pin)
        for _ in range(300):
            t0 = time.perf_counter_ns()
            pipe.step_into(v_pin, "gamepad", hands)
            pinned[mode].append((time.perf_counter_ns() - t0) * 1e-3)
    pin = {m: float(np.median(pinned[m])) for m in pinned}
    # a hand 11 cm beside link 3 on the rail's side (the stuck probe's, controller.offline.stuck):
    # the push raises c into the stretch limit, and the closest mode evades (its second QP, with
    # the clearance row, runs in most periods); both modes with the same hand, rotating
    from controller.offline.stuck import hand_point

    hand = np.array([[*hand_point(cfg, "rail", 0.11, np.zeros(3)), 0.0]])
    evading: dict[str, list[float]] = {"scale": [], "closest": []}
    evade_share: list[float] = []
    for b in range(blocks // 3 * 2):
        mode = ("scale", "closest")[b % 2]
        pipe.feasibility_mode = mode
        pipe.reset(np.zeros(3))
        for k in range(600):
            t0 = time.perf_counter_ns()
            pipe.step_into(np.zeros(3), "gamepad", hand)
            if k >= 300:  # the push has built up (the 12 Hz distance filter, the return filter)
                evading[mode].append((time.perf_counter_ns() - t0) * 1e-3)
                if mode == "closest":
                    evade_share.append(float(pipe.out[KP.OUT_FEAS + FE.OUT_EVADE] == FE.EVADE_MOVING))
    pipe.feasibility_mode = "scale"
    ev = {m: float(np.median(evading[m])) for m in evading}
    sc = load_scenario("limit-braking")
    factors: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(1 if quick else 3):
        for on in (True, False):
            _, m = run_scenario(sc, cfg, feasibility=on)
            factors[on].append(m["sim_time_s"] / m["wall_time_s"])
    with_f, without_f = float(np.median(factors[True])), float(np.median(factors[False]))
    scale_us, closest_us = med["scale"] - med["off"], med["closest"] - med["off"]
    return {
        "feasibility_us_median": scale_us,
        "feasibility_closest_us_median": closest_us,
        "feasibility_closest_over_scale": closest_us / scale_us if scale_us > 0 else float("nan"),
        "pipeline_step_us_median_with_feasibility": med["scale"],
        "pipeline_step_us_median_with_feasibility_closest": med["closest"],
        "pipeline_step_us_median_without_feasibility": med["off"],
        "pipeline_step_us_median_at_a_bound_scale": pin["scale"],
        "pipeline_step_us_median_at_a_bound_closest": pin["closest"],
        "feasibility_closest_extra_us_at_a_bound": pin["closest"] - pin["scale"],
        "pipeline_step_us_median_beside_a_hand_scale": ev["scale"],
        "pipeline_step_us_median_beside_a_hand_closest": ev["closest"],
        "feasibility_closest_extra_us_beside_a_hand": ev["closest"] - ev["scale"],
        "closest_evading_share_beside_a_hand": float(np.mean(evade_share)),
        "lockstep_realtime_factor_with_feasibility": with_f,
        "lockstep_realtime_factor_without_feasibility": without_f,
        "lockstep_feasibility_ratio": with_f / without_f,
    }


BENCHMARKS = {
    "inversion": bench_inversion,
    "avoidance": bench_avoidance,
    "lockstep": bench_lockstep,
    "feasibility": bench_feasibility,
}
