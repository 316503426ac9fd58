"""The fused 1 kHz step gives the block-by-block numbers bit for bit.

Both paths call the same kernels in the same order (controller/_pipeline.py), so anything but
exact equality means a block was left out or reordered.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.avoidance import load_preset
from controller.inversion import InversionError
from controller.pipeline import Pipeline
from controller.scenario import load_scenario
from controller.weights import load_default_weights

FIELDS = ("y_d", "yd_d", "ydd_d", "yd_user", "yd_unbraked", "y_f", "braking", "q_a", "qd_a", "y_model")
SCALARS = ("b_pi", "critical_distance_m", "critical_distance_filtered_m", "critical_pair")


def _pair(rig_cfg, sc, inversion, **kw):
    pipes = [
        Pipeline(rig_cfg, load_preset(sc.preset), load_default_weights(), inversion=inversion, **kw) for _ in range(2)
    ]
    for p in pipes:
        p.reset(sc.start)
    return pipes


@pytest.mark.parametrize(
    ("name", "inversion", "kw"),
    [
        ("static-obstacles", "flexible", {}),
        ("static-obstacles", "rigid", {}),  # ends outside the workspace: the same error, same step
        ("limit-braking", "flexible", {}),
        ("limit-and-obstacle", "flexible", {"braking": False}),
        ("hand-along-link3", "flexible", {"avoid": False}),
    ],
)
def test_fused_step_equals_the_block_by_block_step(rig_cfg, name, inversion, kw):
    sc = load_scenario(name)
    blocks, fused = _pair(rig_cfg, sc, inversion, **kw)
    n = int(round(sc.duration_s / blocks.dt))
    for k in range(n):
        t = (k + 1) * blocks.dt
        u, hands = sc.operator_velocity(t), sc.hands_at(t)
        try:
            a = blocks.step(u, sc.source, hands)
        except InversionError as exc:
            with pytest.raises(InversionError) as err:
                fused.step_into(u, sc.source, hands)
            assert (err.value.reason, k) == (exc.reason, k)
            break
        assert fused.step_into(u, sc.source, hands) == 0
        b = fused.output()
        for f in FIELDS:
            assert np.array_equal(getattr(a, f), getattr(b, f)), (k, f)
        for f in SCALARS:
            assert getattr(a, f) == getattr(b, f), (k, f)
        assert np.array_equal(a.control_points, b.control_points)
    np.testing.assert_array_equal(blocks.inversion.q, fused.inversion.q)


def test_the_two_steps_share_one_state(rig_cfg):
    """Mixing them (as a tool might) is the same as using either alone."""
    sc = load_scenario("static-obstacles")
    mixed, fused = _pair(rig_cfg, sc, "flexible")
    for k in range(600):
        t = (k + 1) * mixed.dt
        u, hands = sc.operator_velocity(t), sc.hands_at(t)
        if k % 2 == 0:
            mixed.step(u, sc.source, hands)
        else:
            mixed.step_into(u, sc.source, hands)
        fused.step_into(u, sc.source, hands)
    np.testing.assert_array_equal(mixed.out, fused.out)  # the last period was a fused one in both
    np.testing.assert_array_equal(mixed.inversion.q, fused.inversion.q)
