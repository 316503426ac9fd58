"""Live parameters of the controller: names, validation, and how a change is applied.

A ``set`` is validated field by field in the queryable's thread (types, ranges, cross-field
rules: redefinition weights must be minimum phase at the current pose unless forced; the
inversion mode and the weights change only at rest) and, if every field is valid, queued; the
1 kHz loop applies the queue between two steps. A refused set changes nothing and names the
reason per field. A ``check`` validates the same way and applies nothing; for weights it also
returns the zero dynamics, so a console can show the verdict before the operator applies them.

:func:`specs` describes every parameter (group, label, unit, range, step): the one place a
console learns what it may offer.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from collections.abc import Callable
from typing import Any, Literal

from controller.control.avoidance import AvoidanceParams
from controller.control.pipeline import Pipeline
from controller.control.weights import WEIGHT_MAX, RedefinitionWeights
from controller.wire import protocol as P
from rigsim.errors import ConfigError

AVOIDANCE_FIELDS = ("rho_m", "sigma", "v_max_m_per_s", "mu_m", "c", "pivot_factors", "normal_rotation")
FILTER_FIELDS = ("gamepad_cutoff_hz", "desired_cutoff_hz", "distance_cutoff_hz", "return_a_f_per_s")
ACTUATORS = ("a", "b", "gamma")


def _num(
    group: str, label: str, unit: str, lo: float, hi: float, step: float, kind: Literal["float", "floats"] = "float"
) -> P.ParamSpec:
    return P.ParamSpec(group=group, label=label, unit=unit, kind=kind, minimum=lo, maximum=hi, step=step)


def specs(pipeline: Pipeline) -> dict[str, P.ParamSpec]:
    """Every live parameter: group (paper section), label, unit, range and step for a console.
    The ranges are the ones :meth:`ParamStore.request_set` enforces."""
    act = pipeline.cfg.actuators
    ranges = {"a": act.a.range_m, "b": act.b.range_m, "gamma": act.gamma.range_rad}
    f_max = min(100.0, 0.45 / pipeline.dt)  # below Nyquist with margin
    out = {
        "avoidance.enabled": P.ParamSpec(group="avoidance", label="avoidance on", kind="bool"),
        "avoidance.rho_m": _num("avoidance", "zone radius rho", "m", 0.05, 1.0, 0.01),
        "avoidance.sigma": _num("avoidance", "steepness sigma", "", 0.5, 20.0, 0.1),
        "avoidance.v_max_m_per_s": _num("avoidance", "v_max", "m/s", 0.01, 2.0, 0.01),
        "avoidance.mu_m": _num("avoidance", "pivot distance mu", "m", 0.01, 1.0, 0.01),
        "avoidance.c": _num("avoidance", "pivot steepness c", "", 0.5, 20.0, 0.1),
        "avoidance.pivot_factors": _num("avoidance", "pivot factors p (EE first)", "", 0.0, 1.0, 0.05, "floats"),
        "avoidance.normal_rotation": P.ParamSpec(
            group="avoidance", label="normal direction", kind="choice", choices=["1", "-1"]
        ),
        "braking.enabled": P.ParamSpec(group="braking", label="braking on", kind="bool"),
        "feasibility.enabled": P.ParamSpec(group="feasibility", label="feasibility stage on", kind="bool"),
        "feasibility.mode": P.ParamSpec(
            group="feasibility",
            label="shaping (one factor / closest feasible)",
            kind="choice",
            choices=["scale", "closest"],
        ),
        "filters.gamepad_cutoff_hz": _num("filters", "operator low-pass", "Hz", 0.1, 10.0, 0.1),
        "filters.desired_cutoff_hz": _num("filters", "y_d low-pass", "Hz", 1.0, f_max, 1.0),
        "filters.distance_cutoff_hz": _num("filters", "distance low-pass", "Hz", 0.5, f_max, 0.5),
        "filters.return_a_f_per_s": _num("filters", "return filter a_f", "1/s", -20.0, -0.05, 0.05),
        "redefinition.weights": _num("redefinition", "w_p2 w_r2 w_p3 w_r3", "", 0.0, WEIGHT_MAX, 0.05, "floats"),
        "inversion.mode": P.ParamSpec(
            group="inversion", label="inversion", kind="choice", choices=["flexible", "rigid"]
        ),
    }
    for name in ACTUATORS:
        unit = "rad" if name == "gamma" else "m"
        step = 0.01 if name == "gamma" else 0.005
        out[f"braking.{name}.h"] = _num(
            "braking", f"{name}: onset h", unit, 0.01 * ranges[name], 0.99 * ranges[name], step
        )
        out[f"braking.{name}.r"] = _num("braking", f"{name}: steepness r", f"1/{unit}", 1.0, 1000.0, 1.0)
    return out


class ParamStore:
    def __init__(self, pipeline: Pipeline, at_rest: Callable[[], bool]) -> None:
        self.pipeline = pipeline
        self.at_rest = at_rest
        self.pending: list[Callable[[], None]] = []
        self.lock = threading.Lock()
        self._queued = self._done = 0  # sets queued / applied by the loop (generations)
        self._applied = threading.Condition()
        self._request_lock = threading.Lock()  # queries may arrive on several Zenoh threads
        self.last_zero_dynamics: P.ZeroDynamicsInfo | None = None

    def request(
        self, values: dict[str, Any], force: bool = False, *, check: bool = False
    ) -> tuple[dict[str, str], P.ZeroDynamicsInfo | None]:
        """:meth:`request_set` and the zero dynamics of the weights it saw (None without)."""
        with self._request_lock:
            errors = self.request_set(values, force, check=check)
            return errors, self.last_zero_dynamics

    def snapshot(self) -> dict[str, Any]:
        p = self.pipeline
        a = p.avoidance.params
        out: dict[str, Any] = {f"avoidance.{f}": getattr(a, f) for f in AVOIDANCE_FIELDS}
        out["avoidance.pivot_factors"] = [float(v) for v in a.pivot_factors]
        out.update(
            {
                "avoidance.enabled": p.avoidance_on,
                "braking.enabled": p.braking_on,
                "feasibility.enabled": p.feasibility_on,
                "feasibility.mode": p.feasibility_mode,
                "inversion.mode": p.inversion.mode,
                "redefinition.weights": [float(v) for v in p.weights.as_array()],
            }
        )
        out.update({f"filters.{f}": float(getattr(p.filters, f)) for f in FILTER_FIELDS})
        h, r = p.braking_hr
        for i, name in enumerate(ACTUATORS):
            out[f"braking.{name}.h"] = float(h[i])
            out[f"braking.{name}.r"] = float(r[i])
        return out

    def specs(self) -> dict[str, P.ParamSpec]:
        return specs(self.pipeline)

    def request_set(self, values: dict[str, Any], force: bool, *, check: bool = False) -> dict[str, str]:
        """Validate ``values``; on success (and unless ``check``) queue their application.
        Returns per-field errors; after a weights request :attr:`last_zero_dynamics` holds their
        zero dynamics."""
        errors: dict[str, str] = {}
        self.last_zero_dynamics = None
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
                    actions.append(lambda: p.avoidance.set_params(params))  # p.avoidance when applied
                except ConfigError as exc:
                    errors[exc.key] = exc.reason
        switches = (("avoidance.enabled", "avoidance_on"), ("braking.enabled", "braking_on"),
                    ("feasibility.enabled", "feasibility_on"))  # fmt: skip
        for name, attr in switches:
            if name in values:
                v = values[name]
                if not isinstance(v, bool):
                    errors[name] = f"expected true or false, got {v!r}"
                else:
                    actions.append(functools.partial(setattr, p, attr, v))
        if "feasibility.mode" in values:
            mode = values["feasibility.mode"]
            if mode not in ("scale", "closest"):
                errors["feasibility.mode"] = f"must be 'scale' or 'closest', got {mode!r}"
            else:  # live: the stage reads it each period, the rate step keeps the switch smooth
                actions.append(functools.partial(setattr, p, "feasibility_mode", mode))
        if "inversion.mode" in values:
            mode = values["inversion.mode"]
            if mode not in ("flexible", "rigid"):
                errors["inversion.mode"] = f"must be 'flexible' or 'rigid', got {mode!r}"
            elif not self.at_rest():
                errors["inversion.mode"] = "the inversion switches only at rest"
            elif mode != p.inversion.mode:
                actions.append(functools.partial(p.set_inversion, mode))
        if "redefinition.weights" in values:
            errors.update(self._weights(values["redefinition.weights"], force, actions))
        errors.update(self._filters(values, actions))
        errors.update(self._braking(values, actions))
        spec = self.specs()
        for name, v in values.items():
            if name in spec and name not in errors and spec[name].kind == "float":
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    errors[name] = f"expected a number, got {v!r}"
                elif not spec[name].minimum <= v <= spec[name].maximum:
                    lo, hi, unit = spec[name].minimum, spec[name].maximum, spec[name].unit
                    errors[name] = f"{v!r} outside [{lo:g}, {hi:g}] {unit}".rstrip()
        for name in values:
            known = name in self.snapshot() or name.startswith("avoidance.")
            if not known:
                errors[name] = "unknown parameter"
        if errors or check:
            return errors
        with self.lock:
            self.pending.extend(actions)
            self._queued += 1
        return {}

    def wait_applied(self, timeout_s: float) -> bool:
        """Block until the loop has applied every set queued so far (True), or ``timeout_s``
        passed (False); a reply's values are then the ones in force."""
        with self._applied:
            target = self._queued
            return self._applied.wait_for(lambda: self._done >= target, timeout_s)

    def _filters(self, values: dict[str, Any], actions: list[Callable[[], None]]) -> dict[str, str]:
        p = self.pipeline
        fv = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("filters.")}
        if not fv:
            return {}
        unknown = [k for k in fv if k not in FILTER_FIELDS]
        if unknown:
            return {f"filters.{k}": f"unknown parameter (known: {', '.join(FILTER_FIELDS)})" for k in unknown}
        for k, v in fv.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return {f"filters.{k}": f"expected a number, got {v!r}"}
        new = dataclasses.replace(p.filters, **{k: float(v) for k, v in fv.items()})
        if new.return_a_f_per_s >= 0:
            return {"filters.return_a_f_per_s": "must be negative (a stable filter)"}
        actions.append(functools.partial(p.set_filters, new))
        return {}

    def _braking(self, values: dict[str, Any], actions: list[Callable[[], None]]) -> dict[str, str]:
        p = self.pipeline
        keys = [k for k in values if k.startswith("braking.") and k != "braking.enabled"]
        if not keys:
            return {}
        h, r = p.braking_hr
        errors = {}
        for k in keys:
            parts = k.split(".")
            if len(parts) != 3 or parts[1] not in ACTUATORS or parts[2] not in ("h", "r"):
                errors[k] = "unknown parameter (braking.<a|b|gamma>.<h|r>)"
                continue
            v = values[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                errors[k] = f"expected a number, got {v!r}"
                continue
            (h if parts[2] == "h" else r)[ACTUATORS.index(parts[1])] = float(v)
        if not errors:
            actions.append(functools.partial(p.set_braking, h, r))
        return errors

    def _weights(self, value: Any, force: bool, actions: list[Callable[[], None]]) -> dict[str, str]:
        from controller.control.inversion import FlexibleInversion
        from controller.control.shaper import modes_of, shaper_row
        from controller.control.zero_dynamics import exact_zero_dynamics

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
        zd = exact_zero_dynamics(probe, (float(q_a[0]), float(q_a[1]), float(q_a[2])))
        try:  # the input shaper follows the weights' zero dynamics (controller.control.shaper)
            shaper_row(modes_of(zd.eigenvalues), p.dt)
        except ValueError as exc:
            return {name: f"the input shaper cannot follow these weights: {exc}"}
        self.last_zero_dynamics = P.ZeroDynamicsInfo(
            weights=(float(w.wp2), float(w.wr2), float(w.wp3), float(w.wr3)),
            eigenvalues=[(float(z.real), float(z.imag)) for z in zd.eigenvalues[:64]],
            minimum_phase=zd.minimum_phase,
            max_real_part=zd.max_real_part,
        )
        if not zd.minimum_phase and not force:
            return {
                name: f"not minimum phase at the current pose (max real part {zd.max_real_part:+.3f} 1/s); "
                "set force to apply anyway"
            }

        def apply() -> None:
            p.set_weights(w)

        actions.append(apply)
        return {}

    def apply_pending(self) -> None:
        with self.lock:
            todo, self.pending = self.pending, []
            done = self._queued
        for action in todo:
            action()
        if todo:
            with self._applied:
                self._done = done
                self._applied.notify_all()
