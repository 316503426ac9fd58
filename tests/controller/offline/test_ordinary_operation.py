"""Ordinary operation never e-stops (issue 12): full stick in every direction, held against the
ranges, reversed, from the middle and from an off-centre pose, gamepad-filtered and raw.

Each run, flexible and rigid inversion: no e-stop (so no limit-checker trip and no inversion
failure), no setpoint the rig refused, every measured actuator inside range x (1 - margin), and
the status says what shaped the command (the feasibility stage acted where the stick asked the
impossible).
"""

from __future__ import annotations

import pytest

from controller.offline.lockstep import run_scenario
from controller.offline.scenario import load_scenario

ORDINARY = ("ordinary-stick-x", "ordinary-stick-y", "ordinary-stick-theta", "ordinary-diagonal", "ordinary-mouse")


@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
@pytest.mark.parametrize("name", ORDINARY)
def test_ordinary_operation_never_e_stops(rig_cfg, name, inversion):
    sc = load_scenario(name, rig=rig_cfg)
    _, m = run_scenario(sc, rig_cfg, inversion=inversion, seed=1)
    assert m["estop"] is None, m["estop"]
    assert m["rig_refused"] is None, m["rig_refused"]
    assert min(m["min_limit_margin"].values()) > 0
    shaped = {k for k in m["status"] if k in ("position_limited", "velocity_scaled", "accel_limited", "braking")}
    assert shaped, m["status"]  # every one of these asks more than the robot can: the stage said so


@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
def test_hands_that_push_the_ee_in_y_are_met_without_an_e_stop(rig_cfg, inversion):
    """ordinary-hand-y: a hand settles on the EE from above, then one from below, while the
    operator strokes along x. The avoidance's push is in y, where slider a pays ~6x: slider a
    reaches its hard bound, so the stage limits the position and holds the robot where the
    hand wins; nothing touches (the 5 cm collision radius) and nothing e-stops."""
    sc = load_scenario("ordinary-hand-y", rig=rig_cfg)
    _, m = run_scenario(sc, rig_cfg, inversion=inversion, seed=1)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert m["collisions"] == 0, m["min_true_clearance_m"]
    assert min(m["min_limit_margin"].values()) > 0
    assert m["status"].get("avoiding", 0.0) + m["status"].get("stopped_for_obstacle", 0.0) > 0.0, m["status"]


def _sine_sticks(start, amp, period, phase, seconds: float = 20.0):
    """An operator who weaves: each stick axis a sine (amplitude [m/s, m/s, rad/s], period [s],
    phase [rad]), sampled at 100 Hz like the console's commands, from ``start``."""
    import numpy as np

    from controller.offline.scenario import scenario_from_dict

    t = np.arange(0.0, seconds, 0.01)
    v = np.asarray(amp) * np.sin(2 * np.pi * t[:, None] / np.asarray(period) + np.asarray(phase))
    samples = np.column_stack([t + 0.5, v]).tolist()
    return scenario_from_dict(
        {"name": "sine-sticks", "duration_s": seconds + 2.0, "start": list(start),
         "operator": {"source": "gamepad", "samples": samples}}
    )  # fmt: skip


# Weaving sticks from poses across the workspace (drawn once from a seeded generator; each of
# these e-stopped before session 6's fixes: eq. 1 braking on the flexible q_a rang slider a, and a
# rate-limited stop could not outrun J^-1 growing towards the singularity). The first is the
# figure of eight that e-stopped the live system after 3.8 s.
WEAVES = [
    ("figure-eight", [0.0, 0.0, 0.0], [0.03, 0.02, 0.0], [8.0, 4.0, 1.0], [0.0, 0.0, 0.0]),
    ("weave-5", [-0.012, 0.0192, 0.4951], [0.0396, 0.0118, 0.2778], [2.397, 6.847, 9.381], [2.767, 5.998, 3.141]),
    ("weave-9", [-0.0439, -0.0601, -0.2117], [0.0042, 0.0541, 0.0214], [5.158, 9.712, 6.279], [1.626, 1.518, 5.58]),
    ("weave-14", [0.0037, -0.0658, 0.4819], [0.0082, 0.0391, 0.2085], [4.862, 9.237, 6.272], [3.634, 1.22, 3.305]),
    ("weave-17", [-0.0063, 0.0012, 0.2897], [0.0908, 0.0524, 0.2507], [6.89, 5.721, 2.89], [4.233, 1.998, 4.467]),
    ("weave-3", [0.0532, 0.0459, -0.2606], [0.0448, 0.0716, 0.2016], [4.372, 4.829, 9.067], [1.427, 3.916, 0.528]),
    ("weave-8", [0.0413, 0.002, 0.4291], [0.047, 0.0952, 0.3909], [1.844, 7.722, 6.722], [0.178, 4.519, 0.1]),
    ("weave-18", [0.0502, 0.0165, 0.1551], [0.0139, 0.0866, 0.1475], [5.655, 9.904, 3.055], [6.051, 5.032, 3.024]),
    # session 7: slider a rang past 1 m/s here (the internal dynamics pumped by a stage whose
    # rate limit kept switching, until the input shaper), and here theta held on at its EE
    # rate carried a past its hard bound (until slowing down was freed of the EE limits)
    ("weave-s6", [-0.0616, 0.0366, 0.4274], [0.0648, 0.0314, 0.2588], [5.999, 8.179, 5.025], [4.615, 4.468, 5.856]),
    ("weave-38", [-0.0781, -0.0027, -0.3173], [0.099, 0.0621, 0.4585], [5.138, 8.666, 2.191], [5.499, 5.917, 1.645]),
    # session 8: near the stretch limit the stage's segment step froze the whole command at the
    # EE rate of a component still speeding up (theta) while J^-1 grew under it, so c ran past
    # c_max and slider a to 1.03 m/s (the first three: seed 0 runs 34 and 42, seed 1 run 11 of
    # `flexteleop bench --only weaves`); and a step along the segment to the target (the first
    # mend) jumped the EE command when the stop at c_max released, ringing slider a to 1 m/s
    ("weave-s0-34", [0.0284, -0.021, 0.0757], [0.0889, 0.0614, 0.2429], [5.635, 5.546, 3.695], [0.981, 4.471, 5.304]),
    ("weave-s0-42", [0.058, -0.0367, 0.1734], [0.0357, 0.093, 0.3616], [5.307, 4.956, 4.105], [1.454, 4.089, 1.663]),
    ("weave-s1-11", [0.0555, -0.0601, 0.2336], [0.0086, 0.0326, 0.2533], [8.035, 5.968, 2.767], [6.063, 2.524, 1.855]),
    ("weave-s0-0", [0.0505, -0.0796, 0.3574], [0.0312, 0.0132, 0.01], [8.413, 9.258, 6.656], [4.584, 3.416, 5.875]),
]


@pytest.mark.slow
@pytest.mark.parametrize("inversion", ["flexible", "rigid"])
@pytest.mark.parametrize("weave", WEAVES, ids=[w[0] for w in WEAVES])
def test_weaving_sticks_never_e_stop(rig_cfg, weave, inversion):
    _, start, amp, period, phase = weave
    _, m = run_scenario(_sine_sticks(start, amp, period, phase), rig_cfg, inversion=inversion, seed=1)
    assert m["estop"] is None and m["rig_refused"] is None, (m["estop"], m["rig_refused"])
    assert min(m["min_limit_margin"].values()) > 0
