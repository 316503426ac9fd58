"""The closest feasible command (controller.control.closest): the exact QP against scipy, its
KKT conditions, a feasible command passing unchanged, and the "pushed into a bound" case; then
the feasibility stage's closest mode (controller.control.feasibility, prm PRM_MODE): the same
output as the scale mode wherever that passes the command whole, the other directions kept
where one actuator is pinned at its bound, and a command swept across a bound shaped within
the rate limits (no jump).

Units: EE velocities [m/s, m/s, rad/s] (inertial frame), actuator velocities [m/s, m/s, rad/s].
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from controller.control import closest as CL
from controller.control import feasibility as F
from controller.control.filters import LowPass2

W = np.diag(1.0 / np.array(CL.V_FULL) ** 2)
J0 = np.array([[0.20, 0.05, 0.01], [-0.15, 0.17, 0.02], [0.4, -0.3, 1.1]])  # coupled, like J_ef


def problem(rng):
    """A random problem: J near J0 (condition ~1-30), bounds lo <= 0 <= hi (some zero: an
    actuator at its bound), c_hi >= 0, and a desired v of up to twice full stick."""
    J = J0 + 0.1 * rng.standard_normal((3, 3))
    while abs(np.linalg.det(J)) < 1e-3:
        J = J0 + 0.1 * rng.standard_normal((3, 3))
    lo = -rng.uniform(0.0, 0.8, 3) * (rng.random(3) > 0.15)
    hi = rng.uniform(0.0, 0.8, 3) * (rng.random(3) > 0.15)
    c_hi = rng.uniform(0.0, 0.5) * (rng.random() > 0.2)
    v = rng.uniform(-2.0, 2.0, 3) * np.array(CL.V_FULL)
    return J, lo, hi, c_hi, v


def solve(J, lo, hi, c_hi, v):
    u = v.copy()
    code = CL.closest_command(J, np.linalg.inv(J), u, *lo, *hi, c_hi)
    return u, code


def constraints(J, lo, hi, c_hi):
    """A w <= b with w = J^-1 u: rows hi, -lo, the stretch row."""
    Ji = np.linalg.inv(J)
    A = np.vstack([Ji, -Ji, Ji[0] - Ji[1]])
    return A, np.concatenate([hi, -lo, [c_hi]])


def _slsqp(v, A, b):
    """SLSQP on the same problem in shares of full stick x = u / f (cost |x - v / f|^2; SLSQP's
    line search failed on the unscaled one); returns its result with ``x`` back in EE units."""
    f = np.array(CL.V_FULL)
    xv, Af = v / f, A * f
    res = minimize(lambda x: (x - xv) @ (x - xv), np.zeros(3), jac=lambda x: 2 * (x - xv),
                   constraints=[{"type": "ineq", "fun": lambda x: b - Af @ x, "jac": lambda x: -Af}],
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 500})  # fmt: skip
    res.x = res.x * f
    res.fun = float((res.x - v) @ W @ (res.x - v))
    return res


def test_the_best_clearance_rate_is_the_linear_programmes_optimum():
    """best_clearance_rate against scipy's linprog on 300 random boxes with the stretch row (the
    optimum is a vertex of a polytope on 3 unknowns: exact to rounding, 1e-12 m/s)."""
    from scipy.optimize import linprog

    rng = np.random.default_rng(261)
    for _ in range(300):
        _, lo, hi, c_hi, _ = problem(rng)
        n = rng.standard_normal(3)
        ours = CL.best_clearance_rate(*n, *lo, *hi, c_hi)
        res = linprog(-n, A_ub=[[1.0, -1.0, 0.0]], b_ub=[c_hi], bounds=list(zip(lo, hi, strict=True)), method="highs")
        assert res.status == 0, res.message
        assert ours == pytest.approx(-res.fun, abs=1e-12)


def test_the_clearance_row_gives_the_closest_command_that_opens_the_clearance():
    """closest_with_clearance on 300 random problems whose closest command opens the clearance
    n . w more slowly than d_req (a fraction of the best rate the bounds allow): the result
    meets every bound and n . w >= d_req, and is SLSQP's optimum of the problem with that row
    (tolerances as test_against_scipy_on_random_problems)."""
    rng = np.random.default_rng(262)
    tried = 0
    while tried < 300:
        J, lo, hi, c_hi, v = problem(rng)
        n = rng.standard_normal(3)
        u0, _ = solve(J, lo, hi, c_hi, v)
        Ji = np.linalg.inv(J)
        best = CL.best_clearance_rate(*n, *lo, *hi, c_hi)
        d_req = rng.uniform(0.1, 0.9) * best
        if not (best > 1e-6 and n @ (Ji @ u0) < d_req - 1e-6):
            continue
        tried += 1
        u = v.copy()
        code = CL.closest_with_clearance(J, Ji, u, *lo, *hi, c_hi, *n, d_req, True)
        assert code >= CL.CLEAR_ACTIVE
        A, b = constraints(J, lo, hi, c_hi)
        assert np.all(A @ u <= b + 1e-9) and n @ (Ji @ u) >= d_req - CL.CLEAR_TOL
        A, b = np.vstack([A, -n @ Ji]), np.append(b, -d_req)
        res = _slsqp(v, A, b)
        assert res.success, res.message
        assert (u - v) @ W @ (u - v) <= res.fun * (1 + 1e-9) + 1e-12
        np.testing.assert_allclose(u / CL.V_FULL, res.x / CL.V_FULL, atol=2e-5)


def test_against_scipy_on_random_problems():
    """300 random problems: the same optimum as SLSQP (started at 0, feasible). Tolerance: SLSQP
    stops at ftol 1e-12 on a cost ~1 (shares of full stick, squared), so its u is within
    ~sqrt(1e-12) ~ 1e-6 of the optimum in W's norm; the QP is exact to rounding (~1e-13). The
    cost must never be worse than SLSQP's (1e-9 relative) and the command agree to 2e-5 of full
    stick (measured: SLSQP's cost is up to ~1e-6 relative above the exact one)."""
    rng = np.random.default_rng(26)
    for _ in range(300):
        J, lo, hi, c_hi, v = problem(rng)
        u, _ = solve(J, lo, hi, c_hi, v)
        A, b = constraints(J, lo, hi, c_hi)
        assert np.all(A @ u <= b + 1e-9)
        res = _slsqp(v, A, b)
        assert res.success, res.message
        ours, theirs = (u - v) @ W @ (u - v), res.fun
        assert ours <= theirs * (1 + 1e-9) + 1e-12
        np.testing.assert_allclose(u / CL.V_FULL, res.x / CL.V_FULL, atol=2e-5)


def test_kkt_conditions():
    """At the solution: 2 W (u - v) + A^T lam = 0 with lam >= 0 on the active rows only
    (lam by non-negative least squares on the active rows; residual ~ rounding)."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(7)
    for _ in range(300):
        J, lo, hi, c_hi, v = problem(rng)
        u, code = solve(J, lo, hi, c_hi, v)
        A, b = constraints(J, lo, hi, c_hi)
        slack = b - A @ u
        assert np.all(slack >= -1e-9)
        active = slack <= 1e-9
        grad = 2 * W @ (u - v)
        if not active.any():
            assert code == -1 and np.allclose(grad, 0.0, atol=1e-12)
            continue
        lam, resid = nnls(A[active].T, -grad)
        assert resid <= 1e-7 * max(1.0, np.linalg.norm(grad)), (resid, code)


def test_a_feasible_command_passes_bit_for_bit():
    rng = np.random.default_rng(3)
    for _ in range(200):
        J, lo, hi, c_hi, _ = problem(rng)
        lo, hi, c_hi = lo - 0.5, hi + 0.5, c_hi + 0.5  # room on every side
        w = rng.uniform(-0.4, 0.4, 3)
        w[1] = max(w[1], w[0] - c_hi + 0.01)  # meets the row (not on it: rounding)
        v = J @ w
        u, code = solve(J, lo, hi, c_hi, v)
        assert code == -1
        assert np.array_equal(u, v)


def test_pushed_into_a_bound_drops_only_that_part():
    """Slider a at its lower bound (lo_a = 0: it may not move further in -a): a command whose
    a-part points into the bound keeps w_a = 0 and the rest of the command as close as W allows;
    the other actuators' velocities are those of the unconstrained optimum on w_a = 0. The scale
    mode's single factor would be 0 here (any s > 0 moves a into its bound)."""
    J = J0.copy()
    Ji = np.linalg.inv(J)
    w_v = np.array([-0.2, 0.3, 0.5])  # a into its bound; b and gamma free to move
    v = J @ w_v
    lo, hi = np.array([0.0, -0.75, -4.5]), np.array([0.75, 0.75, 4.5])
    u, code = solve(J, lo, hi, 1.0, v)
    w = Ji @ u
    assert code == CL.LOWER  # a at its lower bound, nothing else active
    assert abs(w[0]) <= 1e-12
    # the closest point on the plane w_a = 0: minimise over (w_b, w_gamma) by least squares
    L = np.linalg.cholesky(W).T
    M = L @ J[:, 1:]
    z, *_ = np.linalg.lstsq(M, L @ v, rcond=None)
    np.testing.assert_allclose(w[1:], z, atol=1e-12)
    assert np.linalg.norm(u) > 0.5 * np.linalg.norm(v)  # most of the command passes
    # and a command pointing out of the bound passes whole
    v_out = J @ np.array([0.2, 0.3, 0.5])
    u_out, code_out = solve(J, lo, hi, 1.0, v_out)
    assert code_out == -1 and np.array_equal(u_out, v_out)


@pytest.mark.parametrize("k", [0, 1, 2])
def test_zero_bounds_everywhere_give_zero(k):
    """All bounds zero: the only feasible command is 0 (every actuator pinned)."""
    v = np.zeros(3)
    v[k] = CL.V_FULL[k]
    u, _ = solve(J0, np.zeros(3), np.zeros(3), 0.0, v)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)


# --- the stage's closest mode -------------------------------------------------------------------
DT = 1e-3
_NO_PART = np.zeros(3)  # no avoidance part, no hand (the closest mode's extra inputs)
V_LIM = np.array([0.75, 0.75, 4.5])
A_LIM = np.array([6.0, 6.0, 36.0])
HI = np.array([0.18, 0.11, 1.5])


class Rig:
    """Stage -> 30 Hz filter -> rigid actuators (explicit Euler), constant J = J0 (as in
    test_feasibility.py, without the input shaper: the rigid inversion's path)."""

    def __init__(self, mode, q0=(0.0, 0.0, 0.0)):
        self.filt = LowPass2(30.0, DT)
        self.prm = F.feasibility_row(V_LIM, A_LIM, HI, self.filt.Ad, DT, True, np.linalg.det(J0), mode=mode)
        self.state = np.zeros(F.STATE_SIZE)
        self.Ji, self.out, self.held = np.zeros((3, 3)), np.zeros(F.OUT_SIZE), np.zeros(3)
        self.q = np.array(q0, dtype=float)
        self.state[F.ST_Q : F.ST_Q + 3] = self.q
        self.w = np.zeros(3)

    def step(self, v_cmd):
        v = np.array(v_cmd, dtype=float)
        F.feasible_command(J0, self.q, v, self.filt.x, self.prm, self.state, self.Ji,
                            self.out, np.inf, self.held, np.ones(3), _NO_PART, 1.0, _NO_PART)
        self.q = self.q + DT * self.w
        vf, _ = self.filt.step(v.copy())
        self.w = np.linalg.solve(J0, vf)
        return v


def test_the_mode_is_in_the_row():
    assert F.feasibility_row(V_LIM, A_LIM, HI, LowPass2(30.0, DT).Ad, DT, True)[F.PRM_MODE] == F.MODE_SCALE
    assert Rig("closest").prm[F.PRM_MODE] == F.MODE_CLOSEST
    with pytest.raises(ValueError, match="mode"):
        F.feasibility_row(V_LIM, A_LIM, HI, LowPass2(30.0, DT).Ad, DT, True, mode="nearest")


def test_closest_mode_equals_scale_mode_where_the_command_is_feasible():
    """Random smooth commands well inside every limit, 2 s: both modes give the same output
    bit for bit, period by period (the closest mode returns v itself, the rate stage is shared)."""
    rng = np.random.default_rng(11)
    a, b = Rig("scale"), Rig("closest")
    t = np.arange(2000) * DT
    amp, freq, phase = rng.uniform(0.0, 0.02, 3), rng.uniform(0.2, 1.0, 3), rng.uniform(0, 2 * np.pi, 3)
    for tk in t:
        v = amp * np.sin(2 * np.pi * freq * tk + phase) * np.array([1.0, 1.0, 5.0])
        va, vb = a.step(v), b.step(v)
        assert np.array_equal(va, vb)
        assert a.out[F.OUT_SCALE] == 1.0 and b.out[F.OUT_SCALE] == 1.0
    assert np.array_equal(a.state, b.state)


def _pinned_run(mode, w_des, seconds=1.5):
    """Slider a 1 mm inside its lower hard bound (at rest), the command's actuator velocity
    ``w_des`` held: the stage's outputs (n, 3) and actuator positions (n, 3)."""
    rig = Rig(mode, q0=(-HI[0] + 1e-3, 0.0, 0.0))
    v = J0 @ np.asarray(w_des, dtype=float)
    outs, qs = [], []
    for _ in range(int(seconds / DT)):
        outs.append(rig.step(v))
        qs.append(rig.q.copy())
    return np.array(outs), np.array(qs), rig


def test_pushed_into_a_bound_the_other_actuators_still_move():
    """The issue's freeze: a command whose a-part drives slider a into its bound. The scale mode
    stops everything (factor ~0 once a is at its bound); the closest mode holds w_a at 0 and
    passes the closest command on w_a = 0 with no actuator faster than the command asks of it
    (the module's no-take-over rule: b stays at the 0.02 m/s asked, where the unbounded QP would
    have raced it to 0.12 m/s); gamma keeps moving throughout."""
    w_des = np.array([-0.2, 0.02, 0.3])
    out_s, q_s, rig_s = _pinned_run("scale", w_des)
    out_c, q_c, rig_c = _pinned_run("closest", w_des)
    assert np.all(q_s[:, 0] >= -HI[0] - 1e-12) and np.all(q_c[:, 0] >= -HI[0] - 1e-12)  # the bound holds in both
    w_s = np.linalg.solve(J0, out_s.T).T
    w_c = np.linalg.solve(J0, out_c.T).T
    assert np.max(np.abs(w_s[len(w_s) // 2 :])) < 1e-3  # scale: frozen in every direction
    assert rig_s.out[F.OUT_SCALE] < 0.05
    u = J0 @ w_des  # the QP alone at the pinned state: a's lower bound 0, each |w_j| <= |w_des_j|
    lim = np.abs(w_des)
    CL.closest_command(J0, np.linalg.inv(J0), u, 0.0, -lim[1], -lim[2], lim[0], lim[1], lim[2], 1.0)
    w_qp = np.linalg.solve(J0, u)
    assert abs(w_qp[0]) < 1e-12 and w_qp[1] == pytest.approx(0.02, abs=1e-12) and w_qp[2] > 0.2
    np.testing.assert_allclose(w_c[150:], np.tile(w_qp, (len(w_c) - 150, 1)), atol=1e-6)  # a pinned, the QP passes
    assert np.max(np.abs(w_c[100:, 0])) < 1e-9  # a stays at its bound ...
    assert np.max(np.abs(w_c[:, 1])) <= 0.02 + 1e-9  # ... b never faster than asked ...
    assert w_c[-1, 2] > 0.2 and q_c[-1, 2] - q_c[0, 2] > 0.5 * 0.3 * 1.5  # ... gamma moves on
    assert rig_c.out[F.OUT_SCALE_ACT] == 0 and rig_c.out[F.OUT_SCALE_WHY] == F.LIMIT_POSITION
    # the same command pointing out of the bound: both modes alike, whole
    out_s2, _, _ = _pinned_run("scale", w_des * [-1, 1, 1], 0.5)
    out_c2, _, _ = _pinned_run("closest", w_des * [-1, 1, 1], 0.5)
    assert np.array_equal(out_s2, out_c2)


def test_a_command_swept_across_a_bound_stays_within_the_rate_limits():
    """Slider a at its lower bound, the command's a-part swept sinusoidally into and out of it
    (0.3 m/s, 0.5 Hz) while b and gamma are commanded steadily, 4 s: in the closest mode the
    target jumps between faces, but every period's output step stays within the actuators'
    rate limits a_lim dt (J constant here, so the EE steps are bounded with them) -- b and gamma
    always, slider a except where its bound shrank under its last command and the bound wins
    (the module's rule; then a only slows down, towards its bound). No actuator passes a hard
    bound, and the robot keeps moving in gamma all along. The scale mode, for comparison, jumps
    b and gamma (measured 1.5 a_lim dt) where its last resort scales the whole step to zero."""

    def sweep(mode):
        rig = Rig(mode, q0=(-HI[0] + 1e-3, 0.0, -1.0))
        last_w = np.zeros(3)
        worst_bg, worst_a_speeding = 0.0, 0.0
        q_min, q_max = np.full(3, np.inf), np.full(3, -np.inf)
        gamma0 = rig.q[2]
        for k in range(4000):
            w_des = np.array([0.3 * np.sin(2 * np.pi * 0.5 * k * DT + np.pi), 0.01, 0.3])
            w = np.linalg.solve(J0, rig.step(J0 @ w_des))
            step = np.abs(w - last_w) / (A_LIM * DT)
            worst_bg = max(worst_bg, float(np.max(step[1:])))
            if abs(w[0]) > abs(last_w[0]) or w[0] * last_w[0] < 0.0:  # a speeding up (or reversing)
                worst_a_speeding = max(worst_a_speeding, float(step[0]))
            last_w = w
            q_min, q_max = np.minimum(q_min, rig.q), np.maximum(q_max, rig.q)
        return worst_bg, worst_a_speeding, q_min, q_max, rig.q[2] - gamma0

    worst_bg, worst_a, q_min, q_max, gamma_moved = sweep("closest")
    assert worst_bg <= 1.0 + 1e-9, worst_bg
    assert worst_a <= 1.0 + 1e-9, worst_a
    assert np.all(q_min >= -HI - 1e-12) and np.all(q_max <= HI + 1e-12)
    assert gamma_moved > 0.8 * 0.3 * 4.0
    worst_bg_scale, *_, gamma_scale = sweep("scale")
    assert worst_bg_scale > 1.2 and gamma_scale < gamma_moved  # what the closest mode removes (measured 1.5)


def test_past_a_hard_bound_the_closest_mode_drives_back():
    """Slider a 2 mm past its upper hard bound (the estimate creeps there when the command slides
    along a bound's face while J changes under the filter's delay; measured on the stick-y
    suite: 15 mm past within 5 s), the operator asking nothing: the closest mode drives it back
    towards the bound at about the excess over BACK_S and never further out; the scale mode
    only holds (its bounds are zero there)."""
    rig = Rig("closest", q0=(HI[0] + 2e-3, 0.0, 0.0))
    qs = []
    for _ in range(300):
        rig.step([0.0, 0.0, 0.0])
        qs.append(rig.q[0])
    qs = np.array(qs)
    assert np.all(qs <= HI[0] + 2e-3 + 1e-12)  # never further out
    assert qs[-1] < HI[0] + 0.5e-3  # most of the excess gone in 0.3 s (time constant BACK_S 0.1 s + the filter)
    assert qs[-1] >= HI[0] - 1e-4  # back to the bound, not beyond it into the range


def test_the_evasion_is_moved_back_towards_the_target_within_a_full_stick():
    """Random targets t (within a full stick, or beyond it) and evasions e: the result lies on
    the segment from t to e, no EE component beyond max(|t_k|, V_FULL_k), and it is e itself
    where e already is within that; where it is moved, lam is the guarantee's bound
    (|t_k| + lam |e_k - t_k| = cap_k) of the component beyond its cap that sets it."""
    rng = np.random.default_rng(26)
    full = np.array(CL.V_FULL)
    for _ in range(2000):
        t = rng.uniform(-1.5, 1.5, 3) * full
        e = t + rng.uniform(-4.0, 4.0, 3) * full
        cap = np.maximum(np.abs(t), full)
        v = e.copy()
        F._within_full_stick(v, *t)
        assert np.all(np.abs(v) <= cap * (1 + 1e-12) + 1e-15)
        d = e - t
        lam = float(np.dot(v - t, d) / np.dot(d, d))
        np.testing.assert_allclose(v, t + lam * d, atol=1e-12)  # on the segment
        assert -1e-12 <= lam <= 1.0 + 1e-12
        if np.all(np.abs(e) <= cap):
            assert np.array_equal(v, e)
        else:
            over = np.abs(e) > cap  # the components beyond their cap set lam
            assert np.isclose(np.min((cap[over] - np.abs(t[over])) / np.abs(d[over])), lam)
