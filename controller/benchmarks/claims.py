"""The paper's scenarios on both plants (``flexteleop bench --only claims_exact``).

Each scenario of ``tests/controller/offline/test_scenario_claims.py``, flexible and rigid
inversion, on the default plant (RigSim, the compiled lockstep) and on the exact-beam plant
(:mod:`rigsim.exact_plant`, period by period: :mod:`controller.offline.per_period`, ~0.07 of real
time, so the whole set takes about 35 minutes on this machine). Per run: valid (no e-stop, no
refused setpoint, no limit-checker trip), the camera's max tracking error, collisions, and the
scenario's claim figures (as the claims test reads them). ``quick``: limit-braking's first
second only (a smoke test).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import time
from typing import Any

SCENARIOS = ("limit-braking", "static-obstacles", "hand-along-link3", "ellipse-hand", "blocking-hand",
             "pivot-vs-repulsive", "limit-and-obstacle")  # fmt: skip
CLAIM_KEYS = ("min_critical_distance_m", "min_true_clearance_m", "round_deviation_m", "max_ee_displacement_m",
              "ee_motion_normal_to_along_ratio", "final_ee_speed_m_per_s", "min_limit_margin",
              "min_braking_factor")  # fmt: skip


def _summary(m: dict) -> dict[str, Any]:
    return {
        "valid": m["estop"] is None and m["rig_refused"] is None and m["limit_checker"] is None,
        "estop": m["estop"],
        "max_tracking_error_m": m["max_tracking_error_m"],
        "collisions": m["collisions"],
        "status": m["status"],
        "wall_time_s": m["wall_time_s"],
        **{k: m[k] for k in CLAIM_KEYS},
    }


def bench_claims_exact(quick: bool = False) -> dict[str, Any]:
    """``claims_<scenario>_<inversion>_<plant>`` for every scenario (module doc)."""
    if importlib.util.find_spec("exudyn") is None:
        return {"claims_exact_note": "not measured: needs the 'exact' extra (Exudyn)"}
    from controller.offline.lockstep import run_scenario
    from controller.offline.scenario import load_scenario
    from rigsim.config import load_rig_config

    cfg = load_rig_config()
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name in SCENARIOS[:1] if quick else SCENARIOS:
        sc = load_scenario(name)
        if quick:
            sc = dataclasses.replace(sc, duration_s=1.0, rest_s=0.5)
        variants: list[tuple[str, str | None]] = [("flexible", None), ("rigid", None)]
        if name == "pivot-vs-repulsive":
            variants.append(("flexible", "table4-repulsive"))
        for inversion, preset in variants:
            for plant in ("default", "exact"):
                _, m = run_scenario(sc, cfg, inversion=inversion, preset=preset, plant=plant)
                tag = f"{name}{'-repulsive' if preset else ''}_{inversion}_{plant}"
                out[f"claims_{tag}"] = _summary(m)
    out["claims_exact_wall_s"] = time.perf_counter() - t0
    return out


BENCHMARKS = {"claims_exact": bench_claims_exact}
