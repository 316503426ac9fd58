"""Scenario files that say what is wrong (issue 12, item 6): every mistake is a ConfigError
naming the file and the dotted key, numbers printed plainly, never a numpy traceback."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from controller.offline.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict
from rigsim.config import load_rig_config
from rigsim.errors import ConfigError

HEAD = 'name = "t"\nduration_s = 4.0\n'
OPERATOR = '[operator]\nsource = "gamepad"\n'
HAND = "[[hands]]\nid = 1\nwaypoints = [[0.0, 1.5, 0.3], [2.0, 1.4, 0.3]]\n"


@pytest.fixture(scope="module")
def rig():
    return load_rig_config()


def load_text(tmp_path, text: str, **kw):
    """Load ``text`` as a scenario file the way the CLI does (a path)."""
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(path, **kw), path


def error(tmp_path, text: str, key: str, **kw) -> ConfigError:
    """The ConfigError of ``text``: it names the file and ``key``, prints no numpy type, and
    scenario_from_dict of the same table raises the same error."""
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_scenario(path, **kw)
    err = info.value
    msg = str(err)
    assert err.key == key, msg
    assert err.source == str(path) and msg.startswith(f"{path}: {key}: "), msg
    assert "np." not in msg and "float64" not in msg and "array(" not in msg, msg
    with pytest.raises(ConfigError) as again:
        scenario_from_dict(tomllib.loads(text), "from-dict.toml", kw.get("rig"))
    assert again.value.key == key and str(again.value) == msg.replace(str(path), "from-dict.toml")
    return err


def test_a_valid_small_file_loads(tmp_path, rig):
    sc, path = load_text(tmp_path, HEAD + OPERATOR + "segments = [[0.5, 1.0, 0.01, 0.0, 0.0]]\n" + HAND, rig=rig)
    assert sc.file == str(path) and sc.source == "gamepad" and sc.segments.shape == (1, 5)
    assert sc.rest_s == 1.0 and sc.hands[0].waypoints.shape == (2, 3)


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        (HEAD + "durations = 3\n", "durations", ["unknown key", "duration_s", "rest_s"]),
        (HEAD + OPERATOR + "segmnets = [[0.5, 1.0, 0.1, 0.0, 0.0]]\n",
         "operator.segmnets", ["did you mean 'segments'", "samples"]),
        (HEAD + OPERATOR + "ellipse = {t0 = 0.5, a_m = 0.02, b_m = 0.01, period_s = 2.0, rounds = 1, axis = 3}\n",
         "operator.ellipse.axis", ["unknown key", "axis_deg"]),
        (HEAD + HAND + "[[hands]]\nid = 2\nwaypoint = [[0.0, 1.0, 0.3]]\n",
         "hands[1].waypoint", ["did you mean 'waypoints'"]),
        (HEAD + HAND + "radius = 0.1\n", "hands[0].radius", ["radius_m", "profile"]),
    ],
)  # fmt: skip
def test_unknown_keys_are_named_with_the_allowed_ones(tmp_path, text, key, words):
    msg = str(error(tmp_path, text, key))
    for w in words:
        assert w in msg


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        # a two-number waypoint row: no numpy traceback, the row and its expected shape
        (HEAD + "[[hands]]\nwaypoints = [[0.0, 1.5, 0.3], [1.0, 1.5, 0.3], [2.0, 1.4]]\n",
         "hands[0].waypoints[2]", ["[t, x, y]", "3 finite numbers", "[2.0, 1.4]"]),
        (HEAD + HAND + "[[hands]]\nid = 2\nwaypoints = [[0.0, 1.5, 0.3], [1.0, 1.5, 0.3], [2.0, 1.4]]\n",
         "hands[1].waypoints[2]", ["[t, x, y]"]),
        (HEAD + OPERATOR + "segments = [[0, 1, 0.1]]\n",
         "operator.segments[0]", ["[t0, t1, vx, vy, omega]", "(3 numbers)"]),
        (HEAD + OPERATOR + "samples = [[0.0, 0.1, 0.0, 0.0], [1.0, 0.1, 0.0, 0.0, 0.0]]\n",
         "operator.samples[1]", ["[t, vx, vy, omega]", "m/s"]),
        (HEAD + OPERATOR + 'segments = [[0, 1, "fast", 0, 0]]\n', "operator.segments[0]", ["vx", "a string \"fast\""]),
        (HEAD + OPERATOR + "segments = [[0, 1, nan, 0, 0]]\n", "operator.segments[0]", ["vx", "finite", "nan"]),
        (HEAD + OPERATOR + "segments = [[0, 1, inf, 0, 0]]\n", "operator.segments[0]", ["inf"]),
        (HEAD + OPERATOR + "segments = [0.5, 1.0, 0.1, 0.0, 0.0]\n", "operator.segments[0]", ["expected a row"]),
        (HEAD + OPERATOR + "segments = {t0 = 0.5}\n", "operator.segments", ["a list of rows", "a table"]),
        (HEAD + "[[hands]]\nwaypoints = {t = 0.0}\n", "hands[0].waypoints", ["a list of rows [t, x, y]", "a table"]),
        (HEAD + "[[hands]]\nwaypoints = []\n", "hands[0].waypoints", ["at least one"]),
        (HEAD + "[[hands]]\nid = 1\n", "hands[0].waypoints", ["missing"]),
        (HEAD + "start = [0.0, 0.0]\n", "start", ["[a, b, gamma]", "m, m, rad"]),
        (HEAD + 'start = [0.0, "x", 0.0]\n', "start", ["b [m]", "\"x\""]),
        (HEAD + 'rest_s = "4"\n', "rest_s", ["finite number", "a string \"4\""]),
        ('name = "t"\nduration_s = "4"\n', "duration_s", ["a string \"4\""]),
        ('name = "t"\nduration_s = true\n', "duration_s", ["a boolean true"]),
        ('duration_s = 4.0\n', "name", ["missing"]),
        ('name = 3\nduration_s = 4.0\n', "name", ["string"]),
        (HEAD + 'operator = "gamepad"\n', "operator", ["a table [operator]"]),
        (HEAD + OPERATOR + "ellipse = [1, 2]\n", "operator.ellipse", ["a table"]),
        (HEAD + OPERATOR + 'ellipse = {t0 = 0.5, a_m = "big", b_m = 0.01, period_s = 2.0, rounds = 1}\n',
         "operator.ellipse.a_m", ["[m]", "\"big\""]),
        (HEAD + OPERATOR + "ellipse = {t0 = 0.5, a_m = 0.02, period_s = 2.0, rounds = 1}\n",
         "operator.ellipse.b_m", ["missing"]),
        (HEAD + "hands = {id = 1}\n", "hands", ["list of tables", "[[hands]]"]),
        (HEAD + "hands = [3]\n", "hands[0]", ["a table [[hands]]"]),
        (HEAD + "[[hands]]\nid = 1.5\nwaypoints = [[0.0, 1.0, 0.3]]\n", "hands[0].id", ["integer", "1.5"]),
        (HEAD + HAND + "[[hands]]\nid = 1\nwaypoints = [[0.0, 1.0, 0.3]]\n", "hands[1].id", ["already", "hands[0]"]),
        (HEAD + HAND + "radius_m = 1.5\n", "hands[0].radius_m", ["1.5", "[0.0, 1.0)"]),
        (HEAD + HAND + 'profile = "cubic"\n', "hands[0].profile", ["linear, min-jerk", "\"cubic\""]),
        (HEAD + OPERATOR.replace("gamepad", "joystick"), "operator.source", ["gamepad, mouse, script"]),
        (HEAD + 'preset = "table9"\n', "preset", ["table3", "known"]),
    ],
)  # fmt: skip
def test_rows_and_types_say_what_is_expected(tmp_path, text, key, words):
    msg = str(error(tmp_path, text, key))
    for w in words:
        assert w in msg, msg
    assert "Traceback" not in msg


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        (HEAD + "rest_s = 5.0\n", "rest_s", ["5.0 s is longer than the run", "duration_s = 4.0 s"]),
        (HEAD + "rest_s = 0.0\n", "rest_s", ["out of range"]),
        ('name = "t"\nduration_s = 0.0\n', "duration_s", ["0.0 is out of range", "(0.0, 3600.0]"]),
        ('name = "t"\nduration_s = -1\n', "duration_s", ["-1.0 is out of range"]),
        ('name = "t"\nduration_s = 7200\n', "duration_s", ["7200.0"]),
        (HEAD + OPERATOR + "segments = [[0.5, 1.0, 0.1, 0, 0], [2.0, 1.5, 0.1, 0, 0]]\n",
         "operator.segments[1]", ["t1 = 1.5 s must be after t0 = 2.0 s"]),
        (HEAD + OPERATOR + "segments = [[-0.5, 1.0, 0.1, 0, 0]]\n",
         "operator.segments[0]", ["t0 = -0.5 s is negative"]),
        (HEAD + OPERATOR + "segments = [[4.0, 5.0, 0.1, 0, 0]]\n",
         "operator.segments[0]", ["not before the end", "4.0"]),
        (HEAD + OPERATOR + "samples = [[1.0, 0.1, 0, 0], [0.5, 0, 0, 0]]\n", "operator.samples[1]",
         ["0.5 s is before the previous row's 1.0 s"]),
        (HEAD + OPERATOR + "samples = [[-1.0, 0.1, 0, 0]]\n", "operator.samples[0]", ["-1.0"]),
        (HEAD + "[[hands]]\nwaypoints = [[1.0, 1.5, 0.3], [0.5, 1.5, 0.3]]\n",
         "hands[0].waypoints[1]", ["must not decrease"]),
        (HEAD + "[[hands]]\nwaypoints = [[-0.1, 1.5, 0.3]]\n", "hands[0].waypoints[0]", ["t = -0.1 s is negative"]),
        (HEAD + "[[hands]]\nwaypoints = [[0.0, 1.5, 0.3]]\nappear_s = 2.0\nleave_s = 1.0\n", "hands[0].leave_s",
         ["1.0 s must be later than appear_s = 2.0 s"]),
        (HEAD + "[[hands]]\nwaypoints = [[0.0, 1.5, 0.3]]\nappear_s = -1.0\n", "hands[0].appear_s", ["-1.0"]),
        (HEAD + OPERATOR + "ellipse = {t0 = 0.5, a_m = 0.02, b_m = 0.01, period_s = 0.0, rounds = 1}\n",
         "operator.ellipse.period_s", ["0.0 is out of range"]),
        (HEAD + OPERATOR + "ellipse = {t0 = 0.5, a_m = 0.02, b_m = 0.01, period_s = 2.0, rounds = -1}\n",
         "operator.ellipse.rounds", ["-1.0"]),
        (HEAD + OPERATOR + "ellipse = {t0 = 9.0, a_m = 0.02, b_m = 0.01, period_s = 2.0, rounds = 1}\n",
         "operator.ellipse.t0", ["9.0", "[0.0, 4.0)"]),
    ],
)  # fmt: skip
def test_times_and_durations_are_checked(tmp_path, text, key, words):
    msg = str(error(tmp_path, text, key))
    for w in words:
        assert w in msg, msg


def test_start_beyond_an_actuator_range_names_file_and_key(tmp_path, rig):
    # slider b's range is 0.12 m (x 0.98 supervised): 0.2 m is beyond it
    msg = str(error(tmp_path, HEAD + "start = [0.0, 0.2, 0.0]\n", "start", rig=rig))
    assert "b = 0.2 m" in msg and "0.12" in msg, msg
    msg = str(error(tmp_path, HEAD + "start = [0.0, 0.0, -3.0]\n", "start", rig=rig))
    assert "gamma = -3.0 rad" in msg, msg
    # the margin: inside the full range, beyond the supervised one (the run would trip at once)
    b = rig.actuators.b.range_m * (1.0 - rig.limits.range_margin / 2)
    assert "range_margin" in str(error(tmp_path, HEAD + f"start = [0.0, {b!r}, 0.0]\n", "start", rig=rig))
    # without a rig config the ranges are not known, so the file loads
    sc, path = load_text(tmp_path, HEAD + "start = [0.0, 0.2, 0.0]\n")
    with pytest.raises(ConfigError, match="start") as info:
        sc.check_rig(rig)
    assert info.value.source == str(path)


def test_numbers_print_plainly_whatever_the_input_type():
    base = {"name": "x", "duration_s": np.float64(2.0)}
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({**base, "rest_s": np.float64(2.5)})
    assert str(info.value) == "<dict>: rest_s: 2.5 s is longer than the run (duration_s = 2.0 s)"
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({**base, "hands": [{"waypoints": np.array([[0.0, 1.0], [1.0, 2.0]])}]})
    assert "[0.0, 1.0]" in str(info.value) and "np." not in str(info.value)
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({**base, "start": np.array([0.0, 0.2, 0.0])}, rig=load_rig_config())
    assert str(info.value).startswith("<dict>: start: b = 0.2 m is beyond the rig's range +-0.1176 m")


def test_code_built_dicts_and_defaults():
    sc = scenario_from_dict({"name": "short", "duration_s": 0.6})
    assert sc.rest_s == 0.6  # the default rest_s is the whole run when it is shorter than 1 s
    assert sc.segments.shape == (0, 5) and sc.samples.shape == (0, 4) and sc.hands == ()
    assert sc.preset == "table3" and np.array_equal(sc.start, np.zeros(3)) and sc.file == "<dict>"
    with pytest.raises(ConfigError, match=r"^<dict>: <root>: expected a table"):
        scenario_from_dict(["name"])  # type: ignore[arg-type]


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_every_asset_scenario_loads_and_starts_inside_the_rig(path, rig):
    sc = load_scenario(path.stem, rig=rig)
    assert sc.name == path.stem and sc.file == str(path)
    assert 0 < sc.rest_s <= sc.duration_s
    assert dataclasses.replace(sc, file="").file == ""
