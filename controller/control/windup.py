"""What the feasibility stage let through, per source: the operator's share and the avoidance's.

The stage (:mod:`controller.control.feasibility`) shapes the summed command v = t_u + t_f, with
t_u = b_Pi y_i' the operator's part and t_f = b_Pi y_f the avoidance's (eq. 15's return
high-pass output) [m/s, m/s, rad/s], inertial frame, into the applied command a. Eq. (15)'s
state x is the displacement the avoidance has given y_d (x' = y_f); when the stage (or eq. 1's
braking) passes less than y_f, x winds up: it holds displacement the robot never made, and the
return then drives the EE past the operator's path by as much (measured on ``ellipse-hand``: a
push of 0.26 m/s in x scaled to 0.08 at slider b's braking curve, then a 4.5 cm overshoot that
never returned). The remedy is the classic anti-windup of a saturated integrator: x integrates
what the avoidance actually got, a_f, instead of y_f.

The split. The stage's scale is direction-preserving (one factor on all three components), so
over a scaled period each source got the same share sigma of its part: sigma = a . v / v . v,
clipped to [0, 1], and a_f = sigma t_f. The operator's share is the rest, a_u = a - a_f, so the
two shares always sum to a: whatever the rate step does beyond a pure scale (the lag of a
rate-limited change, a reversal: sigma clipped to 0) is the operator's, and without avoidance
(t_f = 0) the operator's share is the whole applied command -- ordinary operation is unchanged.
Nothing passed (v ~ 0, e.g. an operator pushing into a hand that pushes back as hard): sigma = 1,
the two parts cancel as they would without the stage.

y_user, the operator's path (what ``round_deviation_m`` measures the avoidance's displacement
from), integrates a_u: the ground the stage took from the operator is lost to both y_d and y_user
(velocity teleoperation: nothing remembers it, so a stick held against a limit does not wind
up), while the ground it took from the avoidance is never owed. Nothing here allocates.
"""

from __future__ import annotations

from rigsim.numerics.jit import kernel

_NOTHING_PASSED = 1e-24  # |v|^2 below this [(m/s)^2]: no command, nothing to share


@kernel
def applied_shares(t_u, t_f, a, a_u, a_f):
    """Split the applied command ``a`` (3,) into the operator's share ``a_u`` and the
    avoidance's ``a_f`` (out, (3,) each) for the parts ``t_u``, ``t_f`` the stage was given
    (module doc); returns sigma, the share of its part the avoidance got [-]."""
    vv = 0.0
    av = 0.0
    for d in range(3):
        v = t_u[d] + t_f[d]
        vv += v * v
        av += a[d] * v
    sigma = 1.0
    if vv > _NOTHING_PASSED:
        sigma = min(1.0, max(0.0, av / vv))
    for d in range(3):
        a_f[d] = sigma * t_f[d]
        a_u[d] = a[d] - a_f[d]
    return sigma


@kernel
def applied_parts(part, a, passed, a_u, a_f):
    """The closest mode's split (controller.control.feasibility: its target is the operator's
    closest command plus ``part`` (3,), the avoidance's scaled push and the evasion): the
    avoidance got the share ``passed`` of its part that the rate step let through, a_f = passed
    part, and the operator the rest of the applied command ``a``, a_u = a - a_f (out, (3,) each)."""
    for d in range(3):
        a_f[d] = passed * part[d]
        a_u[d] = a[d] - a_f[d]


@kernel
def unwind_return(x, y_f, a_f, dt):
    """Eq. (15)'s state ``x`` (3,), already advanced by the period's y_f, moved back by what the
    avoidance did not get over the period: x -= dt (y_f - a_f), in place [m, m, rad]."""
    for d in range(3):
        x[d] -= dt * (y_f[d] - a_f[d])
