"""The console's scene against a real (browserless) viser server: a state is drawn only where
something drawn moves by DRAW_TOL_M (a robot at rest costs the browser no frames), and every
visible change is drawn."""

from __future__ import annotations

import socket

import msgspec
import numpy as np
import pytest
import viser

from console.scene import DRAW_TOL_M, RobotScene, drawn_signature
from controller.wire import protocol as P


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _state(**kw) -> P.ControllerState:
    link = [(0.0, 0.0), (0.5, 0.02), (1.0, 0.0)]
    base = dict(
        sender="c", seq=0, stamp_ns=0, mode="flexible", estop=False, estop_reason="", stale_input=False,
        rig_connected=True, authority="", y_desired=(1.44, 0.26, 0.0), y_model=(1.44, 0.26, 0.0),
        ee_measured=(1.44, 0.26, 0.0), y_unavoided=(1.44, 0.26, 0.0), q=[0.05, 0.05, -0.7],
        control_points=[(1.2, 0.26), (1.44, 0.26)], critical_distance_m=1e6, critical_pair=(-1, -1),
        b_pi=1.0, braking=(1.0, 1.0, 1.0), residuals=(0.0, 0.0), links=[link, link, link],
        joints=[(0.05, 0.0), (0.45, 0.0), (0.3, 0.3), (0.6, 0.4), (1.44, 0.26)], ranges=(0.2, 0.2, 1.5),
        timing=P.StepTiming(p50_us=1, p99_us=1, max_us=1, period_error_p50_us=1, period_error_p99_us=1,
                            overruns=0, periods=1, period_error_p99_total_us=1),
        dropped={},
    )  # fmt: skip
    return P.ControllerState(**{**base, **kw})


@pytest.fixture()
def scene():
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    yield RobotScene(server, may_operate=lambda client_id: True)
    server.stop()


def test_nothing_is_on_screen_before_the_first_draw(scene):
    assert not scene.on_screen(_state())


def test_the_cameras_noise_at_rest_is_not_drawn_again(scene):
    """The measured EE jitters by the camera's 0.2 mm (rig.toml): 4 sigma stays on screen."""
    scene.update(_state(), 0.0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        dx, dy = np.clip(rng.normal(0.0, 2e-4, 2), -8e-4, 8e-4)
        assert scene.on_screen(_state(ee_measured=(1.44 + dx, 0.26 + dy, 0.0), seq=1))


@pytest.mark.parametrize(
    "change",
    [
        dict(ee_measured=(1.44 + 1.5 * DRAW_TOL_M, 0.26, 0.0)),
        dict(y_desired=(1.44, 0.26 - 1.5 * DRAW_TOL_M, 0.0)),
        dict(y_model=(1.44, 0.26, 1.5 * DRAW_TOL_M / 0.035)),  # the gripper's yaw: its corners move
        dict(links=[[(0.0, 0.0), (0.5, 0.02 + 1.5 * DRAW_TOL_M), (1.0, 0.0)]] * 3),
        dict(control_points=[(1.2, 0.26)]),  # one fewer
        dict(hands=[(1.7, 0.26, 0.0)]),  # a hand appears
        dict(critical_pair=(1, 0), critical_distance_m=0.2),
        dict(markers=[(3, 1.7, 0.26)]),
        dict(zone_radius_m=0.3),
    ],
    ids=lambda c: next(iter(c)),
)
def test_every_visible_change_is_drawn(scene, change):
    scene.update(_state(), 0.0)
    assert not scene.on_screen(_state(**change))


def test_a_drawn_state_is_what_the_screen_shows_next(scene):
    moved = _state(y_desired=(1.45, 0.26, 0.0))
    scene.update(_state(), 0.0)
    scene.update(moved, 0.1)
    assert scene.on_screen(msgspec.structs.replace(moved, seq=7))
    assert not scene.on_screen(_state())


def test_the_signature_covers_every_drawn_position():
    pos, _ = drawn_signature(_state(markers=[(3, 1.7, 0.26)], hands=[(1.7, 0.26, 0.0)]))
    # 3 links x 3 points x 2, 5 joints x 2, 2 control points x 2, a hand x 3, a marker x 2,
    # desired, measured, unavoided, model (x, y) + the gripper's corner, q (a, b) and ranges (a, b)
    assert pos.shape == (18 + 10 + 4 + 3 + 2 + 9 + 4,)
