"""Console input logic: gamepad mapping, deadman, mouse law, authority, mapping validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.inputs import (
    Authority,
    GamepadInput,
    GamepadMapping,
    GamepadReading,
    InputConfigError,
    MouseLaw,
    PadStep,
    holder_name,
)


@pytest.fixture()
def pad() -> GamepadMapping:
    return GamepadMapping.load()  # assets/gamepad.toml


def _buttons(pad, deadman: bool, **more: bool) -> dict[str, bool]:
    return {pad.deadman: deadman, **more}


def _axes(lx: float = 0.0, ly: float = 0.0, rx: float = 0.0) -> dict[str, float]:
    return {"leftx": lx, "lefty": ly, "rightx": rx, "righty": 0.0}


def test_no_deadman_no_motion(pad):
    v, deadman = pad.command(_axes(1.0, -1.0, 1.0), _buttons(pad, False))
    assert v == (0.0, 0.0, 0.0) and not deadman


def test_axes_map_to_directions_and_full_stick_is_v_max(pad):
    v, deadman = pad.command(_axes(ly=-1.0), _buttons(pad, True))  # left stick up (SDL: negative)
    assert deadman and v[0] == 0.0 and v[1] == pytest.approx(pad.v_max_m_per_s) and v[2] == 0.0
    v, _ = pad.command(_axes(lx=1.0), _buttons(pad, True))  # left stick right
    assert v[0] == pytest.approx(pad.v_max_m_per_s)
    v, _ = pad.command(_axes(rx=-1.0), _buttons(pad, True))  # right stick left: counter-clockwise
    assert v[2] == pytest.approx(pad.omega_max_rad_per_s)


def test_the_turbo_button_scales_only_with_the_deadman(pad):
    v, _ = pad.command(_axes(lx=1.0, rx=-1.0), _buttons(pad, True, **{pad.turbo: True}))
    assert v[0] == pytest.approx(pad.turbo_scale * pad.v_max_m_per_s)
    assert v[2] == pytest.approx(pad.turbo_scale * pad.omega_max_rad_per_s)
    v, deadman = pad.command(_axes(lx=1.0), {pad.turbo: True})  # RB alone does not move
    assert v == (0.0, 0.0, 0.0) and not deadman


def test_diagonal_is_clipped_in_magnitude_not_per_axis(pad):
    v, _ = pad.command(_axes(1.0, -1.0), _buttons(pad, True))
    assert math.hypot(v[0], v[1]) == pytest.approx(pad.v_max_m_per_s)
    assert v[0] == pytest.approx(v[1])  # the direction is kept


def test_deadzone_and_continuity_at_its_edge(pad):
    dz = pad.deadzone
    assert pad.command(_axes(lx=dz * 0.99), _buttons(pad, True))[0][0] == 0.0
    just_above = pad.command(_axes(lx=dz + 1e-9), _buttons(pad, True))[0][0]
    assert 0.0 < just_above < 1e-7  # rescaled: no step at the dead zone's edge


def test_garbage_axes_and_missing_names_do_not_move(pad):
    v, _ = pad.command({"leftx": math.nan, "lefty": math.inf}, _buttons(pad, True))
    assert all(math.isfinite(x) for x in v) and v[0] == 0.0
    assert pad.command({}, {}) == ((0.0, 0.0, 0.0), False)
    v, _ = pad.command(_axes(lx=5.0), _buttons(pad, True))  # out of range: clipped to 1
    assert v[0] == pytest.approx(pad.v_max_m_per_s)


def test_mapping_validation_names_the_field():
    good = {
        "deadzone": 0.1,
        "deadman": "leftshoulder",
        "turbo": "rightshoulder",
        "turbo_scale": 0.3,
        "estop": "b",
        "v_max_m_per_s": 0.1,
        "omega_max_rad_per_s": 0.5,
        "axes": {"vx": {"axis": "leftx"}, "vy": {"axis": "lefty", "scale": -1.0}, "omega": {"axis": "rightx"}},
    }
    GamepadMapping.from_dict(good)
    for bad, field in (
        ({**good, "v_max_m_per_s": 5.0}, "v_max_m_per_s"),
        ({**good, "deadzone": 0.95}, "deadzone"),
        ({**good, "deadman": 4}, "deadman"),  # a raw index: the layout's names only
        ({**good, "estop": "leftshoulder"}, "estop"),  # the deadman's button
        ({**good, "axes": {"vx": {"axis": "leftx"}}}, "axes"),
        ({**good, "axes": {**good["axes"], "vx": {"axis": "leftx", "scale": 3.0}}}, "axes.vx.scale"),
        ({**good, "axes": {**good["axes"], "vx": {"axis": 0}}}, "axes.vx.axis"),
        ({**good, "turbo_scale": 20.0}, "turbo_scale"),
        ({**good, "raw_joystick": {"buttons": {"b": -1}}}, "raw_joystick.buttons.b"),
        ({**good, "turbo_button": 5}, "turbo_button"),
    ):
        with pytest.raises(InputConfigError) as err:
            GamepadMapping.from_dict(bad)
        assert err.value.field == field


def _reading(pad, lx=0.0, deadman=False, estop=False) -> GamepadReading:
    return GamepadReading("pad", _axes(lx=lx), {pad.deadman: deadman, pad.estop: estop})


def test_a_deadman_held_when_the_pad_appears_or_the_input_changes_moves_nothing_until_released(pad):
    g = GamepadInput(pad)
    held = _reading(pad, 1.0, deadman=True)
    assert g.step(held, True) == PadStep((0.0, 0.0, 0.0), False, False)  # held from the start
    assert not g.step(_reading(pad, 1.0), True).deadman  # released once ...
    step = g.step(held, True)  # ... pressed again: moves
    assert step.deadman and step.velocity[0] == pytest.approx(pad.v_max_m_per_s)
    assert g.step(None, True) == PadStep((0.0, 0.0, 0.0), False, False)  # the pad lost: zero
    assert not g.step(held, True).deadman  # back with the deadman held: disarmed again
    g.step(_reading(pad, 1.0), False)  # the mouse steers; released and pressed on the pad ...
    g.step(held, False)
    assert not g.step(held, True).deadman  # ... then the input switched to it: must be let go first


def test_the_estop_button_acts_once_per_press_whatever_the_input(pad):
    g = GamepadInput(pad)
    presses = [g.step(_reading(pad, estop=b), False).estop for b in (False, True, True, False, True)]
    assert presses == [False, True, False, False, True]


def test_gamepad_without_a_pad_is_refused_and_the_note_says_why(pad):
    g = GamepadInput(pad)
    assert g.choose("gamepad", False) == "mouse" and "no gamepad found: staying on mouse" in g.note
    assert g.choose("gamepad", True) == "gamepad" and g.note == ""
    assert g.choose("mouse", False) == "mouse"
    assert "hold **LB** (deadman)" in pad.describe() and "**B: E-STOP**" in pad.describe()


def test_mouse_law_is_bounded_linear_near_zero_and_smooth():
    law = MouseLaw(v_max_m_per_s=0.1, e_sat_m=0.05)
    assert law.velocity((0.0, 0.0)) == (0.0, 0.0, 0.0)
    v = law.velocity((1e-4, 0.0))
    # gain v_max / e_sat, up to tanh(x)/x = 1 - x^2/3 with x = e / e_sat = 2e-3
    assert v[0] == pytest.approx(1e-4 * 0.1 / 0.05, rel=2e-6)
    far = law.velocity((3.0, 4.0))
    assert math.hypot(far[0], far[1]) <= 0.1 + 1e-12 and far[0] / far[1] == pytest.approx(0.75)
    # continuous through the series switch at 1e-9 m
    assert law.velocity((1.0001e-9, 0.0))[0] == pytest.approx(law.velocity((0.9999e-9, 0.0))[0], rel=1e-3)
    assert law.velocity((math.nan, 0.0)) == (0.0, 0.0, 0.0)
    assert abs(law.velocity((0.0, 0.0), 10.0)[2]) <= law.omega_max_rad_per_s
    with pytest.raises(InputConfigError):
        MouseLaw(v_max_m_per_s=0.0)


ME, OTHER = "console-100-aaaaaa", "console-200-bbbbbb"


def test_one_operator_at_a_time_and_a_lost_client_frees_it():
    a = Authority(ME)
    assert a.take(1, "", 0.0) == "taking" and not a.may_operate(1)  # not before the controller grants it
    assert a.observe("", 0.1) is None and not a.may_operate(1)
    assert a.observe(ME, 0.2) == ("granted", 1) and a.may_operate(1) and not a.may_operate(2)
    assert a.observe(ME, 0.3) is None  # said once
    assert a.take(2, ME, 0.4) == "other_tab"
    assert a.take(1, ME, 0.4) == "operating"  # pressed again: idempotent
    assert not a.release(2) and a.may_operate(1)
    assert a.lost(1) and a.operator is None and not a.may_operate(1)
    assert a.take(2, ME, 1.0) == "operating" and a.may_operate(2)  # the state still names this console
    assert not a.may_operate(None)


def test_a_press_while_another_holds_the_lease_is_refused_and_leaves_nothing_pending():
    a = Authority(ME)
    assert a.take(1, OTHER, 0.0) == "held"
    assert a.operator is None and not a.granted
    for t in (0.1, 5.0):  # the other releases: nobody here takes over unasked
        assert a.observe("", t) is None and a.operator is None
    assert a.take(1, "", 6.0) == "taking"  # a new press, while the lease is free
    assert a.observe(ME, 6.05) == ("granted", 1)
    assert a.take(2, None, 0.0) == "other_tab"
    assert Authority(ME).take(1, None, 0.0) == "no_controller"  # no fresh state: nothing to go by


def test_a_take_ends_when_someone_else_wins_the_lease_or_it_is_not_granted():
    a = Authority(ME)
    assert a.take(1, "", 0.0) == "taking"
    assert a.observe(OTHER, 0.02) == ("lost", 1)  # two consoles pressed at once; the other won
    assert a.operator is None and a.observe("", 0.5) is None  # and it stops asking
    assert a.take(1, "", 1.0) == "taking"
    assert a.observe(None, 1.0 + Authority.GRANT_S / 2) is None
    assert a.observe("", 1.0 + Authority.GRANT_S + 0.01) == ("not_granted", 1) and a.operator is None


def test_a_granted_console_keeps_control_through_a_link_drop_but_not_against_another_holder():
    a = Authority(ME)
    a.take(1, "", 0.0)
    a.observe(ME, 0.02)
    assert a.observe(None, 10.0) is None and a.may_operate(1)  # no state (link down): its renewals go on
    assert a.observe("", 11.0) is None and a.may_operate(1)  # its lease ran out, nobody took it: retaken
    assert a.observe(OTHER, 12.0) == ("lost", 1) and not a.may_operate(1)  # someone else took it: no fight


def test_the_holder_is_named_for_the_operator():
    assert holder_name("", ME) == "nobody"
    assert holder_name(ME, ME) == "this console"
    assert holder_name(OTHER, ME) == "another console (pid 200, bbbbbb)"
    assert holder_name("drive-4242-c0ffee") == "flexteleop drive (pid 4242, c0ffee)"
    assert holder_name("reset-7-abcdef") == "flexteleop reset (pid 7, abcdef)"
    assert holder_name("test-console") == "sender test-console"
    # an id from the bus lands in the panel's markdown: only a sender id's characters, bounded
    assert holder_name("<img src=x onerror=alert(1)>**" + "a" * 200) == "sender imgsrcxonerroralert1" + "a" * 44


def test_hand_scripts_follow_the_scenario_paths():
    """The console plays a scenario's hands along the lockstep runner's paths."""
    from console.hand_script import load_hand_script, scenario_names
    from controller.offline.scenario import load_scenario

    played = 0
    for name in scenario_names():
        sc = load_scenario(name)
        if not sc.hands:
            continue
        hands, t_end = load_hand_script(name)
        for h, ref in zip(hands, sc.hands, strict=True):
            for t in np.linspace(0.0, t_end + 1.0, 37):
                assert h.position(t) == pytest.approx(tuple(ref.position(t)), abs=1e-12)
        played += 1
    assert played >= 5
