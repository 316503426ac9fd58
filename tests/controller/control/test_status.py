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


def _pushed(share: float, act: int, why: int, side: float, away: float, evade: int) -> np.ndarray:
    out = _row(1.0, -1, F.LIMIT_NONE)
    out[KP.OUT_D_FILT], out[KP.OUT_D_CRIT], out[KP.OUT_OBS], out[KP.OUT_CP] = 0.11, 0.11, 0, 2
    f = out[KP.OUT_FEAS : KP.OUT_FEAS + F.OUT_SIZE]
    f[F.OUT_AV_SHARE], f[F.OUT_AV_ACT], f[F.OUT_AV_WHY], f[F.OUT_AV_SIDE] = share, act, why, side
    f[F.OUT_AWAY], f[F.OUT_EVADE] = away, evade
    return out


def test_a_push_into_a_bound_names_the_actuator_its_end_and_the_way_out():
    """Issue 26, item 2 (the closest mode): the avoidance's push cut at slider a's lower end is
    cannot_evade, naming a, the end and the stick axis away from it; with the evasion moving it
    is evading; where no direction opens the clearance, the robot is held (stopped_for_obstacle)."""
    code, detail = period_status(_pushed(0.0, 0, F.LIMIT_POSITION, -1.0, 1.0, F.EVADE_NONE), rho_m=0.35, vmax=0.6)
    assert code == "cannot_evade" and detail.startswith("a: lower end, push x0.00") and detail.endswith("away +x")
    code, detail = period_status(_pushed(0.2, -1, F.LIMIT_SINGULAR, 1.0, -2.0, F.EVADE_MOVING), rho_m=0.35, vmax=0.6)
    assert code == "evading" and "links stretched" in detail and detail.endswith("away -y"), detail
    code, _ = period_status(_pushed(0.0, 0, F.LIMIT_POSITION, -1.0, 1.0, F.EVADE_PINNED), rho_m=0.35, vmax=0.6)
    assert code == "stopped_for_obstacle"
    code, _ = period_status(_pushed(0.5, 1, F.LIMIT_SPEED, 1.0, 0.0, F.EVADE_NONE), rho_m=0.35, vmax=0.6)
    assert code == "avoiding"  # a push at a speed limit is not cut at an end


def test_the_way_out_moves_the_actuator_away_from_its_end_fastest():
    """_away_axis: of the three stick axes at full stick, the one (and its sign) that moves the
    actuator (or c = a - b) away from the named end fastest, checked against J^-1 directly."""
    from controller.control import closest as CL

    J = np.array([[0.20, 0.05, 0.01], [-0.15, 0.17, 0.02], [0.4, -0.3, 1.1]])
    Ji = np.linalg.inv(J)
    for j in (-1, 0, 1, 2):
        for side in (-1.0, 1.0):
            axis = int(F._away_axis(Ji, j, side))
            row = Ji[0] - Ji[1] if j < 0 else Ji[j]
            rates = [-side * np.sign(axis) * row[k] * CL.V_FULL[k] if k == abs(axis) - 1 else 0.0 for k in range(3)]
            assert rates[abs(axis) - 1] > 0.0  # away from that end
            assert abs(row[abs(axis) - 1] * CL.V_FULL[abs(axis) - 1]) == max(abs(row * CL.V_FULL))
