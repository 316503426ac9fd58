"""The console's status line: the controller's status code worded, its detail and the scale."""

from __future__ import annotations

from console.panels import _STATUS_LOOK, status_line
from controller.wire import protocol as P


def _state(**kw) -> P.ControllerState:
    base = dict(
        sender="c", seq=0, stamp_ns=0, mode="flexible", estop=False, estop_reason="", stale_input=False,
        rig_connected=True, authority="", y_desired=(0.0, 0.0, 0.0), y_model=(0.0, 0.0, 0.0),
        ee_measured=(0.0, 0.0, 0.0), q=[], control_points=[], critical_distance_m=1e6, critical_pair=(-1, -1),
        b_pi=1.0, braking=(1.0, 1.0, 1.0), residuals=(0.0, 0.0),
        timing=P.StepTiming(p50_us=1, p99_us=1, max_us=1, period_error_p50_us=1, period_error_p99_us=1,
                            overruns=0, periods=1, period_error_p99_total_us=1),
        dropped={},
    )  # fmt: skip
    return P.ControllerState(**{**base, **kw})


def test_every_status_code_has_words():
    assert set(_STATUS_LOOK) == set(P.STATUS_CODES)


def test_the_line_names_the_status_its_detail_and_the_scale():
    line = status_line(_state(status="velocity_scaled", status_detail="a: speed limit, command x0.62",
                              command_scale=0.62))  # fmt: skip
    assert "speed limit" in line and "a: speed limit, command x0.62" in line and "x0.62" in line
    assert status_line(_state()) == "### ok"


def test_the_status_survives_the_wire():
    msg = _state(status="stopped_for_obstacle", status_detail="hand 1 at 0.070 m", command_scale=0.0)
    back = P.decode(P.encode(msg), P.ControllerState)
    assert back.status == "stopped_for_obstacle" and back.command_scale == 0.0
