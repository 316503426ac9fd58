"""What the console tells an operator, in operator words: pure functions of the controller's state
and of what this console knows (who operates here, whether its picture is fresh).

:func:`headline` is the panel's first line -- what the robot does, and where it does not follow,
why and what helps; :func:`banner` is each tab's mode ("You operate", "Watching", "Nobody
operates"); :func:`numbers` the figures an operator uses (pose, speeds, limits, latency). The
developer's detail (status codes, factors, equation numbers, microseconds, drops) is
:func:`diagnostics`, shown in a collapsed folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.wire import protocol as P

ACTUATOR_WORDS = {"a": "slider a", "b": "slider b", "gamma": "the rotary joint"}
AGE_AMBER_MS, AGE_RED_MS = 100.0, 250.0  # the picture's age: amber, red (the view stops at STALE_VIEW_S)
LATENCY_AMBER_MS, LATENCY_RED_MS = 20.0, 50.0  # command -> setpoint p99


@dataclass(frozen=True)
class Seen:
    """What this console adds to the state: ``operating`` -- a tab here holds the lease;
    ``view_stale`` -- no fresh state for the stale-view time (commands are stopped); ``age_ms``
    -- the state's age when shown (its stamp against this machine's clock; nan when unknown)."""

    operating: bool = False
    view_stale: bool = False
    age_ms: float = math.nan


def _actuator(detail: str) -> str:
    """The actuator a status detail starts with ("a: hard bound ahead, ..."), in words."""
    name = detail.split(":", 1)[0].strip()
    return ACTUATOR_WORDS.get(name, "")


def _away(detail: str) -> str:
    """The way out a status detail names ("..., away +x"): "+x", "-y", "+θ"; "" if none."""
    _, sep, rest = detail.rpartition("away ")
    if not sep or not rest:
        return ""
    return rest.strip().replace("theta", "θ")


PINNED_SCALE = 0.05  # the stage passes less than this share of the command: nothing moves
PINNED_ZONE_M = 0.3  # a hand this near counts as holding the robot when the state names no zone


def headline(s: P.ControllerState, seen: Seen) -> tuple[str, str]:
    """(the line, its colour: green | blue | amber | red) for the top of the panel."""
    if s.estop:
        return f"E-STOP latched: {estop_words(s.estop_reason)}. Reset once the robot stands still.", "red"
    if seen.view_stale:
        return "Picture frozen: no fresh state from the controller, so your commands are stopped.", "red"
    if not s.rig_connected:
        return "The rig is not connected: nothing moves until it is back.", "red"
    act = _actuator(s.status_detail)
    code = s.status
    if code == "stopped_for_obstacle":
        return "Stopped: a hand is too close and the robot cannot get away. Move the hand back; it resumes.", "amber"
    if code in ("cannot_evade", "evading"):
        away = _away(s.status_detail)
        help_ = f"Drive away in {away}, or move the hand." if away else "Move the hand, or steer away from it."
        if code == "evading":
            return f"A hand is too close: the robot moves around it. {help_}", "amber"
        stretched = "stretched" in s.status_detail
        what = "the arm to its full stretch" if stretched else f"{act or 'an actuator'} into its end"
        return f"The hand pushes {what}: the robot gives way only where it can. {help_}", "amber"
    if code == "position_limited":
        zone = s.zone_radius_m if s.zone_radius_m > 0.0 else PINNED_ZONE_M
        if s.command_scale < PINNED_SCALE and s.critical_distance_m < zone:  # nothing passes, a hand holds it
            what = "the arm stretched out" if "stretched" in s.status_detail else f"{act or 'an actuator'} at its end"
            line = (f"Pinned: the hand holds {what}, and no direction can move now. Move the hand away "
                    "(or set Feasibility: shaping to 'closest', which lets the free directions through).")  # fmt: skip
            return line, "amber"
        if "stretched" in s.status_detail:
            return "The arm is stretched out: steer back towards the middle (or move the hand).", "amber"
        return f"{act.capitalize() or 'An actuator'} is at its end: steer the other way, or move the hand.", "amber"
    if code == "velocity_scaled":
        return f"{act.capitalize() or 'An actuator'} is at its speed limit: the robot follows more slowly.", "amber"
    if code == "avoidance_saturated":
        return "A hand is deep in the zone: the robot gives way as fast as it may.", "amber"
    if code == "braking":
        return f"Near the end of {act or 'a range'}: slowing. Steer back towards the middle for full speed.", "blue"
    if code == "avoiding":
        return "Giving way to a hand.", "blue"
    if code == "accel_limited":
        return "Smoothing a sudden change of command.", "blue"
    if code == "stale_input":
        if not s.authority:
            return "Idle: nobody operates. Take control to steer.", "green"
        if seen.operating:
            return "Ready: drag the target (or hold the deadman) to steer.", "green"
        return "Idle: the operator gives no command.", "green"
    return ("Following your command." if seen.operating else "Following the operator."), "green"


def estop_words(reason: str) -> str:
    """The e-stop's reason as an operator reads it."""
    kind, _, rest = reason.partition(":")
    rest = rest.strip()
    words = {
        "estop": f"pressed ({rest})" if rest else "pressed",
        "rig_lost": "the rig stopped answering",
        "limit": f"a limit was exceeded ({rest})",
        "inversion": f"the model inversion failed ({rest})",
        "rig_holding": f"the rig refused a setpoint ({rest})",
        "rig_diverged": f"the rig does not follow ({rest})",
        "rig_claimed": f"the rig obeys another controller ({rest})",
        "foreign_setpoints": f"another controller sends setpoints ({rest})",
    }
    return words.get(kind, reason)


def banner(tab_operates: bool, granted: bool, holder_words: str, source: str) -> tuple[str, str]:
    """One tab's mode: (text, colour). ``tab_operates``: this tab pressed Take control and was
    granted it (``granted``) or is taking it; ``holder_words``: who holds the lease in words
    ("" for nobody)."""
    if tab_operates and granted:
        return f"You operate ({source})", "green"
    if tab_operates:
        return "Taking control ...", "blue"
    if holder_words:
        return f"Watching: {holder_words} operates", "blue"
    return "Nobody operates: press Take control to steer", "amber"


def numbers(s: P.ControllerState, speed_m_s: float, commanded_m_s: float | None, v_max: float | None,
            preset: str, seen: Seen) -> str:  # fmt: skip
    """The figures an operator uses, as markdown lines."""
    x, y, th = s.ee_measured
    cmd = f"{commanded_m_s * 1e3:.0f} mm/s commanded · " if commanded_m_s is not None else ""
    limit = f" · speed limit {v_max * 1e3:.0f} mm/s" if v_max is not None else ""
    age = seen.age_ms
    age_text = "n/a" if not math.isfinite(age) else _coloured(f"{age:.0f} ms", age, AGE_AMBER_MS, AGE_RED_MS)
    t = s.timing
    lat = t.command_latency_p99_us * 1e-3
    lat_text = (
        _coloured(f"{t.command_latency_p50_us * 1e-3:.1f} / {lat:.1f} ms", lat, LATENCY_AMBER_MS, LATENCY_RED_MS)
        if t.command_latency_p99_us > 0
        else "n/a"
    )
    rig = "connected" if s.rig_connected else "**lost**"
    hand = f" · nearest hand {100 * s.critical_distance_m:.1f} cm from the arm" if s.critical_distance_m < 1e5 else ""
    return (
        f"end-effector x {x:.3f} m · y {y:.3f} m · θ {math.degrees(th):.1f}°{hand}  \n"
        f"{cmd}{speed_m_s * 1e3:.0f} mm/s actual{limit} · preset {preset}  \n"
        f"picture {age_text} old · command → setpoint {lat_text} (p50 / p99) · rig {rig}"
    )


def _coloured(text: str, value: float, amber: float, red: float) -> str:
    if value >= red:
        return f'<span style="color:#c22;font-weight:bold">{text}</span>'
    if value >= amber:
        return f'<span style="color:#d80;font-weight:bold">{text}</span>'
    return text


def diagnostics(s: P.ControllerState, state_hz: float, drawn_hz: float) -> str:
    """Everything for developers, as markdown."""
    t = s.timing
    cp, hand = s.critical_pair
    crit = (
        f"critical distance {100 * s.critical_distance_m:.1f} cm (control point {cp}, hand {hand})"
        if s.critical_distance_m < 1e5
        else "critical distance: no hand"
    )
    dropped = ", ".join(f"{k} {v}" for k, v in sorted(s.dropped.items()) if v) or "none"
    return (
        f"status `{s.status}`: {s.status_detail or '-'} · feasibility factor x{s.command_scale:.2f}  \n"
        f"eq. 1 factors a {s.braking[0]:.2f} · b {s.braking[1]:.2f} · γ {s.braking[2]:.2f} · b_Π {s.b_pi:.2f}  \n"
        f"{crit}  \n"
        f"inversion {s.mode} · input stale {s.stale_input} · lease {s.authority or '-'}  \n"
        f"step {t.p50_us:.0f}/{t.p99_us:.0f} µs (p50/p99) · period error p99 {t.period_error_p99_us:.0f} µs · "
        f"overruns {t.overruns} · lost periods {t.lost_periods}  \n"
        f"rig silences p99 {t.rig_gap_p99_us / 1e3:.1f} ms, max {t.rig_gap_max_us / 1e3:.1f} ms  \n"
        f"states {state_hz:.0f} Hz · scene updates sent {drawn_hz:.0f} Hz · dropped: {dropped}"
    )
