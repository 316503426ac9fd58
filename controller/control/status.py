"""The controller's status each period, in the spirit of MoveIt Servo's status codes.

One code of :data:`controller.wire.protocol.STATUS_CODES` from a period's pipeline outputs (the
fused step's out row, :mod:`controller.control._pipeline`), the most severe that applies:

* ``estop`` / ``stale_input``: set by the runtime (the supervisor latched; no fresh command);
* ``stopped_for_obstacle``: the obstacle stage holds the robot: escape is infeasible (a pinch, a
  hand faster than the avoidance, a hand pushing towards a range end; in the closest mode: no
  direction opens the clearance); it resumes by itself;
* ``cannot_evade`` (closest mode): the avoidance's push into a range end (or the arm's full
  stretch) is dropped: the detail names the actuator, the end and the EE axis that leads away
  from it;
* ``evading`` (closest mode): where the push is cut, the robot moves around the hand along the
  best direction the bounds leave (controller.control.feasibility, the evasion);
* ``avoidance_saturated``: the avoidance asks its largest speed (a hand deep in the zone);
* ``position_limited``: the feasibility stage slows the command so an actuator stops at its hard
  bound (which actuator, by how much);
* ``velocity_scaled``: the command asks more actuator speed than allowed (which, by how much);
* ``accel_limited``: the command changes faster than an actuator may accelerate (which);
* ``braking``: eq. 1 slows the command near a range end (which actuator, its factor);
* ``avoiding``: a hand is inside the avoidance zone and the robot gives way;
* ``ok``.

:func:`period_status` describes one period (code and detail, for the console);
:func:`status_codes` gives the code of every row of a run (for the scenario metrics).
"""

from __future__ import annotations

import numpy as np

from controller.control import _pipeline as KP
from controller.control import feasibility as F
from controller.wire.protocol import STATUS_CODES

CODE = {name: i for i, name in enumerate(STATUS_CODES)}
BRAKING_SHOWN = 0.99  # b_Pi below this counts as braking
SCALE_SHOWN = 0.999  # a feasibility factor below this counts as shaping
SATURATED = 0.99  # avoidance magnitude / v_max at or above this counts as saturated


def status_codes(out: np.ndarray, rho_m: float, vmax: float) -> np.ndarray:
    """(n,) int: the code (index into STATUS_CODES) of each out row (n, OUT_SIZE) [runtime codes
    aside]; ``rho_m`` the avoidance zone radius [m], ``vmax`` its largest speed [m/s]."""
    out = np.atleast_2d(out)
    codes = np.full(out.shape[0], CODE["ok"], dtype=np.int64)
    f = out[:, KP.OUT_FEAS : KP.OUT_FEAS + F.OUT_SIZE]
    scale, rate, why = f[:, F.OUT_SCALE], f[:, F.OUT_RATE], f[:, F.OUT_SCALE_WHY]
    inside = out[:, KP.OUT_D_FILT] < rho_m
    # lowest severity first: each later rule overwrites
    codes[inside] = CODE["avoiding"]
    codes[out[:, KP.OUT_B_PI] < BRAKING_SHOWN] = CODE["braking"]
    codes[rate < SCALE_SHOWN] = CODE["accel_limited"]
    codes[(scale < SCALE_SHOWN) & (why == F.LIMIT_SPEED)] = CODE["velocity_scaled"]
    codes[(scale < SCALE_SHOWN) & (why != F.LIMIT_SPEED)] = CODE["position_limited"]
    av_why, evade = f[:, F.OUT_AV_WHY], f[:, F.OUT_EVADE]
    cut = inside & (f[:, F.OUT_AV_SHARE] < SCALE_SHOWN) & ((av_why == F.LIMIT_POSITION) | (av_why == F.LIMIT_SINGULAR))
    codes[cut] = CODE["cannot_evade"]
    codes[evade == F.EVADE_MOVING] = CODE["evading"]
    saturated = inside & (out[:, KP.OUT_AV_MAG] >= SATURATED * vmax)
    codes[saturated & (evade != F.EVADE_MOVING)] = CODE["avoidance_saturated"]
    codes[(out[:, KP.OUT_OBSTACLE_STOP] > 0.0) | (evade == F.EVADE_PINNED)] = CODE["stopped_for_obstacle"]
    return codes


def period_status(out: np.ndarray, rho_m: float, vmax: float) -> tuple[str, str]:
    """(code, detail) of one out row (OUT_SIZE,): the detail names the actuator and the factor."""
    code = STATUS_CODES[int(status_codes(out, rho_m, vmax)[0])]
    f = out[KP.OUT_FEAS : KP.OUT_FEAS + F.OUT_SIZE]
    if code in ("velocity_scaled", "position_limited"):
        j = int(f[F.OUT_SCALE_ACT])
        if j < 0:  # no actuator set the scale: the singularity rule (the stretch limit of a - b)
            return code, f"links stretched (a - b at its limit), command x{float(f[F.OUT_SCALE]):.2f}"
        what = "speed limit" if code == "velocity_scaled" else "hard bound ahead"
        return code, f"{F.NAMES[j]}: {what}, command x{float(f[F.OUT_SCALE]):.2f}"
    if code == "accel_limited":
        return code, f"{F.NAMES[int(f[F.OUT_RATE_ACT])]}: acceleration limit, change x{float(f[F.OUT_RATE]):.2f}"
    if code == "braking":
        factors = out[KP.OUT_BRAKING : KP.OUT_BRAKING + 3]
        j = int(np.argmin(factors))
        return code, f"{F.NAMES[j]}: eq. 1 factor {float(factors[j]):.2f}"
    hand = f"hand {int(out[KP.OUT_OBS])} at {float(out[KP.OUT_D_CRIT]):.3f} m from control point {int(out[KP.OUT_CP])}"
    if code in ("cannot_evade", "evading"):
        j, side, away = int(f[F.OUT_AV_ACT]), float(f[F.OUT_AV_SIDE]), int(f[F.OUT_AWAY])
        cut = "links stretched" if j < 0 else f"{F.NAMES[j]}: {'upper' if side > 0 else 'lower'} end"
        way = f", away {'+' if away > 0 else '-'}{F.AXES[abs(away) - 1]}" if away else ""
        push = f"push x{float(f[F.OUT_AV_SHARE]):.2f}"
        if code == "evading":
            return code, f"{hand}, moving around it ({push}{', ' + cut if away else ''}){way}"
        return code, f"{cut}, {push}, {hand}{way}"
    if code in ("avoiding", "avoidance_saturated", "stopped_for_obstacle"):
        return code, hand
    return code, ""


def status_summary(codes: np.ndarray) -> dict[str, float]:
    """The fraction of periods [0, 1] spent in each code that occurred (scenario JSON)."""
    n = max(codes.size, 1)
    counts = np.bincount(codes, minlength=len(STATUS_CODES))
    return {STATUS_CODES[i]: float(c) / n for i, c in enumerate(counts) if c}
