"""The feasibility stage on its own: direction kept, speeds, rates and hard position bounds.

A rigid stand-in for the robot: the actuators integrate w = J^-1 v_f, with v_f the stage's output
through the very 30 Hz critically damped filter of the pipeline -- the path the bounds must
survive (controller.control.feasibility module doc).
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.control import feasibility as F
from controller.control import shaper as SH
from controller.control.filters import LowPass2

DT = 1e-3
_NO_PART = np.zeros(3)  # no avoidance part, no hand (the closest mode's extra inputs)
V_LIM = np.array([0.75, 0.75, 4.5])
A_LIM = np.array([6.0, 6.0, 36.0])
HI = np.array([0.18, 0.11, 1.5])
J = np.array([[0.20, 0.05, 0.01], [-0.15, 0.17, 0.02], [0.4, -0.3, 1.1]])  # well conditioned, coupled
RIG_MODES = ((4.95, 0.026), (9.88, 0.061))  # the flexible inversion's zero dynamics (controller.control.shaper)


class Rig:
    """Stage -> (input shaper) -> 30 Hz filter -> rigid actuators (explicit Euler, as the
    pipeline integrates y_d). ``modes``: the shaper's (frequency [Hz], damping ratio), none:
    the identity, as for the rigid inversion."""

    def __init__(self, q0=(0.0, 0.0, 0.0), enabled=True, modes=()):
        self.shp = (SH.shaper_row(list(modes), DT), np.zeros((SH.RING, 3)), np.zeros(1))
        self.held = np.zeros(3)
        self.filt = LowPass2(30.0, DT)
        self.prm = F.feasibility_row(V_LIM, A_LIM, HI, self.filt.Ad, DT, enabled, np.linalg.det(J))
        self.state = np.zeros(F.STATE_SIZE)
        self.Ji = np.zeros((3, 3))
        self.out = np.zeros(F.OUT_SIZE)
        self.q = np.array(q0, dtype=float)
        self.state[F.ST_Q : F.ST_Q + 3] = self.q  # the stage's rigid estimate starts where the robot is
        self.w = np.zeros(3)

    def step(self, v_cmd):
        v = np.array(v_cmd, dtype=float)
        prm, ring, head = self.shp
        SH.shaper_pending(ring, prm, head, DT, self.held)
        F.feasible_command(J, self.q, v, self.filt.x, self.prm, self.state, self.Ji,
                            self.out, np.inf, self.held, np.ones(3), _NO_PART, 1.0, _NO_PART)
        self.q = self.q + DT * self.w  # explicit Euler of the last period's filtered command
        shaped = v.copy()
        SH.shape_command(ring, prm, head, shaped, True)
        vf, _ = self.filt.step(shaped)
        self.w = np.linalg.solve(J, vf)
        return v


def test_the_pending_travel_is_the_filters_own():
    """c . x equals the travel y_d makes when the input stops (simulated, 2 s: the filter's
    transient is e^-w0 t with w0 ~ 290 rad/s, gone to far below rounding)."""
    filt = LowPass2(30.0, DT)
    c = F.pending_row(filt.Ad, DT)
    for _ in range(20):
        filt.step(np.array([0.3, -0.1, 0.7]))
    expected = c[0] * filt.x[0] + c[1] * filt.x[1]
    travel = DT * filt.x[0].copy()
    for _ in range(2000):
        y, _ = filt.step(np.zeros(3))
        travel += DT * y
    assert np.allclose(travel, expected, rtol=1e-12, atol=1e-15)


def test_off_passes_the_command():
    rig = Rig(enabled=False)
    v = rig.step([0.3, -0.2, 0.1])
    assert np.array_equal(v, [0.3, -0.2, 0.1]) and rig.out[F.OUT_SCALE] == 1.0


def test_a_feasible_command_passes_unchanged_once_reached():
    rig = Rig()
    cmd = np.array([0.02, 0.01, 0.0])  # |J^-1 v| ~ 0.1 m/s: far inside every limit
    for _ in range(200):
        v = rig.step(cmd)
    assert np.array_equal(v, cmd) and rig.out[F.OUT_SCALE] == 1.0 and rig.out[F.OUT_RATE] == 1.0


def test_speed_scaling_keeps_the_direction_and_the_limit():
    rig = Rig()
    cmd = np.array([0.3, 0.2, 0.5])  # asks several m/s of the sliders
    for _ in range(400):
        v = rig.step(cmd)
        w = np.linalg.solve(J, v)
        assert np.all(np.abs(w) <= V_LIM * (1 + 1e-12))
        if np.linalg.norm(v) > 0:  # direction preserved: v parallel to the command, same sense
            assert abs(np.dot(v, cmd) / (np.linalg.norm(v) * np.linalg.norm(cmd)) - 1.0) < 1e-12
        if np.any(np.abs(rig.q) > 0.5 * HI):
            break
    assert rig.out[F.OUT_SCALE] < 1.0


def test_a_reversal_is_rate_limited_in_every_actuator():
    rig = Rig()
    cmd = np.array([0.05, -0.03, 0.1])
    for _ in range(300):
        rig.step(cmd)
    w_last = np.linalg.solve(J, rig.state[:3])
    for _ in range(300):
        v = rig.step(-cmd)
        w = np.linalg.solve(J, v)
        # the rounding of the 3x3 solve and of the cofactor inverse: 1e-12 relative is ample
        assert np.all(np.abs(w - w_last) <= A_LIM * DT * (1 + 1e-9) + 1e-15)
        w_last = w
    assert np.allclose(rig.state[:3], -cmd)  # it arrives


@pytest.mark.parametrize("modes", [(), RIG_MODES], ids=["unshaped", "shaped"])
@pytest.mark.parametrize("j", [0, 1, 2])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_held_against_a_range_no_actuator_passes_its_bound(j, side, modes):
    """Full command towards each range end for 10 s: every actuator stays within hi (the bound
    the stage promises); the one pushed ends close to it (the stage does not stop early). With
    the input shaper between the stage and the filter too: the stage counts what it holds."""
    rig = Rig(modes=modes)
    target = np.zeros(3)
    target[j] = side * 10.0  # an actuator direction far beyond any limit
    cmd = J @ target  # the EE command that drives actuator j alone
    peak = np.zeros(3)
    for _ in range(10000):
        rig.step(cmd)
        peak = np.maximum(peak, np.abs(rig.q))
    # exact in exact arithmetic; 10^4 Euler sums of ~1e-17 rounding each: 1e-12 is ample
    assert np.all(peak <= HI + 1e-12), (peak - HI, HI)
    assert abs(rig.q[j]) > 0.95 * HI[j]
    assert rig.out[F.OUT_SCALE_WHY] == F.LIMIT_POSITION and rig.out[F.OUT_SCALE_ACT] == j


def test_invalid_limits_are_refused():
    with pytest.raises(ValueError):
        F.feasibility_row(np.array([0.5, np.nan, 1.0]), A_LIM, HI, LowPass2(30.0, DT).Ad, DT, True)
    with pytest.raises(ValueError):
        F.feasibility_row(V_LIM, -A_LIM, HI, LowPass2(30.0, DT).Ad, DT, True)


def test_the_singularity_measure_is_a_function_of_a_minus_b_and_the_stretch_limit_meets_r_stop(rig_cfg):
    """r = det J_ef / det J_ef(middle) at random poses equals r at (c/2, -c/2, 0), c = a - b: the
    loop A-O2-B alone stretches (J_ef = J_gripper(gamma) J_loop(a, b), and the loop's Jacobian
    depends on |AB| only). So the singularity is a range end of c, and the stage's c_max is where
    r = r_stop."""
    from controller.control import _avoid as KA
    from controller.control.avoidance import load_preset
    from controller.control.pipeline import Pipeline
    from controller.control.weights import load_default_weights

    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights())
    args = pipe.avoidance.kernel_args
    jac = np.zeros((3, 3))

    def r(q) -> float:
        assert KA.rigid_ee_jacobian(np.asarray(q, dtype=float), args[0], args[1], *args[4:], jac)
        return float(np.linalg.det(jac))

    det0 = r((0.0, 0.0, 0.0))
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.uniform(-0.18, 0.18, 2)
        if a - b > 0.17:  # beyond the singularity (c ~ 0.181): no loop closure
            continue
        g = rng.uniform(-1.4, 1.4)
        c = a - b
        assert r((a, b, g)) / det0 == pytest.approx(r((c / 2, -c / 2, 0.0)) / det0, rel=1e-9, abs=1e-12)
    c_max = pipe._feas_prm[F.PRM_C_MAX]
    assert r((c_max / 2, -c_max / 2, 0.0)) / det0 == pytest.approx(F.R_STOP, abs=1e-9)
    assert 0.1 < c_max < 0.181  # on this rig: r ~ 1 - 4.7 c
