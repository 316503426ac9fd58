"""Live parameters of the controller: names, validation, and how a change is applied.

A ``set`` is validated field by field in the queryable's thread (types, ranges, cross-field
rules: redefinition weights must be minimum phase at the current pose unless forced; the
inversion mode and the weights change only at rest) and, if every field is valid, queued; the
1 kHz loop applies the queue between two steps. A refused set changes nothing and names the
reason per field.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from typing import Any

from controller.avoidance import AvoidanceParams
from controller.pipeline import Pipeline
from controller.weights import RedefinitionWeights
from rigsim.errors import ConfigError

AVOIDANCE_FIELDS = ("rho_m", "sigma", "v_max_m_per_s", "mu_m", "c", "pivot_factors", "normal_rotation")


class ParamStore:
    def __init__(self, pipeline: Pipeline, at_rest: Callable[[], bool]) -> None:
        self.pipeline = pipeline
        self.at_rest = at_rest
        self.pending: list[Callable[[], None]] = []
        self.lock = threading.Lock()

    def snapshot(self) -> dict[str, Any]:
        p = self.pipeline
        a = p.avoidance.params
        out: dict[str, Any] = {f"avoidance.{f}": getattr(a, f) for f in AVOIDANCE_FIELDS}
        out["avoidance.pivot_factors"] = [float(v) for v in a.pivot_factors]
        out.update(
            {
                "avoidance.enabled": p.avoidance_on,
                "braking.enabled": p.braking_on,
                "inversion.mode": p.inversion.mode,
                "redefinition.weights": [float(v) for v in p.weights.as_array()],
            }
        )
        return out

    def request_set(self, values: dict[str, Any], force: bool) -> dict[str, str]:
        """Validate ``values``; on success queue their application. Returns per-field errors."""
        errors: dict[str, str] = {}
        actions: list[Callable[[], None]] = []
        p = self.pipeline
        av = {
            k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("avoidance.") and k != "avoidance.enabled"
        }
        if av:
            unknown = [k for k in av if k not in AVOIDANCE_FIELDS]
            for k in unknown:
                errors[f"avoidance.{k}"] = f"unknown parameter (known: {', '.join(AVOIDANCE_FIELDS)})"
            if not unknown:
                current = dataclasses.asdict(p.avoidance.params)
                merged = {**current, **{k: (tuple(v) if k == "pivot_factors" else v) for k, v in av.items()}}
                try:
                    params = AvoidanceParams(**merged)
                    if len(params.pivot_factors) != len(p.avoidance.params.pivot_factors):
                        raise ConfigError("avoidance.pivot_factors", "one factor per control point")
                    actions.append(lambda params=params: p.avoidance.set_params(params))
                except ConfigError as exc:
                    errors[exc.key] = exc.reason
        for name, attr in (("avoidance.enabled", "avoidance_on"), ("braking.enabled", "braking_on")):
            if name in values:
                v = values[name]
                if not isinstance(v, bool):
                    errors[name] = f"expected true or false, got {v!r}"
                else:
                    actions.append(lambda attr=attr, v=v: setattr(p, attr, v))
        if "inversion.mode" in values:
            mode = values["inversion.mode"]
            if mode not in ("flexible", "rigid"):
                errors["inversion.mode"] = f"must be 'flexible' or 'rigid', got {mode!r}"
            elif not self.at_rest():
                errors["inversion.mode"] = "the inversion switches only at rest"
            elif mode != p.inversion.mode:
                actions.append(lambda mode=mode: p.set_inversion(mode))
        if "redefinition.weights" in values:
            errors.update(self._weights(values["redefinition.weights"], force, actions))
        for name in values:
            known = name in self.snapshot() or name.startswith("avoidance.")
            if not known:
                errors[name] = "unknown parameter"
        if errors:
            return errors
        with self.lock:
            self.pending.extend(actions)
        return {}

    def _weights(self, value: Any, force: bool, actions: list[Callable[[], None]]) -> dict[str, str]:
        from controller.inversion import FlexibleInversion
        from controller.zero_dynamics import exact_zero_dynamics

        name = "redefinition.weights"
        try:
            w = RedefinitionWeights.from_sequence(value)
        except (ConfigError, TypeError) as exc:
            return {name: str(exc)}
        if not self.at_rest():
            return {name: "the weights change only at rest"}
        p = self.pipeline
        q_a = p.inversion.q[[0, 1, 4]]
        probe = FlexibleInversion(p.cfg, w)
        zd = exact_zero_dynamics(probe, tuple(float(v) for v in q_a))
        if not zd.minimum_phase and not force:
            return {
                name: f"not minimum phase at the current pose (max real part {zd.max_real_part:+.3f} 1/s); "
                "set force to apply anyway"
            }

        def apply() -> None:
            p.weights = w
            if p.inversion.mode == "flexible":
                p.inversion.set_weights(w)  # type: ignore[attr-defined]

        actions.append(apply)
        return {}

    def apply_pending(self) -> None:
        with self.lock:
            todo, self.pending = self.pending, []
        for action in todo:
            action()
