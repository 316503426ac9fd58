"""The console's scene against a real (browserless) viser server: a state is drawn only where
something drawn moves by DRAW_TOL_M (a robot at rest costs the browser no frames), and every
visible change is drawn."""

from __future__ import annotations

import socket

import msgspec
import numpy as np
import pytest
import viser

from console.scene import DRAW_TOL_M, TRAIL_STEP_M, RobotScene, Trails, drawn_signature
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


def test_a_trail_keeps_a_point_every_few_millimetres_and_its_head_on_the_ee():
    """Each kept segment is a quad the browser draws every frame (TRAIL_STEP_M): 10 cm of motion
    in 0.7 mm steps keeps a point every 3-3.7 mm (the step, plus at most one state's motion), the
    newest one where the EE is; noise at rest adds none."""
    trails, dx = Trails(), 0.7e-3
    for k in range(143):
        x = 1.0 + dx * k
        trails.add(0.01 * k, _state(y_desired=(x, 0.2, 0.0), y_unavoided=(x, 0.2, 0.0), ee_measured=(x, 0.2, 0.0)))
    pts = np.array(trails.paths["desired"])
    assert tuple(pts[-1]) == pytest.approx((1.0 + dx * 142, 0.2))  # the head follows the EE exactly
    gaps = np.linalg.norm(np.diff(pts[:-1], axis=0), axis=1)
    assert gaps.min() >= TRAIL_STEP_M and gaps.max() < TRAIL_STEP_M + dx + 1e-9
    length = dx * 142
    assert length / (TRAIL_STEP_M + dx) <= len(pts) <= length / TRAIL_STEP_M + 2
    n = len(pts)
    rng = np.random.default_rng(0)
    for k in range(200):  # the camera's 0.2 mm noise at rest
        x = 1.0 + dx * 142
        e = (x + 2e-4 * rng.standard_normal(), 0.2 + 2e-4 * rng.standard_normal(), 0.0)
        trails.add(1.43 + 0.01 * k, _state(y_desired=(x, 0.2, 0.0), y_unavoided=(x, 0.2, 0.0), ee_measured=e))
    assert len(trails.paths["measured"]) == n
    assert len(trails.t) == n and all(len(p) == n for p in trails.paths.values())
