"""The period's status code and detail from a pipeline out row (controller.control.status)."""

from __future__ import annotations

import numpy as np

from controller.control import _pipeline as KP
from controller.control import feasibility as F
from controller.control.status import period_status


def _row(scale: float, act: int, why: int) -> np.ndarray:
    out = np.zeros(KP.OUT_SIZE)
    out[KP.OUT_B_PI] = 1.0
    out[KP.OUT_BRAKING : KP.OUT_BRAKING + 3] = 1.0
    out[KP.OUT_D_FILT] = out[KP.OUT_D_CRIT] = 1e6
    f = out[KP.OUT_FEAS : KP.OUT_FEAS + F.OUT_SIZE]
    f[F.OUT_SCALE], f[F.OUT_RATE], f[F.OUT_SCALE_ACT], f[F.OUT_SCALE_WHY], f[F.OUT_RATE_ACT] = scale, 1.0, act, why, -1
    return out


def test_a_hard_bound_names_its_actuator():
    code, detail = period_status(_row(0.4, 0, F.LIMIT_POSITION), rho_m=0.35, vmax=0.6)
    assert code == "position_limited" and detail.startswith("a: hard bound ahead, command x0.40")


def test_the_stretch_limit_is_not_named_for_an_actuator():
    """The singularity rule sets the scale with no actuator (index -1): it used to read as
    theta, the last of the names (issue 26)."""
    code, detail = period_status(_row(0.0, -1, F.LIMIT_SINGULAR), rho_m=0.35, vmax=0.6)
    assert code == "position_limited" and "theta" not in detail and "stretched" in detail, detail
