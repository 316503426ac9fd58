"""The adapted-pivot equations (paper Sec. 3.2), one compiled helper each (private).

:func:`controller.control._avoid.avoidance_step` composes them once per control period; the
math is summarised in :mod:`controller.control.avoidance`. Frames and units throughout: points
and hands in the inertial (rig) frame, x, y [m]; translational velocities [m/s] in that frame,
the EE rotation rate [rad/s]; a hand is a disc (centre o, radius r [m]) and a control point's
clearance to it is d = |p - o| - r [m] (the paper's |p - o| for a point obstacle, r = 0).

Every helper keeps the arithmetic of the fused kernel it was cut from, operation by operation
(e.g. ``v * dx / norm``, not ``v * (dx / norm)``), so that runs stay bit-identical; keep the
order when editing. Unit vectors are regularised, s / sqrt(|s|^2 + eps^2), so degenerate
geometry goes smoothly to zero instead of NaN (eps_d for eq. 3, eps_v for eqs. 5 and 13).
"""

from __future__ import annotations

import numpy as np

from controller.control.filters import lowpass2_update
from rigsim.numerics.jit import helper, kernel
from rigsim.numerics.linalg import lu_solve_inplace


@helper
def clearance(px, py, ox, oy, r):
    """d = |p - o| - r [m]: control point p to the rim of the hand (o, r); the distance that
    eqs. (4), (6), (7) and (14) take (negative inside the hand)."""
    dx = px - ox
    dy = py - oy
    return np.sqrt(dx * dx + dy * dy) - r


@helper
def repulsion_direction(scale, px, py, ox, oy, eps_d):
    """scale * d(p, o) of eq. (3), d = (p - o) / |p - o| [-]: the unit vector from hand centre o
    to control point p (away from the hand), regularised as (p - o) / sqrt(|p - o|^2 + eps_d^2)
    with eps_d [m] (a hand centred on p repels it not at all). With scale = v(d) of eq. (4) it
    is eq. (2)'s repulsive velocity v_r [m/s], formed as (scale * dx) / norm like the fused
    kernel; scale = 1 gives d(p, o) itself exactly."""
    dx = px - ox
    dy = py - oy
    norm = np.sqrt(dx * dx + dy * dy + eps_d * eps_d)
    return scale * dx / norm, scale * dy / norm


@kernel
def repulsion_magnitude(d, rho, sigma, vmax):
    """v of eq. (4) [m/s] for a clearance d [m]: v_max / (1 + exp((d 2 / rho - 1) sigma)), the
    sigmoid that is v_max / 2 at d = rho / 2 (rho [m]: the avoidance zone's radius, sigma [-]
    its slope). A kernel, not a helper: Python calls it too."""
    return vmax / (1.0 + np.exp((d * 2.0 / rho - 1.0) * sigma))


@helper
def critical_pair(cp_pos, obstacles, n_obs, cp_dist):
    """Clearances [m] of the control points cp_pos (n_cp, 2) to the hands obstacles[:n_obs]
    (x, y, r): each point's own minimum d(p, o_min) (eqs. 6-7) into cp_dist (n_cp,), and the
    critical pair (p_min, o_min) of eq. (14). Returns (d_crit [m], p_min, o_min), the first pair
    in index order on ties; (1e300, -1, -1) without hands."""
    d_crit = 1e300
    best_p = -1
    best_o = -1
    for p in range(cp_pos.shape[0]):
        dmin = 1e300
        for o in range(n_obs):
            d = clearance(cp_pos[p, 0], cp_pos[p, 1], obstacles[o, 0], obstacles[o, 1], obstacles[o, 2])
            if d < dmin:
                dmin = d
            if d < d_crit:
                d_crit = d
                best_p = p
                best_o = o
        cp_dist[p] = dmin
    return d_crit, best_p, best_o


@helper
def repulsive_velocity_all(px, py, obstacles, n_obs, d_min, rho, sigma, vmax, eps_d, eps_v):
    """v_r,all of eqs. (5)-(6) at control point p = (px, py) [m], inertial frame [m/s]: the
    direction d_all of the summed repulsive velocities v(d_i) d(p, o_i) of all hands (5),
    regularised with eps_v [m/s], given the magnitude v(d_min) of the closest one (6); d_min [m]
    is p's clearance to it (:func:`critical_pair`)."""
    sx = 0.0
    sy = 0.0
    for o in range(n_obs):
        ox = obstacles[o, 0]
        oy = obstacles[o, 1]
        v = repulsion_magnitude(clearance(px, py, ox, oy, obstacles[o, 2]), rho, sigma, vmax)
        vx, vy = repulsion_direction(v, px, py, ox, oy, eps_d)
        sx += vx
        sy += vy
    snorm = np.sqrt(sx * sx + sy * sy + eps_v * eps_v)
    vmag = repulsion_magnitude(d_min, rho, sigma, vmax)
    return vmag * sx / snorm, vmag * sy / snorm


@helper
def pivot_velocity(vrx, vry, d_min, p_f, mu, c, sgn):
    """v_piv of eq. (7) [m/s], inertial frame: v_r,all (vrx, vry) [m/s] blended with the normal
    action v_n,all = v_r,all rotated by sgn pi/2 (sgn = +-1, fixed) through the sigmoid
    s = p_f / (1 + exp((d_min 2 / mu - 1) c)); p_f in [0, 1] the point's pivot factor, mu [m]
    and c [-] the sigmoid's centre-defining distance and slope, d_min [m] the point's clearance."""
    vnx = -sgn * vry
    vny = sgn * vrx
    s = p_f / (1.0 + np.exp((d_min * 2.0 / mu - 1.0) * c))
    return vrx * (1.0 - s) + vnx * s, vry * (1.0 - s) + vny * s


@helper
def ee_velocity_of_point(Jef, Jm, vpx, vpy, b3, x3):
    """Eq. (11): v_ef,p = J_ef,rigid J_m,p,rigid^-1 [v_p; 0] into x3 (3,) [m/s, m/s, rad/s].

    Jef, Jm (3, 3): the rigid mixed Jacobians mapping actuator velocities q_a' [m/s, m/s, rad/s]
    to [v_ef; omega_ef] and [v_p; omega_ef] (inertial frame); (vpx, vpy) [m/s] the point's
    pivot velocity, the appended 0 keeps the EE's rotation. Jm is overwritten by its LU factors,
    b3 (3,) by q_a'. False (x3 untouched) if Jm is singular (e.g. the motor point: no lever)."""
    b3[0] = vpx
    b3[1] = vpy
    b3[2] = 0.0
    if not lu_solve_inplace(Jm, b3):
        return False
    for r in range(3):
        s = 0.0
        for k in range(3):
            s += Jef[r, k] * b3[k]
        x3[r] = s
    return True


@helper
def filtered_critical_distance(lp, lp_ad, lp_bd, d_crit, rho):
    """The critical distance d_crit [m] low-passed (12 Hz) for eq. (14)'s magnitude; returns the
    filtered value [m]. The input is clamped to [-rho, 10 rho], where v of eq. (4) is flat, so a
    missing hand (d_crit = 1e300) does not wind the filter up. lp (3, >= 1): rows 0-1 of column
    0 the filter state (y [m], y' [m/s]), lp[2, 0] a flag 'initialised' -- the first distance
    seen starts the filter at rest there; lp_ad (2, 2), lp_bd (2,) its discretisation
    (:class:`controller.control.filters.LowPass2`)."""
    d_in = min(max(d_crit, -rho), 10.0 * rho)
    if lp[2, 0] == 0.0:
        lp[0, 0] = d_in
        lp[1, 0] = 0.0
        lp[2, 0] = 1.0
    lowpass2_update(lp_ad, lp_bd, lp, 0, d_in)
    return lp[0, 0]


@helper
def pivot_velocity_all(vc0, vc1, vc2, d_filt, rho, sigma, vmax, eps_v):
    """Eqs. (13)-(14): v_piv,all = v(d_filt) v_piv,c / |v_piv,c| for the combined EE velocity
    v_piv,c = (vc0, vc1, vc2) [m/s, m/s, rad/s] of eq. (12), the norm regularised with eps_v
    [m/s] and taken over all three components as they come; d_filt [m] the filtered critical
    distance. Returns (magnitude v(d_filt) [m/s], v_x, v_y [m/s], omega [rad/s])."""
    cnorm = np.sqrt(vc0 * vc0 + vc1 * vc1 + vc2 * vc2 + eps_v * eps_v)
    mag = repulsion_magnitude(d_filt, rho, sigma, vmax)
    return mag, mag * vc0 / cnorm, mag * vc1 / cnorm, mag * vc2 / cnorm
