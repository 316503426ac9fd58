"""Scripted hand motions for the console: the ``[[hands]]`` of a paper scenario file, played
live on the bus (the same waypoints the lockstep runner uses: linear in between, held before
the first and after the last; ``assets/scenarios/*.toml``)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCENARIOS = Path(__file__).resolve().parents[1] / "assets" / "scenarios"


@dataclass(frozen=True)
class ScriptedHand:
    hand_id: int
    radius_m: float
    waypoints: np.ndarray  # (k, 3): t [s], x [m], y [m]

    def position(self, t: float) -> tuple[float, float]:
        w = self.waypoints
        return float(np.interp(t, w[:, 0], w[:, 1])), float(np.interp(t, w[:, 0], w[:, 2]))


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIOS.glob("*.toml"))


def load_hand_script(name: str) -> tuple[list[ScriptedHand], float]:
    """The hands of scenario ``name`` and the time [s] their motion ends. Raises ValueError
    with the reason for a file that has no usable hands."""
    path = SCENARIOS / f"{name}.toml"
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from exc
    hands = []
    for i, h in enumerate(data.get("hands", [])):
        w = np.asarray(h.get("waypoints", []), dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) == 0 or not np.all(np.isfinite(w)) or np.any(np.diff(w[:, 0]) < 0):
            raise ValueError(f"{path}: hands[{i}].waypoints must be rows [t, x, y] with t not decreasing")
        hands.append(ScriptedHand(int(h.get("id", i + 1)), float(h.get("radius_m", 0.0)), w))
    if not hands:
        raise ValueError(f"{path}: the scenario has no hands")
    return hands, max(float(h.waypoints[-1, 0]) for h in hands)
