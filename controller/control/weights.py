"""Output-redefinition weights (paper eq. 22, Table 1) and where the defaults come from."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rigsim.config import ASSETS_DIR, read_named_toml
from rigsim.errors import ConfigError

DEFAULT_WEIGHTS_TOML = ASSETS_DIR / "redefinition.toml"
WEIGHT_MAX = 2.0  # a weight beyond 2 puts the output farther out than twice the elastic deflection


@dataclass(frozen=True)
class RedefinitionWeights:
    """w_p2, w_r2: link 2 deflection and rotation weights; w_p3, w_r3: link 3 (eq. 22).

    All 1: the true end-effector (non-minimum phase); all 0: the rigid frame point.
    """

    wp2: float
    wr2: float
    wp3: float
    wr3: float

    def __post_init__(self) -> None:
        for name in ("wp2", "wr2", "wp3", "wr3"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not np.isfinite(v)
                or not 0.0 <= v <= WEIGHT_MAX
            ):
                raise ConfigError(name, f"weight must be a finite number in [0, {WEIGHT_MAX:g}], got {v!r}")

    def as_array(self) -> np.ndarray:
        return np.array([self.wp2, self.wr2, self.wp3, self.wr3], dtype=float)

    @staticmethod
    def from_sequence(values: list[float] | tuple[float, ...] | np.ndarray) -> RedefinitionWeights:
        if len(values) != 4:
            raise ConfigError("weights", f"need 4 weights (wp2 wr2 wp3 wr3), got {list(values)!r}")
        return RedefinitionWeights(*(float(v) for v in values))


END_EFFECTOR = RedefinitionWeights(1.0, 1.0, 1.0, 1.0)
TABLE_1 = RedefinitionWeights(0.8, 1.07, 0.8, 0.5)  # the paper's rig; not minimum phase on ours


def load_default_weights(path: str | Path | None = None) -> RedefinitionWeights:
    """The default weights of ``assets/redefinition.toml`` (found by ``zero-dynamics --search``)."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS_TOML
    data, source = read_named_toml(p, p.parent, "weights file")
    w = data.get("weights")
    if not isinstance(w, dict):
        raise ConfigError("weights", "missing table [weights]", source)
    try:
        return RedefinitionWeights(w["wp2"], w["wr2"], w["wp3"], w["wr3"])
    except KeyError as exc:
        raise ConfigError(f"weights.{exc.args[0]}", "missing", str(p)) from exc
