"""The live parameter ``feasibility.mode`` ("scale" | "closest", issue 26 item 1): set through the
parameter store, refused when unknown, kept across the stage's rebuilds (inversion switch,
filter change), and in the fused step the same numbers as the scale mode while the command is
feasible, while pinned at a bound it lets the other directions through."""

from __future__ import annotations

import numpy as np
import pytest

from controller.control import _pipeline as KP
from controller.control import feasibility as FE
from controller.control.avoidance import load_preset
from controller.control.pipeline import Pipeline
from controller.control.weights import load_default_weights
from controller.runtime.params import ParamStore


@pytest.fixture()
def store(rig_cfg):
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights(), inversion="rigid")
    return ParamStore(pipe, lambda: True)


def test_the_mode_is_a_live_parameter(store):
    p = store.pipeline
    assert store.snapshot()["feasibility.mode"] == "closest" and p.feasibility_mode == "closest"  # the default
    assert store.specs()["feasibility.mode"].choices == ["scale", "closest"]
    refused = store.request({"feasibility.mode": "nearest"})[0]
    assert "feasibility.mode" in refused and p.feasibility_mode == "closest"
    assert store.request({"feasibility.mode": "scale"})[0] == {}
    assert p.feasibility_mode == "closest"  # queued until the loop applies it
    store.apply_pending()
    assert p.feasibility_mode == "scale" and p._feas_prm[FE.PRM_MODE] == FE.MODE_SCALE
    assert store.snapshot()["feasibility.mode"] == "scale"
    p.set_filters(p.filters)  # rebuilds parts of the stage's row: the mode stays
    p.set_inversion("flexible")  # rebuilds the whole row
    assert p.feasibility_mode == "scale"
    assert store.request({"feasibility.mode": "closest"})[0] == {}
    store.apply_pending()
    assert p.feasibility_mode == "closest"


def _run(rig_cfg, mode, q0, v, n, braking=True):
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights(), inversion="rigid", braking=braking)
    pipe.feasibility_mode = mode
    pipe.reset(np.asarray(q0, dtype=float))
    rows, codes = [], []
    for _ in range(n):
        codes.append(pipe.step_into(np.asarray(v, dtype=float), "gamepad", np.zeros((0, 3))))
        rows.append(pipe.out.copy())
    return np.array(rows), codes


def test_fused_step_same_as_scale_while_feasible(rig_cfg):
    """Small commands from the middle pose, 0.75 s each, that the stage passes whole (the scale
    mode's factor is 1 in every period: checked): every output of every period equal bit for
    bit. (-x, +y with -theta is not one of them: it nears the singularity rule's r_slow within
    0.18 s, and there the two modes differ as they should.) Without eq. 1's braking: the closest
    mode applies it by actuator and direction (controller.control.feasibility), so a factor
    0.9999 differs from the scale mode's in the last bits."""
    for v in ([0.03, 0.02, 0.1], [-0.03, -0.02, -0.1], [0.02, -0.03, 0.05]):
        a, ca = _run(rig_cfg, "scale", (0.0, 0.0, 0.0), v, 750, braking=False)
        b, cb = _run(rig_cfg, "closest", (0.0, 0.0, 0.0), v, 750, braking=False)
        assert ca == cb and all(c == KP.PIPE_OK for c in ca)
        assert np.min(a[:, KP.OUT_FEAS + FE.OUT_SCALE]) == 1.0, f"{v} is not feasible throughout"
        assert np.array_equal(a, b)


def test_fused_step_pinned_at_a_bound_lets_the_rest_through(rig_cfg):
    """Slider a 2 mm inside its lower hard bound and a command with +theta (which drives a
    there, controller.offline.stuck) and +x: the scale mode's factor (eq. 1's b_Pi 0.05 on the
    whole command, then the stage's) falls to ~0 and the EE hardly moves; the closest mode
    (eq. 1 on slider a's part only) keeps moving (the desired EE travels at least 5x as far),
    a stays within its bound, no inversion failure."""
    pipe = Pipeline(rig_cfg, load_preset("table3"), load_default_weights(), inversion="rigid")
    hi_a = pipe._feas_prm[FE.PRM_HI]
    q0, v, n = (-hi_a + 2e-3, 0.0, 0.0), (0.05, 0.0, 0.25), 1500
    a, ca = _run(rig_cfg, "scale", q0, v, n)
    b, cb = _run(rig_cfg, "closest", q0, v, n)
    assert all(c == KP.PIPE_OK for c in ca + cb)
    y = KP.OUT_Y_D
    moved_scale = np.linalg.norm(a[-1, y : y + 2] - a[0, y : y + 2])
    moved_closest = np.linalg.norm(b[-1, y : y + 2] - b[0, y : y + 2])
    assert moved_closest > 5.0 * moved_scale and moved_closest > 0.01
    assert np.min(b[:, KP.OUT_Q_A]) >= -hi_a - 1e-9
    assert a[-1, KP.OUT_FEAS + FE.OUT_SCALE] < 0.1 < b[-1, KP.OUT_FEAS + FE.OUT_SCALE]
