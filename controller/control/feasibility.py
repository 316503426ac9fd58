"""The feasibility stage: the summed EE velocity command shaped so the actuators can follow it.

Between braking (eq. 1, the paper's soft first stage) and the 30 Hz desired-output filter (with
the flexible inversion, through its input shaper, :mod:`controller.control.shaper`), every
period. The command ``v`` = b_Pi (y_i' + y_f) [m/s, m/s, rad/s] (inertial frame) is mapped to the
actuators through the rigid EE Jacobian (eq. 8a), w = J_ef^-1 v, at the stage's own estimate
q_r of the rigid actuator positions of y_d, and shaped in two direction-preserving steps:

1. **scale** s in [0, 1] (like eq. 1: all three components by one factor): every |s w_j| within
   its speed limit ``v_lim``, and every actuator moving towards a range end within its braking
   curve sqrt(2 a_brake d), d the distance from where the actuator will be once the 30 Hz filter
   has passed on what it holds to its hard bound ``hi`` = range x (1 - margin) - guard. What the
   filter holds: with state x = (y, y') and no more input, the explicit Euler of y_d still moves
   dt (y + sum_k>=1 C Ad^k x) = c . x (exact for the discrete filter, :func:`pending_row`), plus
   what the input shaper before the filter still holds (exact, :func:`controller.control.shaper.
   shaper_pending`), mapped through J_ef^-1. The curve is the discrete one: slowing by a_brake dt a period from v covers
   v^2 / (2 a_brake) + v dt / 2, so v = sqrt((a_brake dt / 2)^2 + 2 a_brake d) - a_brake dt / 2.
   a_brake is half the deceleration the rate step allows this actuator along the command's
   direction (its own limit, or the EE limits' share; the other half covers the lag); the
   input's own future travel reaches y_d whole (the filter's DC gain is 1); at ``hi`` the scale is 0.
   Near a kinematic singularity (on this rig: slider a far beyond b, the links stretched, where
   the rigid and the flexible inversion both fail), measured by r = det J_ef / det J_ef(middle
   pose): a command that lowers r (:func:`probe_point` one actuator step ahead) is scaled below
   ``r_slow`` by (r - r_stop) / (r_slow - r_stop), zero at ``r_stop``; one that raises r
   passes, so the operator can always steer out, as MoveIt Servo does. On this rig r is a
   function of c = a - b alone (the loop A-O2-B stretches; r ~ 1 - 4.7 c, test), so the
   singularity is also a range end of c: c rising is held on the same braking curve to
   ``c_max``, the c at which r = r_stop (:func:`stretch_limit`);
2. **rate** mu in [0, 1]: the step from the last shaped command to s v is limited, first each EE
   component on its own (a box): what raises its magnitude to within ``ee_a_lim`` dt times r
   clipped to [r_stop, 1], what lowers it (towards zero) not at all; then the whole step by one
   factor until every actuator's change in one period is within a_lim dt. mu is the smallest
   share of its change any component got. Slowing down is thus bounded by the actuators alone:
   a braking curve is met whatever the other components do. If that step still asks beyond a
   speed bound or braking curve, it goes along the segment from the last command to the target
   (within the same limits); and if even that asks beyond one, the rate limits give way to the
   bounds: that step is scaled towards zero until it meets them (:func:`_bounds_scale`; every
   bound is >= 0, so zero meets them). That happens where J^-1 grows under a held EE command
   faster than the actuator rate limits can take the actuator speed back: near the stretch
   limit (measured, a weave held slider a at 0.15 m/s while c ran 30 mm past c_max into the
   singularity, where the flexible inversion asked 1.03 m/s). The factor r: towards the
   singularity J^-1 amplifies EE accelerations into actuator motion (measured, without it a
   pinch's release and a mouse reversal where slider a is far beyond b rang slider a past
   1 m/s). The EE limit is for the flexible inversion: its lightly damped internal dynamics (on
   this rig 5 and 10 Hz, damping ratios 0.03 and 0.06, docs/algorithms.md) answer EE accelerations with
   actuator speed -- measured at the middle pose, ~1.4 m/s of slider a per m/s^2 of x''; its
   input shaper (:mod:`controller.control.shaper`) removes what would excite them.

**The closest mode** (issue 26; ``prm[PRM_MODE]`` = MODE_CLOSEST, opt-in, the live parameter
``feasibility.mode``): step 1 is replaced by the feasible command closest to v
(:mod:`controller.control.closest`, W = diag(1 / full stick^2)): the same bounds, but per
actuator and direction instead of one factor on the whole vector -- each actuator's speed
limit and braking curve towards each of its range ends, lo_j <= w_j <= hi_j, and c = a - b
rising within its braking curve to c_max. The braking curves' deceleration keeps step 1's rule
(its own limit, or the EE limits' share a_stop = w / m for a command that would fall at the EE
rate, m [s] below): for one actuator that is the interval 0 <= w <= B, B = curve(a_lim, d)
where that is >= m a_lim, else d / (2 m + dt) (:func:`_curve_bound`), so a v that step 1 passes
whole (s = 1) is passed here bit for bit too. The singularity rule becomes the row's share:
a command towards the singularity (r < r_slow, r_ahead < r) may raise c by at most the factor
step 1 would give times what v asks (w_c <= f w_c(v), f = (r - r_stop) / (r_slow - r_stop));
one that does not raise c passes (on this rig r is a function of c alone). No actuator may
move faster than v asks of it, either way (|w_j| <= |w_j(v)|): the closest command may redistribute
the motion among the actuators but not race one towards its own bound to make up for another
(measured: with that freedom b took over a's share at 6x the speed asked, and a weaving operator
rang slider a past the limit checker's 1 m/s at the stretch limit; the flexible inversion's
allowance below was measured for actuator speeds the command itself asks). Eq. (1) moves in by
actuator and direction (``eq1``, :func:`_eq1_bound`): an actuator driven towards the end it is
near may move at most f_j of what v asks of it, one driven away is not braked (the paper's b_Pi,
a factor of the position alone, slowed the way out as much as the way in and froze the operator
at a bound); the pipeline then passes the command to the stage unbraked. What pushes into a
bound is dropped and the rest passes: an avoidance push into slider a's bound no longer
freezes the operator's other directions. The rate step 2 stays as it is, from the last shaped
command to this target: the target may jump when the active set changes (a bound becomes
active, the desired command crosses a face), but the output does not -- every EE component
still changes by at most ee_a_lim dt r a period when it speeds up, and every actuator by at
most a_lim dt, so the EE and actuator accelerations that reach the 30 Hz filter, the input
shaper and the flexible inversion are bounded exactly as in the scale mode (the flexible
inversion's internal dynamics see nothing sharper; tests/controller/control/test_closest.py
sweeps a command across a bound and checks the step per period). Where the rate-limited step
still asks beyond a bound (the bounds shrink under a last command that approached them), the
scale mode scales that whole step towards zero; behind the closest target that stopped every
actuator at once (measured in that sweep: b and gamma jumped by 7-8 a_lim dt to rest, slider a
being the one at its bound). The closest mode therefore clips only
the offending actuator velocity onto its bound (:func:`_clip_to_bounds`); the others keep their
rate-limited step, so their changes stay within a_lim dt there too.

The closest mode's two parts and its evasion. v = u + b_Pi y_f: the operator's part u and the
avoidance's (eq. 15's output y_f with eq. 1's factor whole, as the paper). The avoidance's part
is first scaled as a whole by s_a, step 1's factor for it alone (:func:`_scale_of_part`): it
keeps its direction, as the paper's repulsive and pivot actions need (measured: the closest
command of the sum slid a purely repulsive push 9.9 cm sideways along slider b's braking curve,
trading its x for y in W's metric). The target is the closest command to t = u + s_a b_Pi y_f
within the bounds above (their deceleration share m for t: where the operator commands
nothing, t = s_a v and the bounds are the scale mode's at s_a). Then the clearance: with a hand
near, ``grad`` = n^T J_p (the critical pair's clearance per unit actuator velocity, from the
avoidance, :mod:`controller.control._avoid`) gives the clearance rate d'(x) = grad . J^-1 x of any
command. Where the target opens the clearance more slowly than d_req = min(d'(v), d'(y_f),
EVADE_SHARE d'_max) -- what the desired command would give, no more than the push itself asks
and below the largest rate the bounds allow (a linear programme, :func:`controller.control.
closest.best_clearance_rate`) -- the target becomes the closest command that opens it at d_req
(one more row in the same exact QP), moved back towards t until no EE component exceeds a
full stick or t's own (measured: near the stretch limit the closest command on the row asked
1.3-1.6 rad/s of theta and 0.75 m/s of x, gamma being fast; at the EE limits the command
never got there, held its last value until a bound shrank under it and then slowed at the
actuators' rates, which rang the flexible inversion's slider a past 1 m/s). That is the
evasion (issue 26, item 3): a push into a bound (s_a ~ 0) no longer pins the link beside a
hand; it moves away along the best feasible direction, and the operator's command keeps what
the clearance leaves (an operator driving into the hand meets the push: d'(v) includes it;
measured, such an operator comes to 9.5-10.4 cm of the hand against 13-13.7 cm in the scale
mode, whose one factor also cuts the operator's part where a braking curve cuts). Where no direction
opens the clearance (d'_max <= 0) the target holds still unless it keeps the clearance
(EVADE_PINNED). The closest mode has no obstacle stop: the evasion and this hold replace it.
The avoidance's part of the target, s_a b_Pi y_f plus the evasion, is what eq. (15)'s state
integrates (:func:`controller.control.windup.applied_parts`), so the evasion's displacement is
returned once the hand has gone.

Why q_r and not the flexible inversion's q_a: q_a carries the internal dynamics (a ~10 Hz swing
of slider a); a stage that reads it closes a loop around them, and measured, that loop went
unstable at the range ends. q_r integrates what the filter gives y_d (q_r += dt J^-1 y_d') and is
pulled towards q_a with a time constant ``tau_c`` (2 s: the swing reaches it attenuated ~100x),
which removes the integration's drift: at rest q_a is the rigid solution.

The output's bounds pass through the 30 Hz filter: it is critically damped, so its impulse
response is non-negative and neither the filtered velocity nor its derivative exceeds the
largest input (per component; J_ef changes little over the filter's ~11 ms). Limits are below
the limit checker's (``speed_fraction`` of ``limits.*``) by the measured allowance for the
flexible inversion's internal dynamics (bench/README.md, "The feasibility stage"). Nothing here allocates.

prm (float64, PRM_SIZE): v_lim (3) [m/s, m/s, rad/s], a_lim (3) [m/s^2, m/s^2, rad/s^2],
hi (3) [m, m, rad], c (2) the filter's pending travel per state [s, s^2], dt [s], enabled (1/0),
dt / tau_c, det J_ef at the middle pose, r_slow, r_stop [-], the probe's step [m or rad],
ee_a_lim (3) [m/s^2, m/s^2, rad/s^2], c_max [m], mode (MODE_SCALE 0 / MODE_CLOSEST 1).
filt (2, 3): the 30 Hz filter's state (y_d' and y_d'' of the last period).
state (STATE_SIZE,): the last shaped command [m/s, m/s, rad/s], q_r [m, m, rad].
out (OUT_SIZE): scale s, rate mu, the actuator that set s (-1: none) and why (LIMIT_*), the
actuator that set mu (-1: none); the closest mode's avoidance share s_a, the actuator that set it
(-1: the row or none), why and towards which range end, the evasion (EVADE_*), the avoidance's
part of the target (3) and the share of the target the rate step passed.
"""

from __future__ import annotations

import math

import numpy as np

from controller.control import closest as CL
from rigsim.numerics.jit import helper, kernel

PRM_VLIM, PRM_ALIM, PRM_HI, PRM_PEND, PRM_DT, PRM_ON, PRM_PULL = 0, 3, 6, 9, 11, 12, 13
PRM_DET0, PRM_R_SLOW, PRM_R_STOP, PRM_PROBE, PRM_EE_ALIM, PRM_C_MAX, PRM_MODE, PRM_SIZE = 14, 15, 16, 17, 18, 21, 22, 23
MODE_SCALE, MODE_CLOSEST = 0, 1
MODES = ("scale", "closest")  # feasibility.mode, by its prm value
R_SLOW, R_STOP, PROBE_STEP = 0.6, 0.3, 1e-3  # measured: both inversions fail at r ~ 0.005-0.03
ST_V, ST_Q, STATE_SIZE = 0, 3, 6
PULL_TIME_S = 2.0  # tau_c
# the actuator acceleration limits give way once the last command asks this much more than the
# speed bound (J^-1 grew under it); below, a bound exceeded by a little is met at the rate limits
WAIVE_SPEED = 1.5
OUT_SCALE, OUT_RATE, OUT_SCALE_ACT, OUT_SCALE_WHY, OUT_RATE_ACT = 0, 1, 2, 3, 4
# the closest mode's avoidance part: its share s_a, the actuator that set it (-1: the row or none),
# why (LIMIT_*), towards which range end (+1/-1, 0: none); the evasion (EVADE_*); what the
# avoidance got of the target (3) [m/s, m/s, rad/s]; the share of the target the rate step passed
OUT_AV_SHARE, OUT_AV_ACT, OUT_AV_WHY, OUT_AV_SIDE, OUT_EVADE, OUT_PART, OUT_PASSED = 5, 6, 7, 8, 9, 10, 13
# and the operator's way out of what cut the push: the EE axis (1 x, 2 y, 3 theta, signed; 0 none)
# along which a full stick moves that actuator (or c = a - b) away from its end fastest
OUT_AWAY, OUT_SIZE = 14, 15
AXES = ("x", "y", "theta")
EVADE_NONE, EVADE_MOVING, EVADE_PINNED = 0, 1, 2
EVADE_UNSTRETCH = 0.005  # [m/s] how fast c = a - b falls during an evasion at the stretch limit (f = 0)
# the closest mode's EE components slow down at most this many times their EE acceleration
# limit (the scale mode: at the actuators' limits alone). Measured (session 15, 50 random
# sessions x 30 s, flexible): unbounded, 6 sessions rang slider a past the limit checker's 1 m/s
# where the target fell at a range end or the stretch limit (x'' up to 0.8 m/s^2, theta'' 2
# rad/s^2, at 4.8 m/s of slider a per m/s^2 there); at 3x, none. The braking curves' share m
# assumes the deceleration at 1x, so 3x still meets them with room for J's change under them.
# Only where that step stays within the bounds: else the step slows at the actuators' limits
# (the rule of the rate step's comment; measured, applied there too, a theta held on at its
# slowing rate drove the last resort's clip along the stretch limit and the stuck probe's rail
# side, flexible, moved 2 of 6 directions instead of 4). Its cost: the way out +y there
# 11-15 % of the path instead of 25-28 % (docs/algorithms.md).
SLOW_EE = 3.0
EVADE_SHARE = 0.9  # of the largest clearance rate the bounds allow, at most, the evasion asks
LIMIT_NONE, LIMIT_SPEED, LIMIT_POSITION, LIMIT_SINGULAR = 0, 1, 2, 3
NAMES = ("a", "b", "gamma", "x", "y", "theta")  # actuators, then EE components (OUT_RATE_ACT)


@helper
def inverse3(J, Ji):
    """Ji = J^-1 for a 3x3 J by cofactors; its determinant (0.0 if J is singular or not finite,
    Ji then untouched)."""
    c00 = J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]
    c01 = J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2]
    c02 = J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]
    det = J[0, 0] * c00 + J[0, 1] * c01 + J[0, 2] * c02
    if not (abs(det) > 1e-300 and math.isfinite(det)):
        return 0.0
    inv = 1.0 / det
    Ji[0, 0] = c00 * inv
    Ji[1, 0] = c01 * inv
    Ji[2, 0] = c02 * inv
    Ji[0, 1] = (J[0, 2] * J[2, 1] - J[0, 1] * J[2, 2]) * inv
    Ji[1, 1] = (J[0, 0] * J[2, 2] - J[0, 2] * J[2, 0]) * inv
    Ji[2, 1] = (J[0, 1] * J[2, 0] - J[0, 0] * J[2, 1]) * inv
    Ji[0, 2] = (J[0, 1] * J[1, 2] - J[0, 2] * J[1, 1]) * inv
    Ji[1, 2] = (J[0, 2] * J[1, 0] - J[0, 0] * J[1, 2]) * inv
    Ji[2, 2] = (J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]) * inv
    return det


@helper
def det3(J):
    return (J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]) + J[0, 1] * (J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2])
            + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]))  # fmt: skip


@kernel
def probe_point(J, v, prm, state, Ji, qp):
    """Whether the singularity rule needs r one step ahead: if r = det J / det J(middle) lies
    below r_slow, ``qp`` = q_r + step w / max|w| (w = J^-1 v, the unscaled command's actuator
    direction) and True; else False (``qp`` untouched)."""
    det = inverse3(J, Ji)
    if det == 0.0 or prm[PRM_ON] == 0.0 or det / prm[PRM_DET0] >= prm[PRM_R_SLOW]:
        return False
    w0, w1, w2 = _row(Ji, 0, v[0], v[1], v[2]), _row(Ji, 1, v[0], v[1], v[2]), _row(Ji, 2, v[0], v[1], v[2])
    big = max(abs(w0), abs(w1), abs(w2))
    if big == 0.0:
        return False
    k = prm[PRM_PROBE] / big
    qp[0] = state[ST_Q] + k * w0
    qp[1] = state[ST_Q + 1] + k * w1
    qp[2] = state[ST_Q + 2] + k * w2
    return True


@helper
def _braking_speed(a_stop, d, dt):
    """The discrete braking curve (module doc): the speed from which slowing by a_brake dt a
    period (a_brake = a_stop / 2) stops within the distance d; 0 for d <= 0."""
    ab = 0.5 * a_stop * dt  # a_brake dt
    return math.sqrt(0.25 * ab * ab + ab * d / dt) - 0.5 * ab if d > 0.0 else 0.0


@helper
def _curve_bound(a_lim, d, m, dt):
    """The largest speed w >= 0 [m/s or rad/s] towards a range end ``d`` away that its braking
    curve allows when the deceleration is a_stop = min(a_lim, w / m) (step 1's rule, module doc;
    ``m`` [s], 0: a_lim alone): curve(a_lim, d) if that is >= m a_lim, else d / (2 m + dt) (the
    curve at a_stop = w / m solved for w); 0 for d <= 0."""
    if not d > 0.0:
        return 0.0
    b = _braking_speed(a_lim, d, dt)
    if b >= m * a_lim:
        return b
    return d / (2.0 * m + dt)


BACK_S = 0.1  # [s] the closest mode's way back from beyond a hard bound: the excess in this time
EQ1_FREE = 0.9  # eq. (1)'s factor above which it gives way to the stage's own bound (closest mode)


@helper
def _eq1_bound(f, w, bound):
    """The closest mode's bound [m/s or rad/s] on an actuator's speed towards the range end it is
    near, w > 0 of it asked: eq. (1)'s f w where f <= EQ1_FREE (the paper's slowing, on this
    actuator only), blending to the stage's own ``bound`` (its speed limit, braking curve) as f
    rises to 1: far from the ends (f ~ 1) an actuator may take over another's share of the
    motion up to its limits, as the closest command asks; continuous in f and w."""
    fw = f * w
    k = min(1.0, max(0.0, (f - EQ1_FREE) / (1.0 - EQ1_FREE)))
    return min(bound, fw + k * max(0.0, bound - fw))


@helper
def _ee_share(last, e, step, down=0.0):
    """The share in [0, 1] of the change ``e`` from ``last`` an EE component may make in one
    period: all of what brings its magnitude down towards zero (``down`` > 0: at most that
    much), then at most ``step`` of what raises it (away from zero, either side)."""
    target = last + e
    if target * last >= 0.0 and abs(target) <= abs(last):  # slowing down only
        return 1.0 if down <= 0.0 or abs(e) <= down else down / abs(e)
    free = -last if target * last < 0.0 else 0.0  # through zero first, if it changes sign
    if down > 0.0 and abs(free) > down:
        return down / abs(e)
    up = e - free  # the rest raises the magnitude
    if abs(up) <= step:
        return 1.0
    return (abs(free) + step) / abs(e)


@helper
def _bound_of(prm, j, side, q, p, dt):
    """How fast actuator j may move towards its range end on ``side`` (+1/-1) [m/s or rad/s]:
    its speed limit or its braking curve at its own acceleration limit, from where it will be
    (``q`` [m or rad]) once what is pending (``p``) has passed."""
    d = prm[PRM_HI + j] - side * (q + p)
    return min(prm[PRM_VLIM + j], _braking_speed(prm[PRM_ALIM + j], d, dt))


@helper
def _bounds_scale(Ji, v, prm, state, p0, p1, p2):
    """The largest f in [0, 1] such that f ``v`` meets every bound: each actuator's speed towards
    where it moves within :func:`_bound_of`, and c = a - b rising within its braking curve to
    c_max. Each is an actuator velocity (linear in f) against a bound >= 0, so f = min bound /
    velocity over the bounds ``v`` exceeds; 1 if none (``v`` is within them all)."""
    dt, f = prm[PRM_DT], 1.0
    for j in range(3):
        w = _row(Ji, j, v[0], v[1], v[2])
        side = 1.0 if w > 0.0 else -1.0
        bound = _bound_of(prm, j, side, state[ST_Q + j], _row(Ji, j, p0, p1, p2), dt)
        if side * w > bound:
            f = min(f, bound / (side * w))
    wc = _row(Ji, 0, v[0], v[1], v[2]) - _row(Ji, 1, v[0], v[1], v[2])
    if wc > 0.0:
        pc = _row(Ji, 0, p0, p1, p2) - _row(Ji, 1, p0, p1, p2)
        bc = _braking_speed(prm[PRM_ALIM], prm[PRM_C_MAX] - (state[ST_Q] - state[ST_Q + 1] + pc), dt)
        if wc > bc:
            f = min(f, bc / wc)
    return f


@helper
def _c_allowed(prm, state, Ji, p0, p1, p2, wc, m):
    """How fast c = a - b may rise [m/s] on its braking curve to c_max (module doc, step 1) for a
    command that raises it at ``wc`` > 0, the EE limits' deceleration share ``m`` [s]; from where
    c will be once what is pending (p, EE travel) has passed."""
    dc = prm[PRM_C_MAX] - (state[ST_Q] - state[ST_Q + 1] + _row(Ji, 0, p0, p1, p2) - _row(Ji, 1, p0, p1, p2))
    a_stop = prm[PRM_ALIM] if m * prm[PRM_ALIM] <= wc else wc / m
    return _braking_speed(a_stop, dc, prm[PRM_DT])


@helper
def _row(Ji, j, x0, x1, x2):
    return Ji[j, 0] * x0 + Ji[j, 1] * x1 + Ji[j, 2] * x2


@kernel
def feasible_command(J, q_a, v, filt, prm, state, Ji, out, r_ahead, held, eq1, vf, bf, grad):
    """Shape ``v`` in place (module doc) with J = J_ef,rigid (3, 3) at q_r (``state[ST_Q:]``),
    the last desired actuators ``q_a`` (3,) and the 30 Hz filter's state ``filt`` (before this
    period's update); ``Ji`` (3, 3) scratch; ``r_ahead``: r at :func:`probe_point`'s point (or
    +inf when it needed none); ``held`` (3,): the EE travel [m, m, rad] that what lies between
    the stage and the filter still holds (the input shaper, :mod:`controller.control.shaper`);
    ``eq1`` (3,) eq. (1)'s factors. The closest mode only: ``vf`` (3,) the avoidance's part of v
    before eq. (1), ``bf`` the factor eq. (1) put on it (v = the operator's part + bf vf),
    ``grad`` (3,) the critical pair's clearance per unit actuator velocity (zero: no hand).
    Off (prm[PRM_ON] = 0): v passes unchanged."""
    out[OUT_SCALE] = 1.0
    out[OUT_RATE] = 1.0
    out[OUT_SCALE_ACT] = -1.0
    out[OUT_SCALE_WHY] = LIMIT_NONE
    out[OUT_RATE_ACT] = -1.0
    out[OUT_AV_SHARE] = 1.0
    out[OUT_AV_ACT] = -1.0
    out[OUT_AV_WHY] = LIMIT_NONE
    out[OUT_AV_SIDE] = 0.0
    out[OUT_EVADE] = EVADE_NONE
    out[OUT_AWAY] = 0.0
    out[OUT_PASSED] = 1.0
    for d in range(3):
        out[OUT_PART + d] = bf * vf[d]
    if prm[PRM_ON] == 0.0:
        for d in range(3):
            state[ST_V + d] = v[d]
            state[ST_Q + d] = q_a[d]
        return
    dt, c0, c1 = prm[PRM_DT], prm[PRM_PEND], prm[PRM_PEND + 1]
    p0 = c0 * filt[0, 0] + c1 * filt[1, 0] + held[0]
    p1 = c0 * filt[0, 1] + c1 * filt[1, 1] + held[1]
    p2 = c0 * filt[0, 2] + c1 * filt[1, 2] + held[2]
    det = inverse3(J, Ji)
    if det == 0.0:  # no rigid mapping (never at a pose the avoidance could build): stop
        out[OUT_SCALE_WHY] = LIMIT_SINGULAR
        for d in range(3):
            v[d] = 0.0
            state[ST_V + d] = 0.0
            state[ST_Q + d] = q_a[d]
        out[OUT_SCALE] = 0.0
        out[OUT_PASSED] = 0.0
        return
    s = 1.0
    f_sing = 1.0  # the singularity rule's factor (1: not towards the singularity)
    r = det / prm[PRM_DET0]
    # the EE limits shrink with r where it is below 1: towards the singularity J^-1 amplifies
    # every EE acceleration into actuator motion (and the flexible inversion's swing with it)
    ee = min(1.0, max(r, prm[PRM_R_STOP]))
    # how fast the EE limits let this command's magnitude fall: per second, by 1/m of itself
    m = max(abs(v[0]) / prm[PRM_EE_ALIM], abs(v[1]) / prm[PRM_EE_ALIM + 1], abs(v[2]) / prm[PRM_EE_ALIM + 2]) / ee
    f_val = 1.0  # the singularity factor at this r (1 above r_slow)
    if r < prm[PRM_R_SLOW]:
        f_val = max(0.0, (r - prm[PRM_R_STOP]) / (prm[PRM_R_SLOW] - prm[PRM_R_STOP]))
    if r < prm[PRM_R_SLOW] and r_ahead < r:  # towards the singularity
        s = f_val
        f_sing = s
        out[OUT_SCALE_WHY] = LIMIT_SINGULAR
    # the stretched-links singularity as a range end of c = a - b (r is a function of c alone
    # on this rig, ~linear: the loop A-O2-B): the braking curve to c_max (r = r_stop), like the
    # actuators' (measured: a stop that began at r_slow could not be made within the rate limits
    # with gamma turning, and slider a ran on into the singularity at 1 m/s)
    wc = _row(Ji, 0, v[0], v[1], v[2]) - _row(Ji, 1, v[0], v[1], v[2])
    if wc > 0.0:
        allowed = _c_allowed(prm, state, Ji, p0, p1, p2, wc, m)
        if wc * s > allowed:
            s = allowed / wc
            out[OUT_SCALE_WHY] = LIMIT_SINGULAR
    # the actuator acceleration limits give way where the last command already asks far more
    # than the speed bound (J^-1 grew under it): a limited change would carry the actuator on to
    # the speed limit. Not for the braking curves: there a jump to the curve's speed rang the
    # flexible inversion (5 Hz).
    waive = False
    for j in range(3):
        w = _row(Ji, j, v[0], v[1], v[2])  # the actuator velocity the command asks for
        w_last = _row(Ji, j, state[ST_V], state[ST_V + 1], state[ST_V + 2])  # and the last command
        if abs(w_last) > WAIVE_SPEED * prm[PRM_VLIM + j]:
            waive = True
        aw = abs(w)
        if aw == 0.0:
            continue
        if aw * s > prm[PRM_VLIM + j]:
            s = prm[PRM_VLIM + j] / aw
            out[OUT_SCALE_ACT] = j
            out[OUT_SCALE_WHY] = LIMIT_SPEED
        side = 1.0 if w > 0.0 else -1.0
        d = prm[PRM_HI + j] - side * (state[ST_Q + j] + _row(Ji, j, p0, p1, p2))  # to the bound, past the filter
        a_stop = prm[PRM_ALIM + j] if m * prm[PRM_ALIM + j] <= aw else aw / m  # actuator or EE limit
        allowed = _braking_speed(a_stop, d, dt)
        if aw * s > allowed:
            s = allowed / aw
            out[OUT_SCALE_ACT] = j
            out[OUT_SCALE_WHY] = LIMIT_POSITION
    if prm[PRM_MODE] == MODE_CLOSEST:
        s = _closest_target(J, Ji, v, vf, bf, grad, prm, state, out, p0, p1, p2, m, f_sing, wc, eq1, ee, f_val)
        t0, t1, t2 = v[0], v[1], v[2]
    else:
        t0, t1, t2 = s * v[0], s * v[1], s * v[2]
    e0, e1, e2 = t0 - state[0], t1 - state[1], t2 - state[2]
    # each EE component moves towards its target at its own rate (a box, not one factor on the
    # whole step: measured, a theta the operator reversed held x and y at their last values
    # while c ran past its range end), and the EE limits bound only speeding up: slowing down
    # (towards zero) is bounded by the actuators' limits alone, so a braking curve is met
    # whatever the command's other components do (measured: theta held on at its EE rate
    # carried slider a past its hard bound while the target pointed away from it). The closest
    # mode also bounds slowing down (SLOW_EE) where that step stays within the bounds.
    up0, up1, up2 = ee * prm[PRM_EE_ALIM] * dt, ee * prm[PRM_EE_ALIM + 1] * dt, ee * prm[PRM_EE_ALIM + 2] * dt
    dn0, dn1, dn2 = 0.0, 0.0, 0.0  # 0: slowing unbounded by the EE limits (the scale mode)
    if prm[PRM_MODE] == MODE_CLOSEST:
        dn0, dn1, dn2 = SLOW_EE * up0, SLOW_EE * up1, SLOW_EE * up2
    mu = _box_step(Ji, v, prm, state, out, e0, e1, e2, up0, up1, up2, dn0, dn1, dn2, waive)
    if dn0 > 0.0 and _bounds_scale(Ji, v, prm, state, p0, p1, p2) < 1.0:
        # the slowing limit would carry an actuator past a bound (the scale mode's rule above):
        # that step slows at the actuators' limits alone
        mu = _box_step(Ji, v, prm, state, out, e0, e1, e2, up0, up1, up2, 0.0, 0.0, 0.0, waive)
    # per component, the step need not stay between the last command and the (bounded) target:
    # if it asks beyond a bound, the step goes along that segment instead, one factor for all
    # (the bounds are an interval per actuator, so the segment between two commands within them
    # is within them; the same share rules, measured: a stop at the actuators' rates alone, the
    # EE limits waived, rang slider a to 1 m/s from rest at the stretch limit)
    if _bounds_scale(Ji, v, prm, state, p0, p1, p2) < 1.0:
        e0, e1, e2 = t0 - state[0], t1 - state[1], t2 - state[2]
        mu = min(_ee_share(state[0], e0, up0), _ee_share(state[1], e1, up1),
                 _ee_share(state[2], e2, up2))  # fmt: skip
        k = 1.0
        for j in range(3):
            dw = abs(_row(Ji, j, e0, e1, e2)) * mu
            step = prm[PRM_ALIM + j] * dt
            if dw * k > step and not waive:
                k = step / dw
        mu *= k
        # and where even that step asks beyond a bound, the rate limits give way to the bounds:
        # the step is scaled towards zero until it meets them (zero does; direction kept, and a
        # small excess costs a small slowdown). Measured: near the stretch limit J^-1 grows under
        # a held EE command faster than the actuators' rate limits can take it back (slider a held
        # at 0.15 m/s while c ran 30 mm past c_max); a step along the segment to the target
        # instead jumped the EE command at the stretch limit and rang slider a to 1 m/s
        v[0] = state[0] + mu * e0
        v[1] = state[1] + mu * e1
        v[2] = state[2] + mu * e2
        if prm[PRM_MODE] == MODE_CLOSEST:  # only what asks beyond a bound gives way (module doc)
            _clip_to_bounds(J, Ji, v, prm, state, p0, p1, p2)
        else:
            f = _bounds_scale(Ji, v, prm, state, p0, p1, p2)
            for d in range(3):
                v[d] *= f
    # q_r follows y_d's Euler step of this period (dt y_d' of the filter) and is pulled to q_a
    pull = prm[PRM_PULL]
    for j in range(3):
        qr = state[ST_Q + j]
        state[ST_Q + j] = qr + dt * _row(Ji, j, filt[0, 0], filt[0, 1], filt[0, 2]) + pull * (q_a[j] - qr)
    for d in range(3):
        state[ST_V + d] = v[d]
    out[OUT_SCALE] = s
    out[OUT_RATE] = mu
    tt = t0 * t0 + t1 * t1 + t2 * t2  # the share of the target that passed the rate step
    if tt > 1e-24:
        out[OUT_PASSED] = min(1.0, max(0.0, (v[0] * t0 + v[1] * t1 + v[2] * t2) / tt))


@kernel
def _clip_to_bounds(J, Ji, v, prm, state, p0, p1, p2):
    """The closest mode's last resort after the rate step (module doc): ``v`` [m/s, m/s, rad/s]
    replaced in place by the command whose actuator velocities w = Ji v are clipped onto the
    bounds :func:`_bounds_scale` checks (each actuator's speed limit and braking curve towards
    either range end, c = a - b rising within its curve to c_max): an actuator beyond its bound
    is set onto it and the others keep their rate-limited step; c's excess is taken from w_a
    (down to its lower bound), the rest by raising w_b (up to its upper bound; zero meets every
    bound, so that always suffices)."""
    dt = prm[PRM_DT]
    w0, w1, w2 = _row(Ji, 0, v[0], v[1], v[2]), _row(Ji, 1, v[0], v[1], v[2]), _row(Ji, 2, v[0], v[1], v[2])
    pa, pb, pg = _row(Ji, 0, p0, p1, p2), _row(Ji, 1, p0, p1, p2), _row(Ji, 2, p0, p1, p2)
    lo0 = -_bound_of(prm, 0, -1.0, state[ST_Q], pa, dt)
    hi1 = _bound_of(prm, 1, 1.0, state[ST_Q + 1], pb, dt)
    w0 = min(max(w0, lo0), _bound_of(prm, 0, 1.0, state[ST_Q], pa, dt))
    w1 = min(max(w1, -_bound_of(prm, 1, -1.0, state[ST_Q + 1], pb, dt)), hi1)
    lo2, hi2 = -_bound_of(prm, 2, -1.0, state[ST_Q + 2], pg, dt), _bound_of(prm, 2, 1.0, state[ST_Q + 2], pg, dt)
    w2 = min(max(w2, lo2), hi2)
    bc = _braking_speed(prm[PRM_ALIM], prm[PRM_C_MAX] - (state[ST_Q] - state[ST_Q + 1] + pa - pb), dt)
    excess = w0 - w1 - bc
    if excess > 0.0:
        down = min(excess, w0 - lo0)
        w0 -= down
        w1 += min(excess - down, hi1 - w1)
    v[0] = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    v[1] = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    v[2] = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2


@helper
def _scale_of_part(Ji, prm, state, f0, f1, f2, p0, p1, p2, ee, f_val, out):
    """The closest mode's avoidance share s_a in [0, 1]: step 1's factor for the avoidance's part
    ``f`` (3 scalars) alone -- every actuator's speed limit and braking curve towards where f
    drives it, c = a - b rising within its braking curve to c_max and, towards the singularity
    (c rising; on this rig r is a function of c), the singularity factor ``f_val`` -- with the
    EE limits' share of the deceleration taken for f itself (scale-invariant: where the operator
    commands nothing, the scale mode's rules on the same command; its singularity rule asks the
    probe one step ahead instead of c's rise, and the evasion may follow). Writes out's OUT_AV_*
    fields (the actuator that set it, -1 for the row; why; towards which end)."""
    dt = prm[PRM_DT]
    out[OUT_AV_ACT] = -1.0
    out[OUT_AV_WHY] = LIMIT_NONE
    out[OUT_AV_SIDE] = 0.0
    mf = max(abs(f0) / prm[PRM_EE_ALIM], abs(f1) / prm[PRM_EE_ALIM + 1], abs(f2) / prm[PRM_EE_ALIM + 2]) / ee
    s = 1.0
    wcf = _row(Ji, 0, f0, f1, f2) - _row(Ji, 1, f0, f1, f2)
    if wcf > 0.0:
        if f_val < 1.0:
            s = f_val
            out[OUT_AV_WHY] = LIMIT_SINGULAR
            out[OUT_AV_SIDE] = 1.0
        allowed = _c_allowed(prm, state, Ji, p0, p1, p2, wcf, mf)
        if wcf * s > allowed:
            s = allowed / wcf
            out[OUT_AV_WHY] = LIMIT_SINGULAR
            out[OUT_AV_SIDE] = 1.0
    for j in range(3):
        w = _row(Ji, j, f0, f1, f2)
        aw = abs(w)
        if aw == 0.0:
            continue
        side = 1.0 if w > 0.0 else -1.0
        if aw * s > prm[PRM_VLIM + j]:
            s = prm[PRM_VLIM + j] / aw
            out[OUT_AV_ACT] = j
            out[OUT_AV_WHY] = LIMIT_SPEED
            out[OUT_AV_SIDE] = side
        d = prm[PRM_HI + j] - side * (state[ST_Q + j] + _row(Ji, j, p0, p1, p2))
        a_stop = prm[PRM_ALIM + j] if mf * prm[PRM_ALIM + j] <= aw else aw / mf
        allowed = _braking_speed(a_stop, d, dt)
        if aw * s > allowed:
            s = allowed / aw
            out[OUT_AV_ACT] = j
            out[OUT_AV_WHY] = LIMIT_POSITION
            out[OUT_AV_SIDE] = side
    return max(0.0, s)


@kernel
def _closest_target(J, Ji, v, vf, bf, grad, prm, state, out, p0, p1, p2, m, f_sing, wc, eq1, ee, f_val):
    """The closest mode's step 1 (module doc): ``v`` = u + bf vf [m/s, m/s, rad/s] (the operator's
    part u, eq. (1)'s factor ``bf`` on the avoidance's part ``vf``) replaced in place by the
    target: the feasible command closest to t = u + s_a bf vf (s_a: :func:`_scale_of_part`, the
    avoidance keeps its direction) under each actuator's speed limit and braking curve in both
    directions, eq. (1) by direction on the operator's share, no actuator faster than v asks of
    it, and the row of c = a - b; then, where a hand is near (``grad`` (3,): the critical pair's
    clearance per unit actuator velocity, zero without hands) and that command opens the
    clearance more slowly than the avoidance asks, the closest command that opens it at
    d_req = min(d'(v), d'(vf), EVADE_SHARE d'_max) (evasion, module doc). ``m`` [s] is replaced
    by the EE limits' share of the deceleration for t, ``f_sing`` the singularity rule's factor for v (1: not towards
    it), ``wc`` [m/s] the rise of c that v asks, ``eq1`` (3,) eq. (1)'s factors, ``ee`` the EE
    limits' factor of r, ``f_val`` the singularity factor at this r. Writes out's fields (the
    operator's: the first actuator at a bound, else the row: LIMIT_SINGULAR; the avoidance's
    OUT_AV_*, OUT_EVADE, OUT_PART) and returns the share of v that passed, t.W v / v.W v in
    [0, 1] (1: v passed whole)."""
    dt = prm[PRM_DT]
    a0, a1, a2 = bf * vf[0], bf * vf[1], bf * vf[2]
    s_a = _scale_of_part(Ji, prm, state, a0, a1, a2, p0, p1, p2, ee, f_val, out)
    out[OUT_AV_SHARE] = s_a
    if out[OUT_AV_WHY] == LIMIT_POSITION or out[OUT_AV_WHY] == LIMIT_SINGULAR:
        out[OUT_AWAY] = _away_axis(Ji, int(out[OUT_AV_ACT]), out[OUT_AV_SIDE])
    u0, u1, u2 = v[0] - a0, v[1] - a1, v[2] - a2  # the operator's part
    # the braking curves' deceleration share (step 1's rule) for the target t = u + s_a a, not v:
    # where the operator commands nothing, t = s_a v and the bounds are the scale mode's at s_a
    m = max(abs(u0 + s_a * a0) / prm[PRM_EE_ALIM], abs(u1 + s_a * a1) / prm[PRM_EE_ALIM + 1],
            abs(u2 + s_a * a2) / prm[PRM_EE_ALIM + 2]) / ee  # fmt: skip
    lo0, lo1, lo2, hi0, hi1, hi2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for j in range(3):
        q = state[ST_Q + j] + _row(Ji, j, p0, p1, p2)  # where actuator j will be, past the filter
        up = _curve_bound(prm[PRM_ALIM + j], prm[PRM_HI + j] - q, m, dt)
        dn = _curve_bound(prm[PRM_ALIM + j], prm[PRM_HI + j] + q, m, dt)
        w = _row(Ji, j, v[0], v[1], v[2])
        wu = _row(Ji, j, u0, u1, u2)
        wa = s_a * _row(Ji, j, a0, a1, a2)
        # eq. (1) by direction on the operator's share (the avoidance's carries b_Pi whole)
        if state[ST_Q + j] >= 0.0 and wu > 0.0:
            up = min(up, _eq1_bound(eq1[j], wu, up) + max(wa, 0.0))
        elif state[ST_Q + j] < 0.0 and wu < 0.0:
            dn = min(dn, _eq1_bound(eq1[j], -wu, dn) + max(-wa, 0.0))
        vl = prm[PRM_VLIM + j]
        # no actuator faster than v asks of it, either way (module doc: no take-over)
        up, dn = min(up, abs(w)), min(dn, abs(w))
        hi_j, lo_j = min(vl, up), -min(vl, dn)
        # past a hard bound (the estimate creeps there while the command slides along the bound's
        # face and J changes under the filter's and shaper's delay): back at 1 / BACK_S
        if prm[PRM_HI + j] - q < 0.0:
            hi_j = max(-vl, (prm[PRM_HI + j] - q) / BACK_S)
            lo_j = min(lo_j, hi_j)
        elif prm[PRM_HI + j] + q < 0.0:
            lo_j = min(vl, -(prm[PRM_HI + j] + q) / BACK_S)
            hi_j = max(hi_j, lo_j)
        if j == 0:
            hi0, lo0 = hi_j, lo_j
        elif j == 1:
            hi1, lo1 = hi_j, lo_j
        else:
            hi2, lo2 = hi_j, lo_j
    dc = prm[PRM_C_MAX] - (state[ST_Q] - state[ST_Q + 1] + _row(Ji, 0, p0, p1, p2) - _row(Ji, 1, p0, p1, p2))
    c_hi = _curve_bound(prm[PRM_ALIM], dc, m, dt)
    if f_sing < 1.0:  # towards the singularity: c may rise by at most f of what v asks
        c_hi = min(c_hi, f_sing * max(wc, 0.0))
    c_hi = max(c_hi, lo0 - hi1)  # the row never empties the box (a pulled back up, b down)
    g0, g1, g2 = 1.0 / (CL.V_FULL[0] ** 2), 1.0 / (CL.V_FULL[1] ** 2), 1.0 / (CL.V_FULL[2] ** 2)  # W
    vv = g0 * v[0] * v[0] + g1 * v[1] * v[1] + g2 * v[2] * v[2]
    v0, v1, v2 = v[0], v[1], v[2]
    v[0], v[1], v[2] = u0 + s_a * a0, u1 + s_a * a1, u2 + s_a * a2  # t
    code = CL.closest_command(J, Ji, v, lo0, lo1, lo2, hi0, hi1, hi2, c_hi)
    t0, t1, t2 = v[0], v[1], v[2]  # the closest command to t
    out[OUT_EVADE] = EVADE_NONE
    n0, n1, n2 = grad[0], grad[1], grad[2]
    if n0 != 0.0 or n1 != 0.0 or n2 != 0.0:
        rate_f = _dot_w(Ji, n0, n1, n2, vf[0], vf[1], vf[2])  # the clearance rate the push asks (unbraked)
        if rate_f > 0.0:
            # near the stretch limit the evasion must also take the arm out of it: c falls at
            # (1 - f) EVADE_UNSTRETCH (f the singularity factor). Measured: an evasion along the
            # stretch limit at r ~ 0.35 (pivot-vs-repulsive) rang the flexible inversion's slider a
            # to 1.02 m/s; asking 0.02 m/s of c instead chattered on the limit with the operator
            # driving +x beside a hand on the rail's side (a' 1.03 m/s); 0.005 m/s did neither
            if f_val < 1.0:
                c_hi = max(min(c_hi, -(1.0 - f_val) * EVADE_UNSTRETCH), lo0 - hi1)
            best = CL.best_clearance_rate(n0, n1, n2, lo0, lo1, lo2, hi0, hi1, hi2, c_hi)
            d_req = min(_dot_w(Ji, n0, n1, n2, v0, v1, v2), rate_f, EVADE_SHARE * best)
            if best <= 0.0:  # no direction opens the clearance: hold still, unless t keeps it
                out[OUT_EVADE] = EVADE_PINNED
                if _dot_w(Ji, n0, n1, n2, t0, t1, t2) < 0.0:
                    v[0], v[1], v[2] = 0.0, 0.0, 0.0
                    code = -1
            elif _dot_w(Ji, n0, n1, n2, t0, t1, t2) < d_req:
                c2 = CL.closest_with_clearance(J, Ji, v, lo0, lo1, lo2, hi0, hi1, hi2, c_hi, n0, n1, n2, d_req, True)
                if c2 >= 0:
                    code = c2
                    out[OUT_EVADE] = EVADE_MOVING
                    _within_full_stick(v, t0, t1, t2)
    # what the avoidance got of the target: its scaled part and the evasion (controller.control.windup)
    out[OUT_PART] = s_a * a0 + v[0] - t0
    out[OUT_PART + 1] = s_a * a1 + v[1] - t1
    out[OUT_PART + 2] = s_a * a2 + v[2] - t2
    out[OUT_SCALE_ACT] = -1.0
    out[OUT_SCALE_WHY] = LIMIT_SINGULAR if code >= 0 and (code % CL.CLEAR_ACTIVE) >= CL.ROW_ACTIVE else LIMIT_NONE
    for j in range(3):
        st = (code // (3**j)) % 3 if code >= 0 else CL.FREE
        if st != CL.FREE:  # at its bound: the braking curve (position) or the speed limit
            if j == 0:
                bound = -lo0 if st == CL.LOWER else hi0
            elif j == 1:
                bound = -lo1 if st == CL.LOWER else hi1
            else:
                bound = -lo2 if st == CL.LOWER else hi2
            out[OUT_SCALE_ACT] = j
            out[OUT_SCALE_WHY] = LIMIT_POSITION if bound < prm[PRM_VLIM + j] else LIMIT_SPEED
            break
    if (code < 0 and s_a >= 1.0) or not vv > 0.0:
        return 1.0
    share = (g0 * v[0] * v0 + g1 * v[1] * v1 + g2 * v[2] * v2) / vv
    return min(1.0, max(0.0, share))


@kernel
def _box_step(Ji, v, prm, state, out, e0, e1, e2, up0, up1, up2, dn0, dn1, dn2, waive):
    """The rate step's box (:func:`feasible_command`): ``v`` = the last command (state) plus
    the change (e0, e1, e2) [m/s, m/s, rad/s], each EE component's share of it by
    :func:`_ee_share` (speeding up at most up_k, slowing down at most dn_k, 0: unbounded), then
    one factor for the actuators' acceleration limits (unless ``waive``). Writes
    out[OUT_RATE_ACT] and returns the smallest share any component got."""
    mu = 1.0
    f0 = _ee_share(state[0], e0, up0, dn0)
    f1 = _ee_share(state[1], e1, up1, dn1)
    f2 = _ee_share(state[2], e2, up2, dn2)
    out[OUT_RATE_ACT] = -1.0
    if f0 < mu:
        mu = f0
        out[OUT_RATE_ACT] = 3.0  # an EE component: x, y, theta
    if f1 < mu:
        mu = f1
        out[OUT_RATE_ACT] = 4.0
    if f2 < mu:
        mu = f2
        out[OUT_RATE_ACT] = 5.0
    e0, e1, e2 = f0 * e0, f1 * e1, f2 * e2
    # then the actuators: one factor on that step (their limits couple the components)
    k = 1.0
    for j in range(3):
        dw = abs(_row(Ji, j, e0, e1, e2))
        step = prm[PRM_ALIM + j] * prm[PRM_DT]
        if dw * k > step and not waive:
            k = step / dw
            if k < mu:  # the actuator limits more than any EE component
                out[OUT_RATE_ACT] = j
    v[0] = state[0] + k * e0
    v[1] = state[1] + k * e1
    v[2] = state[2] + k * e2
    return mu * k  # the smallest share of its change any component got


@helper
def _within_full_stick(v, t0, t1, t2):
    """The evasion ``v`` [m/s, m/s, rad/s] moved in place back along the segment to the target
    (t0, t1, t2) until no EE component exceeds a full stick (CL.V_FULL) or the target's own
    magnitude, whichever is larger: the segment's point t + lam (v - t) with the largest lam in
    [0, 1] that the triangle inequality guarantees (|t_k| + lam |v_k - t_k| <= cap_k). Both
    ends lie in the stage's actuator box, so every point between does (module doc)."""
    lam = 1.0
    for d in range(3):
        td = t0 if d == 0 else (t1 if d == 1 else t2)
        cap = max(abs(td), CL.V_FULL[d])
        if abs(v[d]) > cap:
            lam = min(lam, (cap - abs(td)) / abs(v[d] - td))
    if lam < 1.0:
        v[0], v[1], v[2] = t0 + lam * (v[0] - t0), t1 + lam * (v[1] - t1), t2 + lam * (v[2] - t2)


@helper
def _away_axis(Ji, j, side):
    """The EE axis k (signed k + 1: 1 x, 2 y, 3 theta) along which a full stick (V_FULL) moves
    actuator j (j < 0: c = a - b) away from its range end on ``side`` (+1/-1) fastest."""
    best, axis = 0.0, 0.0
    for k in range(3):
        g = (Ji[j, k] if j >= 0 else Ji[0, k] - Ji[1, k]) * CL.V_FULL[k]
        if abs(g) > best:
            best = abs(g)
            axis = (k + 1.0) * (-side if g > 0.0 else side)
    return axis


@helper
def _dot_w(Ji, n0, n1, n2, x0, x1, x2):
    """n . (Ji x): the clearance rate [m/s] of the EE command x for the gradient n (actuator space)."""
    return n0 * _row(Ji, 0, x0, x1, x2) + n1 * _row(Ji, 1, x0, x1, x2) + n2 * _row(Ji, 2, x0, x1, x2)


def feasibility_row(
    v_lim: np.ndarray,
    a_lim: np.ndarray,
    hi: np.ndarray,
    filter_Ad: np.ndarray,
    dt_s: float,
    enabled: bool,
    det0: float = 1.0,
    ee_a_lim: np.ndarray | None = None,
    c_max: float = math.inf,
    mode: str = "scale",
) -> np.ndarray:
    """The ``prm`` row of :func:`feasible_command` (validated: finite, positive); ``filter_Ad``:
    the 30 Hz filter's discrete state matrix (:class:`controller.control.filters.LowPass2`);
    ``det0``: det J_ef at the middle pose (the singularity measure's unit); ``ee_a_lim``: the EE
    acceleration limits (default: none); ``c_max``: the stretch limit of a - b [m] (default: none,
    :func:`stretch_limit`); ``mode``: step 1's form, "scale" (one factor) or "closest" (the
    closest feasible command, module doc)."""
    if mode not in MODES:
        raise ValueError(f"feasibility mode must be one of {MODES}, got {mode!r}")
    ee = np.full(3, np.inf) if ee_a_lim is None else np.asarray(ee_a_lim, dtype=float).reshape(3)
    if not np.all(ee > 0):
        raise ValueError(f"EE acceleration limits must be positive, got {ee}")
    v_lim, a_lim, hi = (np.asarray(x, dtype=float).reshape(3) for x in (v_lim, a_lim, hi))
    if not (np.all(np.isfinite(np.concatenate([v_lim, a_lim, hi]))) and np.all(v_lim > 0) and np.all(a_lim > 0)):
        raise ValueError(f"feasibility limits must be finite and positive: v {v_lim}, a {a_lim}, hi {hi}")
    if not (np.all(hi > 0) and dt_s > 0 and np.isfinite(dt_s)):
        raise ValueError(f"feasibility bounds must be positive: hi {hi}, dt {dt_s}")
    if not (math.isfinite(det0) and det0 != 0.0):
        raise ValueError(f"det J_ef at the middle pose must be finite and non-zero, got {det0}")
    pull = dt_s / PULL_TIME_S
    tail = [dt_s, 1.0 if enabled else 0.0, pull, det0, R_SLOW, R_STOP, PROBE_STEP]
    if not c_max > 0.0:
        raise ValueError(f"the stretch limit c_max must be positive, got {c_max}")
    return np.concatenate([v_lim, a_lim, hi, pending_row(filter_Ad, dt_s), tail, ee, [c_max, MODES.index(mode)]])


def stretch_limit(r_of_c, r_stop: float = R_STOP, c_hi: float = 0.5) -> float:
    """The c = a - b [m] at which r = det J_ef / det J_ef(middle) falls to ``r_stop``, by
    bisection of ``r_of_c`` (r at a = c/2, b = -c/2; r(0) = 1, falling with c; a loop that does
    not close counts as r = 0) over [0, ``c_hi``]; inf if r stays above ``r_stop`` there."""
    if r_of_c(c_hi) > r_stop:
        return math.inf
    lo, hi = 0.0, c_hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if r_of_c(mid) > r_stop:
            lo = mid
        else:
            hi = mid
    return lo


def pending_row(Ad: np.ndarray, dt_s: float) -> np.ndarray:
    """c (2,) with c . x the travel of y_d still to come from the filter state x = (y, y') with no
    more input: dt (y + sum_k>=1 C Ad^k x), C = (1, 0), the geometric sum C Ad (I - Ad)^-1 (the
    filter is stable: every eigenvalue of Ad inside the unit circle)."""
    Ad = np.asarray(Ad, dtype=float)
    if not np.all(np.abs(np.linalg.eigvals(Ad)) < 1.0):
        raise ValueError("the filter must be stable (|eig(Ad)| < 1)")
    g = (Ad @ np.linalg.inv(np.eye(2) - Ad))[0]
    return dt_s * (np.array([1.0, 0.0]) + g)


# obstacle-stop row (float64, OBST_SIZE): stopped (1/0), stop clearance [m], resume clearance [m],
# approach speed [m/s]
OBST_STOPPED, OBST_STOP, OBST_RESUME, OBST_SPEED, OBST_SIZE = 0, 1, 2, 3, 4


@helper
def obstacle_hold(obst, n_obs, d_filt, dd_filt):
    """The controlled stop for an obstacle the robot cannot escape (module doc of
    :mod:`controller.control.status`): True while the command must be zero.

    Stops when the filtered critical clearance ``d_filt`` [m] is below the stop clearance and
    still shrinking faster than the approach speed (``dd_filt`` [m/s], the 12 Hz filter's own
    derivative: the avoidance is not winning -- a pinch, a hand faster than v_max, a hand pushing
    towards a range end); resumes by itself once the clearance grows again (the hand recedes)
    or exceeds the resume clearance. Without hands it never holds."""
    stopped = obst[OBST_STOPPED] > 0.0
    if n_obs == 0 or not math.isfinite(d_filt):
        stopped = False
    elif not stopped:
        stopped = d_filt < obst[OBST_STOP] and dd_filt < -obst[OBST_SPEED]
    elif d_filt > obst[OBST_RESUME] or dd_filt > obst[OBST_SPEED]:
        stopped = False
    obst[OBST_STOPPED] = 1.0 if stopped else 0.0
    return stopped
