"""Impossible times in a recording (issue 25): a message stamped 2**62 ns must not make the
replay allocate for 146 years. Rows with an impossible receive time are skipped and counted, an
impossible stamp falls back to the receive time, and a file whose timeline is impossible (or
too long to replay) is refused with a message and exit code 2, no traceback."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest
from replay_writer import WALL0_NS, Recorder, operator_session

from controller.cli import main
from controller.offline.accepted import MAX_SPAN_S
from controller.offline.replay import replay_input
from rigsim.errors import ConfigError

HUGE = 2**62  # [ns]: 146 years


def _clean(tmp_path):
    rec = Recorder(tmp_path / "clean.mcap")
    operator_session(rec, others=False)
    return replay_input(rec.close())  # (the default rig)


def _with_garbage(tmp_path, rows):
    """The operator session with garbage rows ``rows(rec)`` at their places in the file."""
    rec = Recorder(tmp_path / "garbage.mcap")
    operator_session(rec, others=False)
    rows(rec)
    return rec.close()


def test_rows_with_an_impossible_receive_time_are_skipped_and_counted(tmp_path, rig_cfg):
    def garbage(rec):
        rec.setpoint(0.0, log_ns=HUGE)  # 146 years: beyond a day from the recording's middle
        rec.cmd(1.0005, 0.5, log_ns=0)  # the epoch
        rec.cmd(1.0006, 0.6, log_ns=WALL0_NS + round(5 * 3600e9))  # 5 h off its neighbours

    path = _with_garbage(tmp_path, garbage)
    clean = _clean(tmp_path)  # (the modules imported before memory is traced)
    tracemalloc.start()
    try:
        inp = replay_input(path, rig=rig_cfg)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6  # [bytes]: nothing sized by a time
    assert inp.accepted.skipped == {"controller/setpoint": 1, "console/cmd": 2}
    (line,) = inp.accepted.warnings()
    assert "3 of 232 messages have an impossible receive time" in line and "skipped" in line
    assert np.array_equal(inp.scenario.samples, clean.scenario.samples)
    assert inp.scenario.duration_s == clean.scenario.duration_s < 4.0


def test_a_command_stamped_2_62_ns_is_timed_by_its_receive_time(tmp_path, rig_cfg):
    path = _with_garbage(tmp_path, lambda rec: rec.cmd(1.0055, 0.003, stamp_ns=HUGE))
    inp = replay_input(path, rig=rig_cfg)
    assert inp.accepted.stamps_ignored == 1
    assert "1 commands carry a stamp inconsistent" in inp.accepted.warnings()[0]
    sc = inp.scenario
    assert sc.duration_s < 4.0
    t = 1.0055 - 0.0001  # its receive time from the first command's
    assert sc.operator_velocity(t + 1e-6)[0] == 0.003
    assert sc.operator_velocity(t - 1e-6)[0] != 0.003


@pytest.mark.parametrize("n", [300, 3000], ids=["one-offset", "sliding-offset"])
def test_stamps_time_commands_through_the_recorders_jitter(tmp_path, rig_cfg, n):
    """Commands made every 10 ms (their stamps) and received with up to +-4 ms of jitter: the
    replay's samples are 10 ms apart (to the sliding offset median's steps), not the receive
    times' spread; with fewer commands than the median's window, exactly."""
    rec = Recorder(tmp_path / "jitter.mcap")
    rng = np.random.default_rng(3)
    jitter = rng.uniform(-0.004, 0.004, n)
    for k in range(n):
        t = 0.01 * k + 0.005
        if k % 25 == 0:
            rec.lease(t - 0.005)
        rec.cmd(t, 0.001 * (k % 2), stamp_ns=10_000_000 * k, log_ns=WALL0_NS + round((t + jitter[k]) * 1e9))
    inp = replay_input(rec.close(), rig=rig_cfg)
    assert inp.accepted.stamps_ignored == 0
    dt = np.diff(inp.scenario.samples[:n, 0])
    assert np.max(np.abs(np.diff(jitter))) > 7e-3
    assert np.max(np.abs(dt - 0.01)) < (1e-9 if n < 2001 else 2e-4), np.max(np.abs(dt - 0.01))


@pytest.mark.parametrize("case", ["mostly-garbage", "back-by-hours"])
def test_an_impossible_timeline_is_refused_with_a_message(tmp_path, rig_cfg, capsys, case):
    rec = Recorder(tmp_path / f"{case}.mcap", in_order=True)
    if case == "mostly-garbage":
        operator_session(rec, others=False)
        for k in range(300):  # more garbage than messages: there is no timeline to trust
            rec.setpoint(0.0, log_ns=(k * 7_919_000_000_000_017) % HUGE)
        match = "timeline is impossible: only"
    else:
        for k in range(100):
            rec.setpoint(0.01 * k)
        for k in range(50):  # a block of rows 2 h before the rest, in the middle of the file
            rec.setpoint(0.01 * k - 7200.0)
        for k in range(100):
            rec.setpoint(1.0 + 0.01 * k)
        match = r"timeline is impossible: the receive time goes back 7201\.0 s at message 100 "
    path = rec.close()
    with pytest.raises(ConfigError, match=match):
        replay_input(path, rig=rig_cfg)
    assert main(["replay", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "flexteleop replay: error:" in captured.err and "timeline is impossible" in captured.err
    assert "Traceback" not in captured.err


def test_a_replay_longer_than_an_hour_is_refused(tmp_path, rig_cfg):
    """A legitimate gap (a suspended machine: every later row moves) is a possible timeline,
    but replaying 2 h would keep ~6 GB of lockstep logs: refused, with its length."""
    rec = Recorder(tmp_path / "long.mcap")
    for t0 in (0.0, 7200.0):
        rec.lease(t0)
        for k in range(20):
            rec.cmd(t0 + 0.001 + 0.01 * k, 0.01)
    with pytest.raises(ConfigError, match=r"spans 2\.00 h; a replay runs at most 1 h"):
        replay_input(rec.close(), rig=rig_cfg)


def test_cli_replays_a_file_with_a_few_garbage_rows_and_says_how_many(tmp_path, capsys):
    """The issue's reproduction end to end: a message received at 2**62 ns and a command stamped
    2**62 ns (the old replay sized its run by that stamp: 33.6 TiB)."""

    def garbage(rec):
        rec.setpoint(0.0, log_ns=HUGE)
        rec.cmd(1.0055, 0.003, stamp_ns=HUGE)

    assert main(["replay", str(_with_garbage(tmp_path, garbage)), "--json"]) == 0
    captured = capsys.readouterr()
    assert "flexteleop replay: warning: 1 of 231 messages have an impossible receive time" in captured.err
    assert "flexteleop replay: warning: 1 commands carry a stamp inconsistent" in captured.err
    result = json.loads(captured.out)
    assert result["replay"]["skipped_impossible_time"] == {"controller/setpoint": 1}
    assert result["replay"]["stamps_ignored"] == 1
    assert result["replay_warnings"] and result["estop"] is None
    assert result["sim_time_s"] < 4.0
    assert MAX_SPAN_S == 86_400.0
