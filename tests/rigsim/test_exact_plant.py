"""The exact-beam plant (rigsim.exact_plant) against the FFRF rig it is independent of: assembly,
locked eigenfrequencies, the issue-14 prescribed motions, element convergence, servo loops."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

pytest.importorskip("exudyn")

from rigsim.errors import ConfigError  # noqa: E402
from rigsim.exact_beam import ExactOptions, ExactRig, import_exudyn  # noqa: E402
from rigsim.exact_plant import ExactPlant  # noqa: E402
from rigsim.modal_report import locked_frequencies_hz  # noqa: E402
from rigsim.model import RobotModel  # noqa: E402
from rigsim.modes import locked_robot_fe_hz  # noqa: E402
from rigsim.plant import Setpoint, SimulatedPlant  # noqa: E402
from rigsim.simulator import RigSim, SimOptions  # noqa: E402

IDEAL = SimOptions(ideal_servos=True, noise=False)
# issue 14: from rest at the middle pose, quintic moves, 3 s: (amplitude, duration [s]) and the
# gripper error max / RMS [mm] of the linear RigSim against an independent converged exact model
MOTIONS = {
    "a": (np.array([0.10, 0.0, 0.0]), 0.6, (0.49, 0.25)),
    "gamma": (np.array([0.0, 0.0, 0.8]), 0.5, (18.9, 9.7)),
    "ab": (np.array([0.08, 0.08, 0.0]), 0.4, (5.7, 2.1)),
}


def quintic_run(plant, amp: np.ndarray, dur: float, seconds: float = 3.0) -> np.ndarray:
    """(N, 3) true gripper poses of ``plant`` driven from rest by amp * s(t / dur), s the quintic."""
    plant.reset()
    n = int(round(seconds / plant.period_s))
    out = np.empty((n, 3))
    for k in range(n):
        x = min((k + 1) * plant.period_s / dur, 1.0)
        s, sd = 10 * x**3 - 15 * x**4 + 6 * x**5, (30 * x**2 - 60 * x**3 + 30 * x**4) / dur
        plant.step(Setpoint(amp * s, amp * sd))
        out[k] = plant.true_ee_pose()
    return out


def distance_mm(p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    d = np.linalg.norm(p[:, :2] - q[:, :2], axis=1) * 1e3
    return float(d.max()), float(np.sqrt(np.mean(d**2)))


def test_it_is_a_simulated_plant_at_the_rig_md_middle_pose(rig_cfg) -> None:
    plant = ExactPlant(rig_cfg, IDEAL)
    assert isinstance(plant, SimulatedPlant)
    pose = plant.true_ee_pose()
    assert pose[:2] == pytest.approx([1.275, 0.570], abs=1e-3)  # docs/rig.md
    rig = RigSim(rig_cfg, IDEAL)  # the same assembly, to round-off: the same geometry
    assert pose == pytest.approx(rig.true_ee_pose(), abs=1e-12)
    meas = plant.receive()
    assert meas is not None and plant.receive() is None
    assert meas.encoders[3] == pytest.approx(rig.receive().encoders[3], abs=1e-12)


def test_missing_exudyn_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "exudyn", None)
    with pytest.raises(ConfigError, match=r"flexteleop\[exact\]"):
        import_exudyn()


@pytest.mark.parametrize("gamma", [0.0, 0.8])
def test_locked_frequencies_agree_with_the_ffrf_model(rig_cfg, gamma: float) -> None:
    """Small vibrations with the actuators locked: Exudyn's constrained eigenvalues of the exact
    model against the FFRF simulator model (2 + 2 modes) and, at gamma = 0, the converged FE beam."""
    rig = ExactRig(rig_cfg, np.array([0.0, 0.0, gamma]))
    w2, _ = rig.mbs.ComputeODE2Eigenvalues(ignoreAlgebraicEquations=False)
    exact_hz = np.sqrt(np.sort(np.abs(w2))[:4]) / (2 * np.pi)
    ffrf_hz = locked_frequencies_hz(RobotModel(rig_cfg, 2, 2), (0.0, 0.0, gamma))
    # the issue: within 0.5 %; the FFRF model's truncation (2 modes a link) is what differs
    assert exact_hz == pytest.approx(ffrf_hz, rel=5e-3)
    if gamma == 0.0:  # the elements' own error: below 0.5 % on the 4th mode at 32 elements on link 3
        assert exact_hz == pytest.approx(locked_robot_fe_hz(rig_cfg, 4), rel=5e-3)


def test_a_refused_setpoint_holds(rig_cfg) -> None:
    plant = ExactPlant(rig_cfg, IDEAL)
    meas = plant.step(Setpoint(np.array([0.01, 0.0, 0.0]), np.zeros(3)))  # 10 mm in 1 ms: a jump
    assert meas.status.holding and meas.status.reason.startswith("jump")
    assert meas.encoders[0] == pytest.approx(0.0, abs=1e-6)
    meas = plant.step(Setpoint(np.array([1e-4, 0.0, 0.0]), np.zeros(3)))
    assert not meas.status.holding and meas.status.rejected_setpoints == 1


def test_servo_loops_follow_a_ramp_like_rigsims(rig_cfg) -> None:
    """The rig's servo law on the exact mechanics: the encoders track a ramp of all three
    actuators as RigSim's do (same gains, same friction), and the camera delivers frames."""
    opts = SimOptions(noise=False)
    plants = [RigSim(rig_cfg, opts), ExactPlant(rig_cfg, opts)]
    amp = np.array([0.01, -0.01, 0.05])  # over 0.2 s
    enc = np.zeros((2, 3))
    frames = 0
    for k in range(120):
        t = (k + 1) * 1e-3
        for i, p in enumerate(plants):
            m = p.step(Setpoint(amp * t / 0.2, amp / 0.2))
            enc[i] = m.encoders[:3]
            frames += i == 1 and m.camera is not None
    target = amp * 0.12 / 0.2
    # both lag the ramp by their velocity loop's error; they agree to a few percent of the ramp
    # (the exact rig's link 3 and link 2's tip back-drive gamma somewhat differently)
    assert np.all(np.abs(enc[1] - enc[0]) < 0.03 * np.abs(target) + np.array([2e-6, 2e-6, 5e-5]))
    assert frames == pytest.approx(0.12 * rig_cfg.sensors.camera_rate_hz, abs=2)


@pytest.mark.slow
def test_prescribed_motions_reproduce_the_issue_discrepancy_of_the_linear_rigsim(rig_cfg) -> None:
    """Issue 14's three motions with ideal actuators: the gripper of the linear RigSim against
    this plant reproduces the figures an independent converged exact model gave."""
    lin = RigSim(rig_cfg, dataclasses.replace(IDEAL, kinematics="linear"))
    exact = ExactPlant(rig_cfg, IDEAL)
    for name, (amp, dur, (mx, rms)) in MOTIONS.items():
        got = distance_mm(quintic_run(lin, amp, dur), quintic_run(exact, amp, dur))
        # the issue quotes two digits (+-0.5 in the last); this plant's own discretisation error
        # (test below: Richardson from 32 -> 64 elements on link 3) is <= 3 % of the RMS
        assert got[0] == pytest.approx(mx, rel=0.03, abs=0.01), name
        assert got[1] == pytest.approx(rms, rel=0.06, abs=0.01), name


@pytest.mark.slow
def test_the_second_order_default_meets_issue_14s_goals_against_this_plant(rig_cfg) -> None:
    """Issue 14, goal 4: the default (second-order) RigSim against the exact plant on the three
    motions: within 1 mm RMS on the two slider motions, and half the linear plant's error on the
    gamma motion (18.9 / 9.7 mm max / RMS). Measured 0.08 / 0.03, 0.78 / 0.40 and 2.32 / 0.79 mm:
    what is left is the large-deflection physics beyond third order and this plant's own
    discretisation (<= 0.6 / 0.2 mm on the gamma motion, test below)."""
    second = RigSim(rig_cfg, IDEAL)
    exact = ExactPlant(rig_cfg, IDEAL)
    for name, (amp, dur, (mx, rms)) in MOTIONS.items():
        got = distance_mm(quintic_run(second, amp, dur), quintic_run(exact, amp, dur))
        if name == "gamma":
            assert got[0] <= 0.5 * mx and got[1] <= 0.5 * rms, (name, got)
        else:
            assert got[1] <= 1.0, (name, got)


@pytest.mark.slow
def test_gripper_motion_converges_with_the_elements(rig_cfg) -> None:
    """The gamma motion (link 3 bends 25 % of its length) with half, the default and twice the
    elements: second-order convergence, and the default within 1 mm of the limit."""
    amp, dur, _ = MOTIONS["gamma"]
    runs = {f: quintic_run(ExactPlant(rig_cfg, IDEAL, ExactOptions().scaled(f)), amp, dur, 2.0) for f in (0.5, 1, 2)}
    d_coarse = distance_mm(runs[0.5], runs[1])[0]
    d_fine = distance_mm(runs[1], runs[2])[0]
    assert d_fine < 0.35 * d_coarse  # error ~ h^2: a quarter per halving
    assert d_fine * 4 / 3 < 1.0  # Richardson: the default's own error [mm]


@pytest.mark.slow
def test_servo_mode_converges_with_the_friction_substeps(rig_cfg) -> None:
    """Servo loops on a motion whose first setpoint asks gamma for 1.3 rad/s from rest (the
    current at its limit): the default substeps against twice as many, and against RigSim."""
    opts = SimOptions(noise=False)
    plants = [ExactPlant(rig_cfg, opts), ExactPlant(rig_cfg, opts, ExactOptions(friction_substeps=40)),
              RigSim(rig_cfg, opts)]
    amp, w = np.array([0.05, 0.03, 0.4]), np.pi
    enc = np.zeros((3, 3))
    for k in range(100):
        t = (k + 1) * 1e-3
        for i, p in enumerate(plants):
            enc[i] = p.step(Setpoint(np.sin(w * t) * amp, w * np.cos(w * t) * amp)).encoders[:3]
    # measured at 20 -> 40 substeps: 0.1 mrad on gamma (10 -> 20: 21 mrad, the knee of the friction)
    assert np.all(np.abs(enc[0] - enc[1]) < np.array([2e-6, 2e-6, 5e-4])), enc
    # RigSim's gamma (the same servo and friction on the FFRF mechanics) within 1 % of the motion
    assert np.all(np.abs(enc[0] - enc[2]) < np.array([1e-5, 1e-5, 1.3e-3])), enc
