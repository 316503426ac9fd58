"""Adapted pivot obstacle avoidance (paper Sec. 3.2, eqs. 2-14) over control points on link 3.

For a control point p and hands o_i (points with a radius r_i; clearance d = |p - o| - r):

    d(p, o)  = (p - o) / |p - o|                                                     (3)
    v(d)     = v_max / (1 + exp((d 2 / rho - 1) sigma))                              (4)
    d_all    = sum_i v(d_i) d(p, o_i) / |sum_i ...|                                  (5)
    v_r,all  = v(d_min) d_all                                                        (6)
    v_piv    = v_r,all (1 - s) + v_n,all s,  s = p_f / (1 + exp((d_min 2 / mu - 1) c))  (7)

with v_n,all = v_r,all rotated by a fixed +-pi/2. Each point's velocity is mapped to the EE with
the rigid 3x3 Jacobians, v_ef,p = J_ef J_m,p^-1 [v_piv,p; 0] (11) (the appended 0: no change of
the EE rotation), summed (12), normalised (13) and given the magnitude of the critical pair
v(d_crit) with d_crit low-passed at 12 Hz (14). Control points sit on the *inverse model's*
deformed link 3 (flexible) or the rigid one (rigid); the Jacobians are always rigid.

Degenerate geometry goes smoothly to zero, never NaN: the unit vectors of (3), (5) and (13) are
computed as s / sqrt(|s|^2 + eps^2), with eps_d = 1 mm for (3) (a hand exactly on a point
repels that point not at all) and eps_v = 1e-3 v_max for (5) and (13) (opposite repulsions that
cancel, or no hand in range, give ~0 instead of an arbitrary direction).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from controller.control import _avoid as KA
from controller.control.filters import LowPass2
from rigsim.config import ASSETS_DIR, RigConfig, read_named_toml
from rigsim.errors import ConfigError
from rigsim.model import RobotModel, new_workspace
from rigsim.numerics.flat import FlatBuffer

PRESETS_DIR = ASSETS_DIR / "presets"
EPS_D_M = 1e-3
EPS_V_FRACTION = 1e-3


@dataclass(frozen=True)
class AvoidanceParams:
    """Parameters of the adapted pivot algorithm (Tables 2-4); SI units."""

    rho_m: float
    sigma: float
    v_max_m_per_s: float
    mu_m: float
    c: float
    pivot_factors: tuple[float, ...]
    normal_rotation: int  # +1: +pi/2, -1: -pi/2

    def __post_init__(self) -> None:
        def pos(name: str, v: float, hi: float) -> None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not 0 < v <= hi:
                raise ConfigError(f"avoidance.{name}", f"must be a number in (0, {hi:g}], got {v!r}")

        pos("rho_m", self.rho_m, 2.0)
        pos("sigma", self.sigma, 100.0)
        pos("v_max_m_per_s", self.v_max_m_per_s, 2.0)
        pos("mu_m", self.mu_m, 2.0)
        pos("c", self.c, 100.0)
        if not self.pivot_factors:
            raise ConfigError("avoidance.pivot_factors", "needs one factor per control point, got none")
        for i, p in enumerate(self.pivot_factors):
            if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
                raise ConfigError(f"avoidance.pivot_factors[{i}]", f"must be in [0, 1], got {p!r}")
        if self.normal_rotation not in (-1, 1):
            raise ConfigError("avoidance.normal_rotation", f"must be +1 or -1, got {self.normal_rotation!r}")

    @staticmethod
    def from_table(table: dict, source: str = "") -> AvoidanceParams:
        known = {"rho_m", "sigma", "v_max_m_per_s", "mu_m", "c", "pivot_factors", "normal_rotation"}
        for key in table:
            if key not in known:
                raise ConfigError(f"avoidance.{key}", f"unknown key (known: {', '.join(sorted(known))})", source)
        missing = sorted(known - set(table))
        if missing:
            raise ConfigError(f"avoidance.{missing[0]}", "missing", source)
        pf = table["pivot_factors"]
        if not isinstance(pf, list):
            raise ConfigError("avoidance.pivot_factors", f"expected a list, got {pf!r}", source)
        return AvoidanceParams(
            table["rho_m"],
            table["sigma"],
            table["v_max_m_per_s"],
            table["mu_m"],
            table["c"],
            tuple(pf),
            table["normal_rotation"],
        )


def load_preset(name_or_path: str | Path) -> AvoidanceParams:
    """A preset by name (``table2``, ``table3``, ``table4``) or a TOML path."""
    data, p = read_named_toml(name_or_path, PRESETS_DIR, "preset")
    if "avoidance" not in data:
        raise ConfigError("avoidance", "missing table [avoidance]", p)
    return AvoidanceParams.from_table(data["avoidance"], p)


class AvoidanceOutput(NamedTuple):  # immutable, and ~1 us cheaper to build than a frozen dataclass
    v_piv: np.ndarray  # (3,) EE velocity [m/s, m/s, rad/s] before the return high-pass
    critical_distance_m: float  # raw min clearance (inf without hands)
    critical_distance_filtered_m: float
    pair: tuple[int, int]  # (control point index, hand index) of the critical pair, -1 without hands
    control_points: np.ndarray  # (n_cp, 2) positions [m]


class Avoidance:
    """The per-period avoidance computation for a model variant (controller's 1+1 modes)."""

    def __init__(
        self,
        cfg: RigConfig,
        params: AvoidanceParams,
        model: RobotModel,
        *,
        cutoff_hz: float = 12.0,
        max_hands: int = 32,
    ) -> None:
        xs = cfg.control_points.link3_positions_m
        if len(params.pivot_factors) != len(xs):
            raise ConfigError(
                "avoidance.pivot_factors", f"{len(params.pivot_factors)} factors for {len(xs)} control points"
            )
        self.cfg = cfg
        self.model = model
        self.period_s = cfg.servo_period_s
        n = model.n
        self._p = model.flat_params
        self._w = new_workspace(n, model.n2, model.n3)
        self._a = FlatBuffer(KA.avoid_shapes(n, model.n3, len(xs)))
        k0 = 0
        for i, x in enumerate(xs):
            k0, coef, _ = model.point_coefficients(3, x)
            self._a["cp_coef"][i] = coef
        self._k0 = k0
        _, _, self._ee_grad = model.point_coefficients(3, cfg.geometry.link3_length_m)
        self._lp = LowPass2(cutoff_hz, self.period_s, channels=1)
        self._obs = np.zeros((max_hands, 3))
        a, p, w = self._a, self._p, self._w
        self._out, self._cp = a["out"], a["cp_pos"]
        # the trailing arguments of controller.control._avoid.avoidance_step (after n_obs), fixed buffers
        self.kernel_args = (self._k0, self._ee_grad, self._lp.Ad, self._lp.Bd, p.buf, p.layout, w.buf, w.layout,
                            a.buf, a.layout)
        self.set_params(params)

    @property
    def params(self) -> AvoidanceParams:
        return self._params

    def set_params(self, params: AvoidanceParams) -> None:
        if len(params.pivot_factors) != self._a["pivot"].size:
            raise ConfigError(
                "avoidance.pivot_factors",
                f"{len(params.pivot_factors)} factors for {self._a['pivot'].size} control points",
            )
        self._params = params
        self._a.set("pivot", np.asarray(params.pivot_factors, dtype=float))
        self._a.set(
            "prm",
            [
                params.rho_m,
                params.sigma,
                params.v_max_m_per_s,
                params.mu_m,
                params.c,
                float(params.normal_rotation),
                EPS_V_FRACTION * params.v_max_m_per_s,
                EPS_D_M,
                float(self.cfg.geometry.o2_side),
            ],
        )

    def set_cutoff(self, cutoff_hz: float) -> None:
        """New cut-off of the critical-distance low-pass, in place (the arrays the kernels are
        bound to); its state is kept (no jump)."""
        self._lp.retune(cutoff_hz)

    def reset(self) -> None:
        self._a.set("lp", 0.0)  # the filter starts at the first distance it sees

    @property
    def max_hands(self) -> int:
        return self._obs.shape[0]

    def step(self, q_ctrl: np.ndarray, q_a: np.ndarray, hands: np.ndarray) -> AvoidanceOutput:
        """One period. ``hands`` (m, 3): x, y [m] and radius [m] of each hand (m may be 0)."""
        if not (isinstance(hands, np.ndarray) and hands.ndim == 2 and hands.dtype == np.float64):
            hands = np.asarray(hands, dtype=float).reshape(-1, 3)
        m = hands.shape[0]
        if m > self._obs.shape[0]:
            raise ConfigError("hands", f"at most {self._obs.shape[0]} hands, got {m}")
        if not hands.flags.c_contiguous:
            self._obs[:m] = hands
            hands = self._obs
        ok = KA.avoidance_step(
            np.ascontiguousarray(q_ctrl, dtype=float),
            np.ascontiguousarray(q_a, dtype=float),
            hands,
            m,
            *self.kernel_args,
        )
        if not ok:
            raise ConfigError("q_a", f"no rigid pose closes the loop at actuator positions {q_a!r}")
        out = self._out
        d_raw, d_filt, cp, obs = out[KA.OUT_DRAW : KA.OUT_OBS + 1].tolist()
        return AvoidanceOutput(out[KA.OUT_V : KA.OUT_V + 3].copy(), d_raw, d_filt, (int(cp), int(obs)), self._cp.copy())
