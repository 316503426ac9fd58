"""The closest feasible command (issue 26, item 1): the feasibility stage's ``closest`` mode.

The scale mode of :mod:`controller.control.feasibility` shapes the EE velocity command v
[m/s, m/s, rad/s] (inertial frame) by one factor s: where one actuator may not move further
towards a bound, s = 0 stops every direction. This module finds instead the feasible command
closest to v,

    minimise (u - v)^T W (u - v)  over u (EE velocity, inertial frame [m/s, m/s, rad/s])
    subject to  lo_j <= w_j <= hi_j  (j = a, b, gamma; w = J_ef^-1 u [m/s, m/s, rad/s])
                w_a - w_b <= c_hi    (the stretch limit of c = a - b, and the singularity rule)

where the bounds lo_j <= hi_j are each actuator's speed limit and its braking curve to the hard
bound in each direction (lo_j <= 0 <= hi_j, except past a hard bound, where the stage asks for
the way back and one side crosses zero), and c_hi the braking curve of c to c_max (the
singularity rule's share folded in); the feasibility module computes them and keeps the box and
the row from excluding each other, so the problem always has a solution, and since W is
positive definite it is unique. Where v meets
every bound it is returned unchanged (bit for bit: ordinary operation is the scale mode's).

The weights W = diag(1 / v_full^2), v_full = the gamepad's full stick (0.1 m/s, 0.1 m/s,
0.5 rad/s; ``assets/gamepad.toml``): the cost is the squared error in shares of full stick per
component, so an error of 1 cm/s in x costs as much as one of 0.05 rad/s in theta -- what the
operator perceives as "the same part of my command lost". Units then cancel (the EE components
have different units; any other W would have to pick an exchange rate between m/s and rad/s).

Solved exactly in actuator space: with H = J^T W J (J = J_ef), the cost is (w - w_v)^T H
(w - w_v), w_v = J^-1 v, and the constraints are a box plus one row -- 3 unknowns, 7 linear
inequalities. The optimum is the minimiser of the cost on the affine set of its active
constraints (a linearly independent subset of them always suffices: the KKT multipliers can be
carried by one), so enumerating the candidate active sets -- each actuator free, at its lower
or at its upper bound (3^3), the row inactive or active (x 2) -- and keeping the cheapest
candidate that meets every constraint gives the optimum. For an active set A (rows a_i, values
b_i), with G = H^-1 = J^-1 W^-1 J^-T, the minimiser is w = w_v - G A^T lam, (A G A^T) lam =
A w_v - b, and its cost lam . (A w_v - b): each candidate is a k x k system (k <= 3, Cramer's
rule), a few dozen flops, and nothing allocates (scalars only). Dependent sets (the row with
both a and b fixed) are skipped. A candidate's active constraints are then set exactly (its
fixed actuators to their bounds, the row by its free actuator): the k x k solve leaves errors
of relative ~1e-16 times the condition of A G A^T on them, which near the stretch limit (G up
to ~1e2-1e3) reached 1e-10 m/s (measured in the random test). Its inactive constraints must
hold within ``TOL`` (1e-9 m/s or rad/s: four orders below any speed that matters, ten above the
rounding of a well-conditioned solve), and the chosen candidate is clipped onto the box before
u = J w.

The feasibility stage's evasion adds one row, a clearance rate n . w >= d_req
(:func:`closest_with_clearance`, index 4 of the constraint rows): asked only where the optimum
without it falls short, so only the candidates with it active are enumerated (the problem is
convex: a violated constraint is active at the optimum), at most twice the work.
"""

from __future__ import annotations

import math

from rigsim.numerics.jit import helper, kernel

V_FULL = (0.1, 0.1, 0.5)  # the gamepad's full stick [m/s, m/s, rad/s]: W = diag(1 / V_FULL^2)
TOL = 1e-9  # feasibility tolerance of a candidate [m/s or rad/s]
# ... and of the clearance row [m/s]: the box bounds set exactly move the candidate off the row's
# plane by the solve's error (measured up to 1e-7 m/s where J^-1 v is ~100x the bounds); a
# clearance opening 1 um/s slower than asked is nothing to the hand
CLEAR_TOL = 1e-6
FREE, LOWER, UPPER = 0, 1, 2  # an actuator's state in the active set code (base-3 digit j)
ROW_ACTIVE = 27  # added to the code when the stretch row is active; -1: v passed unchanged
CLEAR_ACTIVE = 54  # added to the code when the clearance row is active (closest_with_clearance)


@helper
def _gram(Ji, i, j, f0, f1, f2):
    """G_ij = sum_k Ji[i, k] Ji[j, k] f_k^2 (f = V_FULL: W^-1 = diag(f^2))."""
    return Ji[i, 0] * Ji[j, 0] * f0 * f0 + Ji[i, 1] * Ji[j, 1] * f1 * f1 + Ji[i, 2] * Ji[j, 2] * f2 * f2


@helper
def _solve3(s00, s01, s02, s11, s12, s22, r0, r1, r2, k):
    """lam (3 scalars) of the symmetric k x k system S lam = r (k = 0..3, the leading block);
    ok False if S is (numerically) singular."""
    if k == 0:
        return True, 0.0, 0.0, 0.0
    if k == 1:
        if not s00 > 0.0:
            return False, 0.0, 0.0, 0.0
        return True, r0 / s00, 0.0, 0.0
    if k == 2:
        det = s00 * s11 - s01 * s01
        if not det > 1e-12 * s00 * s11:
            return False, 0.0, 0.0, 0.0
        return True, (r0 * s11 - s01 * r1) / det, (s00 * r1 - s01 * r0) / det, 0.0
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    det = s00 * c00 + s01 * c01 + s02 * c02
    if not det > 1e-12 * s00 * s11 * s22:
        return False, 0.0, 0.0, 0.0
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    lam0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    lam1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    lam2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    return True, lam0, lam1, lam2


@helper
def _a(i, x0, x1, x2, n0, n1, n2):
    """Constraint row i (0..2: actuator i, 3: the row w_a - w_b, 4: the clearance row -n) applied to x."""
    if i == 0:
        return x0
    if i == 1:
        return x1
    if i == 2:
        return x2
    if i == 3:
        return x0 - x1
    return -(n0 * x0 + n1 * x1 + n2 * x2)


@kernel
def closest_command(J, Ji, v, lo0, lo1, lo2, hi0, hi1, hi2, c_hi):
    """Replace ``v`` (3,) [m/s, m/s, rad/s] in place by the closest feasible command (module
    doc); J = J_ef (3, 3) and Ji = J_ef^-1 at the stage's actuator estimate; the bounds on
    w = Ji u: lo_j <= hi_j [m/s or rad/s] per actuator, and w_a - w_b <= c_hi (module doc).
    Returns the active set's code (actuator j's state FREE/LOWER/UPPER as base-3 digit j, plus
    ROW_ACTIVE if the row is active), -1 if ``v`` met every bound and passed unchanged."""
    return closest_with_clearance(J, Ji, v, lo0, lo1, lo2, hi0, hi1, hi2, c_hi, 0.0, 0.0, 0.0, 0.0, False)


@kernel
def closest_with_clearance(J, Ji, v, lo0, lo1, lo2, hi0, hi1, hi2, c_hi, n0, n1, n2, d_req, clear):
    """:func:`closest_command` with, if ``clear``, one more constraint: the clearance rate
    n . w >= ``d_req`` [m/s] (n (3 scalars) a hand's clearance per unit actuator velocity: the
    feasibility module's evasion). Called only where the closest command without it falls short
    of d_req: then the row is active at the optimum (the problem is convex), so only candidates
    with it active are tried; d_req must lie below the largest rate the bounds allow
    (:func:`best_clearance_rate`). Returns as :func:`closest_command` (plus CLEAR_ACTIVE), or -2
    if no candidate met every constraint (``v`` unchanged)."""
    f0, f1, f2 = V_FULL[0], V_FULL[1], V_FULL[2]
    w0 = Ji[0, 0] * v[0] + Ji[0, 1] * v[1] + Ji[0, 2] * v[2]
    w1 = Ji[1, 0] * v[0] + Ji[1, 1] * v[1] + Ji[1, 2] * v[2]
    w2 = Ji[2, 0] * v[0] + Ji[2, 1] * v[1] + Ji[2, 2] * v[2]
    if lo0 <= w0 <= hi0 and lo1 <= w1 <= hi1 and lo2 <= w2 <= hi2 and w0 - w1 <= c_hi:
        if not clear or n0 * w0 + n1 * w1 + n2 * w2 >= d_req:
            return -1
    # G = H^-1 in actuator space, extended by the row r = e_a - e_b (index 3) and the clearance
    # row a_4 = -n (index 4: -n . w <= -d_req): M_ij = a_i G a_j
    g00, g01, g02 = _gram(Ji, 0, 0, f0, f1, f2), _gram(Ji, 0, 1, f0, f1, f2), _gram(Ji, 0, 2, f0, f1, f2)
    g11, g12, g22 = _gram(Ji, 1, 1, f0, f1, f2), _gram(Ji, 1, 2, f0, f1, f2), _gram(Ji, 2, 2, f0, f1, f2)
    g30, g31, g32 = g00 - g01, g01 - g11, g02 - g12  # (G r)_j
    g33 = g30 - g31  # r G r
    h0 = -(g00 * n0 + g01 * n1 + g02 * n2)  # (G a_4)_j
    h1 = -(g01 * n0 + g11 * n1 + g12 * n2)
    h2 = -(g02 * n0 + g12 * n1 + g22 * n2)
    h3 = h0 - h1  # r G a_4
    h4 = -(n0 * h0 + n1 * h1 + n2 * h2)  # a_4 G a_4
    best, best_code = math.inf, -2 if clear else 0
    b0, b1, b2 = w0, w1, w2
    for code in range(CLEAR_ACTIVE if clear else 0, 2 * CLEAR_ACTIVE if clear else CLEAR_ACTIVE):
        crow = code >= CLEAR_ACTIVE
        row = (code % CLEAR_ACTIVE) >= ROW_ACTIVE
        st0, st1, st2 = code % 3, (code // 3) % 3, (code // 9) % 3
        if row and (st0 != FREE and st1 != FREE or not c_hi < math.inf):
            continue  # the row and both a and b fixed: dependent; or no stretch limit
        # the active constraints in order (at most 3): indices and targets
        k = 0
        i0, i1, i2 = -1, -1, -1
        t0, t1, t2 = 0.0, 0.0, 0.0
        for j in range(5):
            if j == 4:
                if not crow:
                    continue
                tgt = -d_req
            elif j < 3:
                st = st0 if j == 0 else (st1 if j == 1 else st2)
                if st == FREE:
                    continue
                if j == 0:
                    tgt = lo0 if st == LOWER else hi0
                elif j == 1:
                    tgt = lo1 if st == LOWER else hi1
                else:
                    tgt = lo2 if st == LOWER else hi2
            else:
                if not row:
                    continue
                tgt = c_hi
            if k == 3:
                k = 4  # more than three active constraints: dependent
                break
            if k == 0:
                i0, t0 = j, tgt
            elif k == 1:
                i1, t1 = j, tgt
            elif k == 2:
                i2, t2 = j, tgt
            k += 1
        if k > 3:
            continue
        # S = A G A^T and r = A w_v - b
        s00 = _m(i0, i0, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        s01 = _m(i0, i1, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        s02 = _m(i0, i2, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        s11 = _m(i1, i1, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        s12 = _m(i1, i2, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        s22 = _m(i2, i2, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        r0 = _a(i0, w0, w1, w2, n0, n1, n2) - t0 if k > 0 else 0.0
        r1 = _a(i1, w0, w1, w2, n0, n1, n2) - t1 if k > 1 else 0.0
        r2 = _a(i2, w0, w1, w2, n0, n1, n2) - t2 if k > 2 else 0.0
        ok, l0, l1, l2 = _solve3(s00, s01, s02, s11, s12, s22, r0, r1, r2, k)
        if not ok:
            continue
        cost = l0 * r0 + l1 * r1 + l2 * r2
        if cost >= best:
            continue
        # w = w_v - G A^T lam
        x0, x1, x2 = w0, w1, w2
        for n in range(k):
            i = i0 if n == 0 else (i1 if n == 1 else i2)
            lam = l0 if n == 0 else (l1 if n == 1 else l2)
            x0 -= lam * _m(0, i, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
            x1 -= lam * _m(1, i, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
            x2 -= lam * _m(2, i, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4)
        # the active constraints exactly (the solve leaves ~1e-10 on them where G is large)
        if st0 != FREE:
            x0 = lo0 if st0 == LOWER else hi0
        if st1 != FREE:
            x1 = lo1 if st1 == LOWER else hi1
        if st2 != FREE:
            x2 = lo2 if st2 == LOWER else hi2
        if row:
            if st0 == FREE:
                x0 = x1 + c_hi
            else:
                x1 = x0 - c_hi
        if not (lo0 - TOL <= x0 <= hi0 + TOL and lo1 - TOL <= x1 <= hi1 + TOL and lo2 - TOL <= x2 <= hi2 + TOL
                and x0 - x1 <= c_hi + TOL):  # fmt: skip
            continue
        if crow and n0 * x0 + n1 * x1 + n2 * x2 < d_req - CLEAR_TOL:
            continue
        best, best_code = cost, code
        b0, b1, b2 = x0, x1, x2
    if best_code == -2:
        return -2
    # onto the box exactly (the candidate met it within TOL)
    b0, b1, b2 = min(max(b0, lo0), hi0), min(max(b1, lo1), hi1), min(max(b2, lo2), hi2)
    v[0] = J[0, 0] * b0 + J[0, 1] * b1 + J[0, 2] * b2
    v[1] = J[1, 0] * b0 + J[1, 1] * b1 + J[1, 2] * b2
    v[2] = J[2, 0] * b0 + J[2, 1] * b1 + J[2, 2] * b2
    return best_code


@helper
def _m(i, j, g00, g01, g02, g11, g12, g22, g30, g31, g32, g33, h0, h1, h2, h3, h4):
    """M_ij = a_i G a_j over the constraint rows 0..4 (module doc); 0 for an index < 0 (unused)."""
    if i < 0 or j < 0:
        return 0.0
    if i > j:
        i, j = j, i
    if j == 4:
        if i == 4:
            return h4
        if i == 3:
            return h3
        return h0 if i == 0 else (h1 if i == 1 else h2)
    if j == 3:
        if i == 3:
            return g33
        return g30 if i == 0 else (g31 if i == 1 else g32)
    if i == 0:
        return g00 if j == 0 else (g01 if j == 1 else g02)
    if i == 1:
        return g11 if j == 1 else g12
    return g22


@helper
def best_clearance_rate(n0, n1, n2, lo0, lo1, lo2, hi0, hi1, hi2, c_hi):
    """The largest clearance rate n . w [m/s] over the box lo_j <= w_j <= hi_j and the row
    w_a - w_b <= c_hi (a linear programme on 3 unknowns: gamma's part is separable; a and b's is
    a box cut by one line, whose optimum lies at one of its at most six vertices)."""
    best = -math.inf
    for k in range(8):
        if k < 4:  # the box's corners
            x0 = lo0 if k % 2 == 0 else hi0
            x1 = lo1 if k < 2 else hi1
        elif k < 6:  # where the line x0 - x1 = c_hi crosses x0 = lo0 or hi0
            x0 = lo0 if k == 4 else hi0
            x1 = x0 - c_hi
            if not lo1 <= x1 <= hi1:
                continue
        else:  # ... or x1 = lo1 or hi1
            x1 = lo1 if k == 6 else hi1
            x0 = x1 + c_hi
            if not lo0 <= x0 <= hi0:
                continue
        if x0 - x1 <= c_hi + TOL:
            best = max(best, n0 * x0 + n1 * x1)
    return best + (n2 * hi2 if n2 > 0.0 else n2 * lo2)
