"""Scripted hand motions for the console: the ``[[hands]]`` of a paper scenario file
(``assets/scenarios/*.toml``), played live on the bus along the same path the lockstep runner
gives them (:mod:`controller.wire.hand_path`, the one definition)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from controller.wire.hand_path import HAND_PROFILES, Hand

SCENARIOS = Path(__file__).resolve().parents[1] / "assets" / "scenarios"


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIOS.glob("*.toml"))


def load_hand_script(name: str) -> tuple[list[Hand], float]:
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
        profile = h.get("profile", "linear")
        if profile not in HAND_PROFILES:
            raise ValueError(f"{path}: hands[{i}].profile must be one of {HAND_PROFILES}, got {profile!r}")
        hands.append(Hand(int(h.get("id", i + 1)), float(h.get("radius_m", 0.0)), w, profile))
    if not hands:
        raise ValueError(f"{path}: the scenario has no hands")
    return hands, max(float(h.waypoints[-1, 0]) for h in hands)
