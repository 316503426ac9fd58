"""Issue 26's figures ("Never stuck"), in lockstep: ``flexteleop bench --only stuck_probe`` and
``flexteleop bench --only operator_sessions`` (add ``--json --out FILE`` for the JSON).

Every figure in both feasibility modes (``scale``, ``closest``: keys ``..._<mode>_...``).

``stuck_probe`` (:mod:`controller.offline.stuck`): the six-direction probe with a static hand at
11 and 15 cm from link 3's middle control point, on both sides, both inversions, and per
inversion the same probe without a hand; per run the fraction of each commanded path the true
EE moved along it, and whether item 5's goal holds (>= 4 of 6 directions at >= 30 %, away from
the hand >= 50 %). Quick: 11 cm only. About 1 s a run.

``operator_sessions`` (:mod:`controller.offline.operator_sessions`): 50 random sessions x 30 s of
seed 0 (quick: the first 6), flexible and rigid, each with avoidance and, with hands, once more
without it; per inversion e-stops, limit-checker trips, refused setpoints, collision periods
with and without avoidance and their ratio, stuck time, the collision classes (faster, pinned,
other). About 10 minutes on this machine (2-4 s a session, inversion and mode).
"""

from __future__ import annotations

from typing import Any

from controller.offline.operator_sessions import aggregate, generate_sessions, run_session
from controller.offline.stuck import DISTANCES_M, SIDES, probe_table
from rigsim.config import load_rig_config

SESSIONS, SESSIONS_QUICK, SEED = 50, 6, 0


MODES = ("scale", "closest")  # the feasibility stage's step 1: every figure for both


def bench_stuck_probe(quick: bool = False) -> dict[str, Any]:
    """The probe table (module doc), in each feasibility mode (keys ``stuck_probe_<mode>_*``)."""
    cfg = load_rig_config()
    out: dict[str, Any] = {}
    for mode in MODES:
        results = probe_table(cfg, SIDES, DISTANCES_M[:1] if quick else DISTANCES_M, feasibility_mode=mode)
        with_hand = [r for r in results if r.side is not None]
        out.update({
            f"stuck_probe_{mode}_runs": len(with_hand),
            f"stuck_probe_{mode}_passing": sum(r.passes() for r in with_hand),
            f"stuck_probe_{mode}_estops": sum(r.estop is not None for r in results),
            f"stuck_probe_{mode}_table": [r.as_dict() for r in results],
        })  # fmt: skip
    return out


def bench_operator_sessions(quick: bool = False, count: int | None = None, seed: int = SEED) -> dict[str, Any]:
    """``count`` sessions of ``seed`` (module doc) with both inversions."""
    cfg = load_rig_config()
    count = count if count is not None else (SESSIONS_QUICK if quick else SESSIONS)
    sessions = generate_sessions(cfg, seed, count)
    out: dict[str, Any] = {"operator_sessions_count": count, "operator_sessions_seed": seed}
    for mode in MODES:
        for inv in ("flexible", "rigid"):
            results = [run_session(s, cfg, inv, feasibility_mode=mode) for s in sessions]
            agg = aggregate(results)
            ratio = agg["collision_ratio_no_avoidance_to_avoidance"]
            key = f"operator_sessions_{mode}_{inv}"
            out.update(
                {
                    f"{key}_estops": agg["estops"],
                    f"{key}_limit_trips": agg["limit_trips"],
                    f"{key}_refused": agg["refused_setpoints"],
                    f"{key}_collision_periods": agg["collision_periods"],
                    f"{key}_collision_periods_no_avoidance": agg["collision_periods_no_avoidance"],
                    f"{key}_collision_ratio": ratio if ratio is not None else float("inf"),
                    f"{key}_stuck_s": agg["stuck_s"],
                    key: agg,
                    f"{key}_runs": results,
                }
            )
    return out


BENCHMARKS = {"stuck_probe": bench_stuck_probe, "operator_sessions": bench_operator_sessions}
