"""``flexteleop params get [NAME] | set NAME VALUE`` against a real controller and rig on the bus
(issue 27, item 5): it lists the values, sets one under a lease of its own (refused while another
sender operates), says why a value is bad, and ``--json`` parses."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from processes import Operator, running_system

from controller.runtime.tools import parse_value
from controller.wire import protocol as P

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def system():
    with running_system() as system:
        yield system


def _params(port: int, prefix: str, *args: str) -> subprocess.CompletedProcess:
    bus = ["--prefix", prefix, "--connect", f"tcp/127.0.0.1:{port}"]
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", "params", *args, *bus], capture_output=True, text=True, timeout=60
    )


def test_get_lists_all_and_one_and_set_shows_old_to_new(system):
    bus, port, prefix = system
    bus.wait_for(lambda s: s.authority == "", 2.0)
    every = _params(port, prefix, "get", "--json")
    assert every.returncode == 0, every.stderr
    values = json.loads(every.stdout)["values"]
    assert {"avoidance.enabled", "braking.a.h", "filters.gamepad_cutoff_hz", "inversion.mode"} <= set(values)
    text = _params(port, prefix, "get")
    assert text.returncode == 0 and "filters.gamepad_cutoff_hz" in text.stdout and "Hz" in text.stdout
    old = values["avoidance.v_max_m_per_s"]
    new = round(old * 0.5, 3)
    # a safety group: needs the lease, which the tool takes itself
    s = _params(port, prefix, "set", "avoidance.v_max_m_per_s", str(new))
    assert s.returncode == 0, s.stderr
    assert f"avoidance.v_max_m_per_s: {old:g} -> {new:g} m/s" in s.stdout
    one = _params(port, prefix, "get", "avoidance.v_max_m_per_s", "--json")
    assert json.loads(one.stdout)["values"] == {"avoidance.v_max_m_per_s": new}
    off = _params(port, prefix, "set", "braking.enabled", "off", "--json")
    assert json.loads(off.stdout) == {"ok": True, "name": "braking.enabled", "old": True, "new": False, "unit": ""}
    back = _params(port, prefix, "set", "braking.enabled", "true")
    assert back.returncode == 0 and "braking.enabled: false -> true" in back.stdout
    assert _params(port, prefix, "set", "avoidance.v_max_m_per_s", str(old)).returncode == 0
    bus.wait_for(lambda s: s.authority == "", 2.0)  # each set released its lease


def test_refused_while_another_sender_operates(system):
    bus, port, prefix = system
    with Operator(bus, (0.0, 0.0, 0.0)):
        bus.wait_for(lambda s: s.authority == bus.sender, 2.0)
        s = _params(port, prefix, "set", "filters.gamepad_cutoff_hz", "2.0")
        assert s.returncode == 1
        assert f"refused: {bus.sender} holds the lease" in s.stderr
        got = _params(port, prefix, "get", "filters.gamepad_cutoff_hz", "--json")  # asking needs no lease
        assert got.returncode == 0 and json.loads(got.stdout)["values"]["filters.gamepad_cutoff_hz"] != 2.0
    bus.send("console/lease", P.Lease(**bus.auth(), action="release", duration_s=0.0))
    bus.wait_for(lambda s: s.authority == "", 2.0)


def test_bad_values_and_unknown_names_say_why(system):
    bus, port, prefix = system
    bus.wait_for(lambda s: s.authority == "", 2.0)
    far = _params(port, prefix, "set", "filters.gamepad_cutoff_hz", "50")
    assert far.returncode == 1 and "filters.gamepad_cutoff_hz: 50 is outside [0.1, 10] Hz" in far.stderr
    word = _params(port, prefix, "set", "braking.enabled", "maybe", "--json")
    assert word.returncode == 1 and "give true or false" in json.loads(word.stdout)["error"]
    typo = _params(port, prefix, "get", "filters.gamepad_cutof_hz")
    assert typo.returncode == 1 and "did you mean filters.gamepad_cutoff_hz" in typo.stderr
    # the controller's own verdict per field: a stable return filter only (a negative a_f)
    ret = _params(port, prefix, "set", "filters.return_a_f_per_s", "-0.05", "--json")
    assert ret.returncode == 0, ret.stderr
    assert _params(port, prefix, "set", "filters.return_a_f_per_s", str(json.loads(ret.stdout)["old"])).returncode == 0


def test_values_parse_by_the_specs_kind():
    floats = P.ParamSpec(group="g", label="l", kind="floats", minimum=0.0, maximum=1.0)
    assert parse_value("p", "0.1, 0.2 0.3", floats, [0.0, 0.0, 0.0]) == [0.1, 0.2, 0.3]
    with pytest.raises(ValueError, match="takes 3 numbers"):
        parse_value("p", "0.1,0.2", floats, [0.0, 0.0, 0.0])
    choice = P.ParamSpec(group="g", label="l", kind="choice", choices=["1", "-1"])
    assert parse_value("n", "-1", choice, 1) == -1
    mode = P.ParamSpec(group="g", label="l", kind="choice", choices=["flexible", "rigid"])
    assert parse_value("m", "rigid", mode, "flexible") == "rigid"
    with pytest.raises(ValueError, match="one of flexible, rigid"):
        parse_value("m", "soft", mode, "flexible")
