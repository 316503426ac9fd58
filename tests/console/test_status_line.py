"""The console's words for an operator (console.words): every status code says what the robot
does and, where it does not follow, why and what helps; idle reads as idle; the developer's
detail stays out of the headline."""

from __future__ import annotations

import math

import pytest

from console import words as W
from controller.wire import protocol as P


def _state(**kw) -> P.ControllerState:
    base = dict(
        sender="c", seq=0, stamp_ns=0, mode="flexible", estop=False, estop_reason="", stale_input=False,
        rig_connected=True, authority="", y_desired=(0.0, 0.0, 0.0), y_model=(0.0, 0.0, 0.0),
        ee_measured=(1.2, 0.5, 0.7), q=[], control_points=[], critical_distance_m=1e6, critical_pair=(-1, -1),
        b_pi=1.0, braking=(1.0, 1.0, 1.0), residuals=(0.0, 0.0),
        timing=P.StepTiming(p50_us=1, p99_us=1, max_us=1, period_error_p50_us=1, period_error_p99_us=1,
                            overruns=0, periods=1, period_error_p99_total_us=1, command_latency_p50_us=3000,
                            command_latency_p99_us=60000),
        dropped={},
    )  # fmt: skip
    return P.ControllerState(**{**base, **kw})


DETAILS = {  # what the controller says with each code (controller.control.status)
    "position_limited": "a: hard bound ahead, command x0.00",
    "velocity_scaled": "b: speed limit, command x0.62",
    "accel_limited": "x: acceleration limit, change x0.30",
    "braking": "gamma: eq. 1 factor 0.40",
    "avoiding": "hand 0 at 0.200 m from control point 2",
    "avoidance_saturated": "hand 0 at 0.050 m from control point 2",
    "stopped_for_obstacle": "hand 0 at 0.070 m from control point 2",
    "cannot_evade": "a: lower end, push x0.00, hand 0 at 0.110 m from control point 2, away +x",
    "evading": "hand 0 at 0.110 m from control point 2, moving around it (push x0.00, links stretched), away -theta",
}


@pytest.mark.parametrize("code", [c for c in P.STATUS_CODES if c not in ("estop",)])
def test_every_status_code_has_operator_words_without_developer_detail(code):
    line, colour = W.headline(_state(status=code, status_detail=DETAILS.get(code, ""), authority="console-1-x"),
                              W.Seen(operating=True))  # fmt: skip
    assert line and colour in ("green", "blue", "amber", "red")
    for jargon in ("eq.", "factor", "x0.", "b_Π", "µs", "control point", "_"):
        assert jargon not in line, (code, line)


def test_a_bound_says_which_actuator_and_what_helps():
    line, _ = W.headline(_state(status="position_limited", status_detail=DETAILS["position_limited"]), W.Seen())
    assert line.startswith("Slider a is at its end") and "steer the other way, or move the hand" in line
    line, _ = W.headline(_state(status="position_limited", status_detail="links stretched (a - b at its limit)"),
                         W.Seen())  # fmt: skip
    assert "stretched" in line and "towards the middle" in line


def test_a_robot_pinned_by_a_hand_says_so_and_what_helps():
    """The single-factor stage's freeze (issue 26): slider a at its end, a hand 11 cm from the
    arm, nothing passes. "Steer the other way" would be wrong advice: no direction moves."""
    pinned = _state(status="position_limited", status_detail=DETAILS["position_limited"], command_scale=0.0,
                    critical_distance_m=0.11, zone_radius_m=0.29)  # fmt: skip
    line, colour = W.headline(pinned, W.Seen(operating=True))
    assert line.startswith("Pinned: the hand holds slider a at its end") and "Move the hand away" in line
    assert colour == "amber" and "steer the other way" not in line
    moving = _state(status="position_limited", status_detail=DETAILS["position_limited"], command_scale=0.4,
                    critical_distance_m=0.11, zone_radius_m=0.29)  # fmt: skip
    assert W.headline(moving, W.Seen())[0].startswith("Slider a is at its end")  # something passes: steer


def test_idle_reads_as_idle_and_a_frozen_picture_as_frozen():
    assert W.headline(_state(status="stale_input", stale_input=True), W.Seen()) == (
        "Idle: nobody operates. Take control to steer.", "green")  # fmt: skip
    line, colour = W.headline(_state(), W.Seen(view_stale=True))
    assert "frozen" in line and "stopped" in line and colour == "red"
    line, colour = W.headline(_state(estop=True, estop_reason="rig_lost", status="estop"), W.Seen())
    assert line.startswith("E-STOP latched: the rig stopped answering") and colour == "red"


def test_the_banner_of_each_kind_of_tab():
    assert W.banner(True, True, "", "mouse") == ("You operate (mouse)", "green")
    assert W.banner(True, False, "", "mouse")[0] == "Taking control ..."
    watching = ("Watching: tab 1 of this console operates", "blue")
    assert W.banner(False, False, "tab 1 of this console", "mouse") == watching
    assert W.banner(False, False, "", "mouse")[0].startswith("Nobody operates")


def test_the_numbers_colour_a_slow_link():
    text = W.numbers(_state(), 0.042, 0.05, 0.1, "table3", W.Seen(age_ms=30.0))
    assert "x 1.200 m" in text and "θ 40.1°" in text and "42 mm/s actual" in text and "50 mm/s commanded" in text
    assert "picture 30 ms old" in text and "3.0 / " in text and "#c22" in text  # a 60 ms p99 is red
    assert "n/a" in W.numbers(_state(), 0.0, None, None, "table3", W.Seen(age_ms=math.nan))


def test_the_status_survives_the_wire():
    msg = _state(status="stopped_for_obstacle", status_detail="hand 1 at 0.070 m", command_scale=0.0)
    back = P.decode(P.encode(msg), P.ControllerState)
    assert back.status == "stopped_for_obstacle" and back.command_scale == 0.0


def test_a_push_into_a_bound_names_the_actuator_and_the_way_out():
    """Issue 26, item 2: the avoidance's push into slider a's end is dropped (cannot_evade), and
    the line says which actuator, and which stick direction leads away; evading says the robot
    moves around the hand, with the way out."""
    line, colour = W.headline(_state(status="cannot_evade", status_detail=DETAILS["cannot_evade"]), W.Seen())
    assert line.startswith("The hand pushes slider a into its end") and "Drive away in +x" in line
    assert colour == "amber"
    line, _ = W.headline(_state(status="evading", status_detail=DETAILS["evading"]), W.Seen())
    assert "moves around it" in line and "Drive away in -θ" in line
    stretched = "links stretched, push x0.10, hand 0 at 0.110 m from control point 2, away -y"
    line, _ = W.headline(_state(status="cannot_evade", status_detail=stretched), W.Seen())
    assert "full stretch" in line and "Drive away in -y" in line
