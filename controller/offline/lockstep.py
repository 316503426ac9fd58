"""Lockstep runner: the control pipeline and the simulated rig in one process, simulated time.

No wall clock, no bus; seeded: the same scenario and options give the same run bit for bit.
Per period: the pipeline turns the scenario's operator velocity and hands into actuator
setpoints, the rig executes them, and everything is logged for the metrics and the plots.
The supervisor is the live controller's (:class:`controller.runtime.supervisor.Supervisor`): a
limit-checker trip or an inversion error latches the e-stop, and the rig then holds the last
setpoint that passed, at zero velocity, for the rest of the run, as it would on the bus.
Metrics use what a user of the real rig would measure: the camera's end-effector pose
(compared with y_d at each frame's capture time), the encoders for limit margins, and the
rig's own (true) link 3 for collisions, so that a rigid inversion's ringing counts.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from controller.control import _pipeline as KP
from controller.control.avoidance import load_preset
from controller.control.inversion import InversionError
from controller.control.pipeline import Pipeline
from controller.control.status import CODE as STATUS_CODE
from controller.control.status import status_codes, status_summary
from controller.control.weights import RedefinitionWeights, load_default_weights
from controller.offline import _lockstep as LK
from controller.offline.per_period import run_periods
from controller.offline.run_log import RunLog
from controller.offline.scenario import Scenario
from controller.offline.scenario_metrics import claim_metrics
from controller.runtime.supervisor import Limits, Supervisor
from rigsim.config import RigConfig
from rigsim.errors import ConfigError
from rigsim.plant import CompiledPlant, SimulatedPlant
from rigsim.simulator import RigSim, SimOptions

PLANTS = ("default", "exact")
_BLOCK_PERIODS = 500  # periods per compiled call at most (the progress bar moves between calls)


def run_scenario(
    sc: Scenario,
    cfg: RigConfig,
    *,
    inversion: str = "flexible",
    avoid: bool = True,
    braking: bool = True,
    seed: int | None = None,
    weights: RedefinitionWeights | None = None,
    sim_options: SimOptions | None = None,
    progress: Callable[[float], None] | None = None,
    preset: str | None = None,
    feasibility: bool = True,
    plant: str = "default",
    python_periods: bool = False,
    params: Sequence[tuple[float, dict]] = (),
    feasibility_mode: str = "closest",
) -> tuple[RunLog, dict]:
    """Run ``sc`` and return its log and metrics (keys of ``flexteleop scenario --json``).

    ``preset`` overrides the scenario's avoidance preset (e.g. the repulsive comparison run).
    ``plant``: ``default`` (:class:`RigSim`, its compiled period) or ``exact`` (the exact-beam
    plant, :mod:`rigsim.exact_plant`, period by period in Python: :mod:`controller.offline.per_period`,
    about 0.02 of real time); ``python_periods`` runs RigSim that way too (the test that both
    paths agree).

    ``params``: live parameter values (names and values of ``flexteleop params``,
    :mod:`controller.runtime.params`) as (t [s], values) in time order, applied as the live
    controller applies a set (:class:`~controller.runtime.params.ParamStore`, between two
    periods): those at t <= 0 before the run, the others before the first period ending after t
    (compiled path only; the per-period path takes only t <= 0). A replay's recorded parameters
    (:mod:`controller.offline.replay`). ``feasibility_mode``: the feasibility stage's step 1,
    "scale" (one factor on the whole command, the default) or "closest" (issue 26, opt-in)."""
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {plant!r}")
    wall0 = time.perf_counter()
    sc.check_rig(cfg)  # a start the supervisor would refuse, said with the file and the key
    pipe = Pipeline(
        cfg,
        load_preset(preset or sc.preset),
        weights or load_default_weights(),
        inversion=inversion,
        braking=braking,
        avoid=avoid,
        feasibility=feasibility,
        feasibility_mode=feasibility_mode,
    )
    opts = sim_options or SimOptions(seed=seed)
    changes = [(float(t_c), dict(v)) for t_c, v in params]
    while changes and changes[0][0] <= 0.0:
        _apply_params(pipe, changes.pop(0)[1])
    if plant == "exact" or python_periods:
        if changes:
            raise ConfigError("params", f"parameter changes during a run ({len(changes)}, the first at "
                              f"{changes[0][0]:.3f} s) are applied on the compiled path only")  # fmt: skip
        return _run_per_period(sc, cfg, pipe, opts, plant, progress, wall0)
    rig: CompiledPlant = RigSim(cfg, opts)  # only the plant seam's compiled sim extension from here on
    rig.reset(sc.start)
    pipe.reset(sc.start)
    # the inputs of every period up front (the same numbers as per period), then compiled blocks
    # of periods (controller.offline._lockstep) that write the log rows; Python handles their events
    t, u_all, hands_log, column = _scenario_inputs(sc, rig.period_s)
    n, m = t.size, hands_log.shape[1]
    out_log = np.empty((n, pipe.out.size))
    rig_log = np.empty((n, 4 + 3))  # encoders, true EE pose
    q_log = np.empty((n, rig.model.n))
    cam_log = np.empty((n + 1, 4))  # camera frames: t_capture, EE pose (at most one a period)
    sp = np.zeros(6)  # the rig's setpoint [q_a, q_a'] (the hold point after an e-stop)
    rig.set_hands({hid: hands_log[0, i, :2] for hid, i in column.items()})
    perm = np.array([column[hid] for hid in sorted(column)], dtype=np.int64)  # the camera's order
    logs = (u_all, hands_log, perm, out_log, rig_log, q_log, cam_log, sp)
    fixed, src, arena = pipe.fused_args, pipe.source_code(sc.source, m), rig.kernel_arena
    block = LK.block_flexible if pipe.inversion.mode == "flexible" else LK.block_rigid
    # the live supervisor's rules; its watchdog and rig link have nothing to watch in lockstep
    sup = Supervisor(Limits.from_config(cfg), watchdog_s=1.0, rig_timeout_s=1.0)
    lim = LK.limit_row(sup.limits)
    ctl = np.zeros(LK.CTL_SIZE, dtype=np.int64)
    estop: dict | None = None
    limit_trip: dict | None = None
    rig_refusal: dict | None = None

    def latch(k: int, reason: str, detail: str) -> None:
        """The controller's reaction in period k: e-stop; the last setpoint that passed holds."""
        nonlocal estop
        sup.latch(f"{reason}: {detail}")
        estop = {"t_s": float(t[k]), "reason": reason, "detail": detail}
        if k == 0:
            raise RuntimeError(f"the first period e-stopped: {reason}: {detail}")
        out_log[k:] = out_log[k - 1]  # the last good period stays in effect
        sp[:3] = out_log[k - 1, KP.OUT_Q_A : KP.OUT_Q_A + 3]
        sp[3:] = 0.0
        ctl[LK.CTL_ESTOP] = 1

    change_k = [int(np.searchsorted(t, t_c)) for t_c, _ in changes]  # the first period ending after t_c
    while ctl[LK.CTL_K] < n:
        while changes and change_k[0] <= ctl[LK.CTL_K]:  # between two periods, as the live loop
            _apply_params(pipe, changes.pop(0)[1])
            change_k.pop(0)
            fixed = pipe.fused_args  # a new inversion rebinds them
            block = LK.block_flexible if pipe.inversion.mode == "flexible" else LK.block_rigid
        ctl[LK.CTL_END] = min(int(ctl[LK.CTL_K]) + _BLOCK_PERIODS, n, *change_k[:1])
        ctl[LK.CTL_HOLDING] = rig.status.holding
        code = block(fixed, src, arena, logs, lim, ctl)
        k = int(ctl[LK.CTL_K])
        if code == LK.BLOCK_NOISE:
            rig.refill_camera_noise()
        elif code == LK.BLOCK_PIPELINE:
            try:
                pipe.raise_for(int(ctl[LK.CTL_PIPE_STATUS]))
            except InversionError as exc:
                latch(k, exc.reason, exc.detail)
        elif code == LK.BLOCK_LIMIT:
            limits = sup.limits
            if ctl[LK.CTL_LIMIT] == LK.LIMIT_MEASURED:
                why = limits.position_trip("measured actuator", rig.encoders)
                why = why or limits.strain_trip(rig.strains_noiseless)
            else:
                qa = pipe.out[KP.OUT_Q_A : KP.OUT_Q_A + 6]
                why = limits.position_trip("desired actuator", qa[:3]) or limits.speed_trip(qa[3:])
            if why is None:
                raise AssertionError("the compiled limit check and the supervisor disagree")
            limit_trip = {"t_s": float(t[k]), "reason": why.removeprefix("limit: ")}
            latch(k, "limit", why.removeprefix("limit: "))
        elif code == LK.BLOCK_DIVERGED:
            rig.raise_diverged()
        elif code == LK.BLOCK_RIG:
            rig.after_period(sp)
            if rig_refusal is None and rig.status.holding:
                rig_refusal = {"t_s": float(t[k - 1]), "reason": rig.status.reason}
        if progress is not None:
            progress(k / n)
    if m:
        xs = cfg.control_points.link3_positions_m
        coefs = np.array([rig.model.point_coefficients(3, x)[1] for x in xs])
        k0 = rig.model.point_coefficients(3, xs[0])[0]
        vals = rig.model.vector_values_along(q_log)[:, k0 : k0 + coefs.shape[1]]
        pts = np.matmul(coefs, vals)  # (N, points, 2), as coefs @ vals per period
        diff = pts[:, :, None, :] - hands_log[:, None, :, :2]
        d_true = np.min(np.linalg.norm(diff, axis=3) - hands_log[:, None, :, 2], axis=(1, 2))
    else:
        d_true = np.full(n, np.inf)
    frames = int(ctl[LK.CTL_FRAMES])
    ev = Events(estop, limit_trip, rig_refusal)
    return _finish(sc, cfg, pipe, t, out_log, rig_log, cam_log[:frames], d_true, hands_log, ev, wall0)


def _apply_params(pipe: Pipeline, values: dict) -> None:
    """``values`` (parameter name -> value) that differ from ``pipe``'s, applied as the live
    controller applies a set (:class:`ParamStore`; forced and at rest: they were accepted live).
    Raises ConfigError naming the fields it refuses."""
    from controller.runtime.params import ParamStore

    store = ParamStore(pipe, lambda: True)
    now = store.snapshot()
    todo = {k: v for k, v in values.items() if k in now and _differs(now[k], v)}
    if not todo:
        return
    errors = store.request_set(todo, True)
    if errors:
        raise ConfigError("params", "; ".join(f"{k}: {v}" for k, v in errors.items()))
    store.apply_pending()


def _differs(a, b) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return list(a) != list(b) if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) else True
    return a != b


def _scenario_inputs(sc: Scenario, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, int]]:
    """Period end times t [s], operator velocities (n, 3), hands (n, m, 3) and each hand id's
    column (the camera sees one hand per id: the last of a repeated id), for periods of ``dt``."""
    n, m = int(round(sc.duration_s / dt)), len(sc.hands)
    t = np.arange(1, n + 1) * dt
    u_all = np.ascontiguousarray(sc.operator_velocities(t), dtype=float)
    hands_log = np.ascontiguousarray(sc.hands_along(t), dtype=float).reshape(n, m, 3)
    ids = [h.hand_id for h in sc.hands]
    return t, u_all, hands_log, {ids[i]: i for i in range(m)}


@dataclass
class Events:
    """A run's e-stop, limit-checker trip and refused setpoint (each None or a dict with t_s)."""

    estop: dict | None
    limit_trip: dict | None
    rig_refusal: dict | None


def _run_per_period(sc, cfg, pipe, opts, plant, progress, wall0) -> tuple[RunLog, dict]:
    """:func:`run_scenario` period by period in Python (:mod:`controller.offline.per_period`)."""
    rig, points = _plant_and_points(cfg, opts, plant)
    rig.reset(sc.start)
    pipe.reset(sc.start)
    t, u_all, hands_log, column = _scenario_inputs(sc, rig.period_s)
    sup = Supervisor(Limits.from_config(cfg), watchdog_s=1.0, rig_timeout_s=1.0)
    per = run_periods(rig, pipe, sup, t, u_all, sc.source, hands_log, column, points, progress)
    ev = Events(per.estop, per.limit_trip, per.rig_refusal)
    return _finish(sc, cfg, pipe, t, per.out_log, per.rig_log, per.cam, per.d_true, hands_log, ev, wall0)


def _plant_and_points(cfg, opts, plant: str) -> tuple[SimulatedPlant, Callable[[], np.ndarray]]:
    """The plant, and a function giving its link-3 control points now ((points, 2) [m])."""
    xs = cfg.control_points.link3_positions_m
    if plant == "exact":
        from rigsim.exact_plant import ExactPlant  # Exudyn: the optional 'exact' extra

        exact = ExactPlant(cfg, opts)
        return exact, lambda: exact.link3_points(xs)
    sim = RigSim(cfg, opts)
    coefs = np.array([sim.model.point_coefficients(3, x)[1] for x in xs])
    k0 = sim.model.point_coefficients(3, xs[0])[0]
    return sim, lambda: coefs @ sim.model.vector_values(sim.q)[k0 : k0 + coefs.shape[1]]


def _finish(sc, cfg, pipe, t, out_log, rig_log, cam, d_true, hands_log, ev: Events, wall0) -> tuple[RunLog, dict]:
    """The run's log and metrics from its period arrays (module doc; both paths)."""
    estop, limit_trip, rig_refusal = ev.estop, ev.limit_trip, ev.rig_refusal
    col = {name: out_log[:, i : i + 3] for name, i in (("y_d", KP.OUT_Y_D), ("qad", KP.OUT_Q_A),
                                                      ("fac", KP.OUT_BRAKING), ("ub", KP.OUT_UNBRAKED))}
    b_pi = np.ascontiguousarray(out_log[:, KP.OUT_B_PI])
    d_crit = np.ascontiguousarray(out_log[:, KP.OUT_D_CRIT])
    y_user = np.ascontiguousarray(out_log[:, KP.OUT_Y_USER : KP.OUT_Y_USER + 3])  # the pipeline's own
    log = {
        "y_d": np.ascontiguousarray(col["y_d"]),
        "y_user": y_user,
        "ee": np.ascontiguousarray(rig_log[:, 4:]),
        "qad": np.ascontiguousarray(col["qad"]),
        "qam": np.ascontiguousarray(rig_log[:, :3]),
        "fac": np.ascontiguousarray(col["fac"]),
        "ub": np.ascontiguousarray(col["ub"]),
        "yb": b_pi[:, None] * col["ub"],
    }
    cam_t_arr, cam_ee_arr = cam[:, 0].copy(), cam[:, 1:].copy()
    t_all = np.concatenate([[0.0], t])
    y_all = np.vstack([log["y_d"][:1], log["y_d"]])
    y_at = np.column_stack([np.interp(cam_t_arr, t_all, y_all[:, d]) for d in range(2)])
    cam_err = np.linalg.norm(cam_ee_arr[:, :2] - y_at, axis=1) if cam_t_arr.size else np.zeros(0)
    run = RunLog(
        t,
        log["y_d"],
        log["y_user"],
        log["ee"],
        log["qad"],
        log["qam"],
        b_pi,
        log["fac"],
        d_crit,
        d_true,
        log["ub"],
        log["yb"],
        hands_log,
        cam_t_arr,
        cam_ee_arr,
        cam_err,
    )
    result = metrics(run, cfg, sc, time.perf_counter() - wall0)
    result["estop"] = estop
    result["limit_checker"] = limit_trip
    # the controller's status each period (what the console shows), as fractions of the run
    prm = pipe.avoidance.params
    codes = status_codes(out_log, prm.rho_m, prm.v_max_m_per_s)
    if estop is not None:
        codes[int(np.searchsorted(t, estop["t_s"])) :] = STATUS_CODE["estop"]
    result["status"] = status_summary(codes)
    result["rig_refused"] = rig_refusal
    return run, result


def metrics(run: RunLog, cfg: RigConfig, sc: Scenario, wall_s: float) -> dict:
    act = cfg.actuators
    rng = np.array(act.ranges)
    margin = rng - np.max(np.abs(run.q_a_meas), axis=0)
    dt = run.t[1] - run.t[0]
    tail = run.ee_true[-int(round(sc.rest_s / dt)) :, :2]
    true_err = np.linalg.norm(run.ee_true[:, :2] - run.y_d[:, :2], axis=1)
    radius = cfg.control_points.collision_radius_m
    finite = np.isfinite(run.d_true)
    return {
        "scenario": sc.name,
        "max_tracking_error_m": float(np.max(run.cam_err)) if run.cam_err.size else 0.0,
        "rms_tracking_error_m": float(np.sqrt(np.mean(run.cam_err**2))) if run.cam_err.size else 0.0,
        "max_tracking_error_true_m": float(np.max(true_err)),
        "min_critical_distance_m": float(np.min(run.d_crit)) if np.any(np.isfinite(run.d_crit)) else None,
        "min_true_clearance_m": float(np.min(run.d_true[finite])) if np.any(finite) else None,
        "min_limit_margin": {"a_m": float(margin[0]), "b_m": float(margin[1]), "gamma_rad": float(margin[2])},
        "min_braking_factor": float(np.min(run.b_pi)),
        "residual_oscillation_m": float(np.max(np.ptp(tail, axis=0))),
        "collisions": int(np.sum(run.d_true[finite] < radius)),
        "sim_time_s": float(run.t[-1]),
        "wall_time_s": float(wall_s),
        **claim_metrics(run, sc, cfg),
    }


def progress_bar(label: str) -> Callable[[float], None]:
    """A one-line progress bar on stderr."""

    def show(fraction: float) -> None:
        bar = "#" * int(30 * fraction)
        end = "\n" if fraction >= 1.0 else ""
        print(f"\r  {label:<22} [{bar:<30}] {100 * fraction:5.1f} %", end=end, file=sys.stderr, flush=True)

    return show
