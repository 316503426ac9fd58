"""Issue 26's figures ("Never stuck"), in lockstep: ``flexteleop bench --only stuck_probe`` and
``flexteleop bench --only operator_sessions`` (add ``--json --out FILE`` for the JSON).

``stuck_probe`` (:mod:`controller.offline.stuck`): the six-direction probe with a static hand at
11 and 15 cm from link 3's middle control point, on both sides, both inversions, and per
inversion the same probe without a hand; per run the fraction of each commanded path the true
EE moved along it, and whether item 5's goal holds (>= 4 of 6 directions at >= 30 %, away from
the hand >= 50 %). Quick: 11 cm only. About 1 s a run.

``operator_sessions`` (:mod:`controller.offline.operator_sessions`): 50 random sessions x 30 s of
seed 0 (quick: the first 6), flexible and rigid, each with avoidance and, with hands, once more
without it; per inversion e-stops, limit-checker trips, refused setpoints, collision periods
with and without avoidance and their ratio, stuck time, the collision classes (faster, pinned,
other). About 5 minutes on this machine (2-4 s a session and inversion).
"""

from __future__ import annotations

from typing import Any

from controller.offline.operator_sessions import aggregate, generate_sessions, run_session
from controller.offline.stuck import DISTANCES_M, SIDES, probe_table
from rigsim.config import load_rig_config

SESSIONS, SESSIONS_QUICK, SEED = 50, 6, 0


def bench_stuck_probe(quick: bool = False) -> dict[str, Any]:
    """The probe table (module doc)."""
    cfg = load_rig_config()
    results = probe_table(cfg, SIDES, DISTANCES_M[:1] if quick else DISTANCES_M)
    with_hand = [r for r in results if r.side is not None]
    return {
        "stuck_probe_runs": len(with_hand),
        "stuck_probe_passing": sum(r.passes() for r in with_hand),
        "stuck_probe_estops": sum(r.estop is not None for r in results),
        "stuck_probe_table": [r.as_dict() for r in results],
    }


def bench_operator_sessions(quick: bool = False, count: int | None = None, seed: int = SEED) -> dict[str, Any]:
    """``count`` sessions of ``seed`` (module doc) with both inversions."""
    cfg = load_rig_config()
    count = count if count is not None else (SESSIONS_QUICK if quick else SESSIONS)
    sessions = generate_sessions(cfg, seed, count)
    out: dict[str, Any] = {"operator_sessions_count": count, "operator_sessions_seed": seed}
    for inv in ("flexible", "rigid"):
        results = [run_session(s, cfg, inv) for s in sessions]
        agg = aggregate(results)
        ratio = agg["collision_ratio_no_avoidance_to_avoidance"]
        out.update(
            {
                f"operator_sessions_{inv}_estops": agg["estops"],
                f"operator_sessions_{inv}_limit_trips": agg["limit_trips"],
                f"operator_sessions_{inv}_refused": agg["refused_setpoints"],
                f"operator_sessions_{inv}_collision_periods": agg["collision_periods"],
                f"operator_sessions_{inv}_collision_periods_no_avoidance": agg["collision_periods_no_avoidance"],
                f"operator_sessions_{inv}_collision_ratio": ratio if ratio is not None else float("inf"),
                f"operator_sessions_{inv}_stuck_s": agg["stuck_s"],
                f"operator_sessions_{inv}": agg,
                f"operator_sessions_{inv}_runs": results,
            }
        )
    return out


BENCHMARKS = {"stuck_probe": bench_stuck_probe, "operator_sessions": bench_operator_sessions}
