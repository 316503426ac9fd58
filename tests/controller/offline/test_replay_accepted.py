"""``flexteleop replay`` replays only what the controller accepted (issue 25): the operator-lease
holder's commands and hands with its token, decided by the controller's own supervisor at the
recorder's receive times; e-stops latch the replay, and only the holder's reset clears them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from replay_writer import TOKEN_B, A, B, Recorder, operator_session

from controller.cli import main
from controller.offline.replay import replay_input
from controller.wire import protocol as P


def _pair(tmp_path):
    """The same session recorded without and with the refused messages of others."""
    out = []
    for others in (False, True):
        rec = Recorder(tmp_path / f"session-{'others' if others else 'clean'}.mcap")
        operator_session(rec, others=others)
        out.append(rec.close())
    return out


def test_refused_commands_and_hands_are_not_replayed(tmp_path, rig_cfg):
    clean, mixed = (replay_input(p, rig=rig_cfg) for p in _pair(tmp_path))
    # the replayed input is A's alone: the same samples and hands as the recording without the others
    assert np.array_equal(mixed.scenario.samples, clean.scenario.samples)
    assert mixed.scenario.duration_s == clean.scenario.duration_s
    assert len(mixed.scenario.hands) == len(clean.scenario.hands) == 1
    assert np.array_equal(mixed.scenario.hands[0].waypoints, clean.scenario.hands[0].waypoints)
    assert not np.any(np.isin(mixed.scenario.samples[:, 1], [0.05, -0.05, 0.04, 0.07]))
    acc = mixed.accepted
    assert acc.accepted == {"console/lease": 9, "console/cmd": 200, "console/hands": 20}
    # B with A's token, A's id with B's token or none (3 x 200), B without a lease after the release (50)
    assert acc.refused["console/cmd"] == {"no_authority": 650}
    assert acc.refused_senders == {B: 250, A: 400}
    assert acc.refused["console/lease"] == {"no_authority": 8}  # B's takes while A holds the lease
    assert acc.refused["console/hands"] == {"no_authority": 20}
    # A's 200 commands at 10 ms, then zero from A's release at 2.0 s (t = 0 at A's first command)
    s = clean.scenario.samples
    assert s.shape == (201, 4)
    assert np.allclose(s[:200, 0], 0.01 * np.arange(200), atol=1e-9)
    assert np.allclose(s[:200, 1], 0.002 * (np.arange(200) % 7) - 0.006)
    assert s[200, 0] == pytest.approx(2.0 - 0.0001, abs=1e-9) and not np.any(s[200, 1:])


def test_a_lease_that_lapses_stops_the_command_at_once(tmp_path, rig_cfg):
    """A takes a 0.5 s lease once and commands for 1 s: the commands after the lease's end are
    refused, and the input is zero from its end (not the watchdog's 0.2 s after the last)."""
    rec = Recorder(tmp_path / "lapse.mcap")
    rec.lease(0.0)
    for k in range(100):
        rec.cmd(0.0001 + 0.01 * k, 0.01)
    inp = replay_input(rec.close(), rig=rig_cfg)
    sc = inp.scenario
    assert sc.operator_velocity(0.45)[0] == 0.01
    assert sc.operator_velocity(0.5 - 0.0001 + 1e-6)[0] == 0.0  # the lease's end, on A's clock
    assert inp.accepted.accepted["console/cmd"] == 50
    assert inp.accepted.refused["console/cmd"] == {"no_authority": 50}


@pytest.mark.parametrize(("lease_at", "first_acts"), [(0.0004, True), (0.0012, False)])
def test_a_lease_in_the_period_of_the_first_command_is_in_force_for_it(tmp_path, rig_cfg, lease_at, first_acts):
    """The controller polls the lease before the commands each 1 ms period: a lease received
    0.3 ms after the first command, in the same period, lets it act; in the next period, not."""
    rec = Recorder(tmp_path / "order.mcap")
    rec.setpoint(0.0)  # the periods count from the file's first message
    rec.cmd(0.0001, 0.02)
    rec.lease(lease_at)
    for k in range(1, 20):
        rec.cmd(0.0001 + 0.01 * k, 0.01)
    inp = replay_input(rec.close(), rig=rig_cfg)
    assert (inp.scenario.samples[0, 1] == 0.02) == first_acts
    assert inp.accepted.accepted["console/cmd"] == 19 + first_acts


def _estop_session(rec: Recorder, reset_at: float) -> int:
    """A commands 0.01 m/s for 3 s (lease renewed); someone's e-stop at 1.0 s; B's reset at
    1.5 s; A's reset at ``reset_at``; returns A's reset's seq."""
    seq = -1
    for k in range(300):
        t = 0.01 * k
        if k % 25 == 0:
            rec.lease(t)
        rec.cmd(t + 0.0001, 0.01)
        if k == 100:
            rec.estop(t + 0.0005)
            rec.estop(t + 0.0006)  # the command line sends each e-stop more than once
        if k == 150:
            rec.reset(t + 0.0005, sender=B, token=TOKEN_B)
        if abs(t - reset_at) < 1e-9:
            seq = rec.reset(t + 0.0005)
    return seq


def test_an_estop_latches_the_replay_and_only_the_holders_reset_clears_it(tmp_path, rig_cfg):
    rec = Recorder(tmp_path / "estop.mcap")
    seq = _estop_session(rec, reset_at=2.0)
    # the controller's verdict on A's reset, in its next state
    rec.state(2.01, estop=False, verdict=P.ResetVerdict(sender=A, seq=seq, result="cleared"))
    inp = replay_input(rec.close(), rig=rig_cfg)
    sc, acc = inp.scenario, inp.accepted
    v = [sc.operator_velocity(t)[0] for t in (0.9, 1.1, 1.7, 1.99, 2.1, 2.9)]
    assert v == [0.01, 0.0, 0.0, 0.0, 0.01, 0.01]
    assert acc.refused["controller/reset"] == {"no_authority": 1}  # B does not hold the lease
    assert acc.resets == {"cleared": 1}
    assert acc.accepted["controller/estop"] == 2
    assert len(acc.estops) == 1  # the repeat kept the latch
    e = acc.estops[0]
    assert e["t_s"] == pytest.approx(1.0004, abs=1e-9) and e["cleared_s"] == pytest.approx(2.0004, abs=1e-9)
    assert acc.commands_during_estop == 100
    # the run's result says the recorded e-stop latched (the lockstep runner latched nothing itself)
    result = inp.annotate({"estop": None})
    assert result["estop"]["reason"] == "estop" and result["estop"]["recorded"] is True
    assert result["estop"]["t_s"] == pytest.approx(1.0004, abs=1e-9)
    assert result["replay"]["resets"] == {"cleared": 1}


@pytest.mark.parametrize(
    ("reset_at", "moving", "verdict"),
    [(2.0, False, "cleared"), (2.0, True, "moving"), (1.05, False, "too_soon")],
)
def test_without_a_recorded_verdict_the_supervisor_decides_on_the_recorded_encoders(
    tmp_path, rig_cfg, reset_at, moving, verdict
):
    """No verdict in the states (an older controller's): the supervisor's reset rules on the
    recorded rig measurements (1 kHz) and states (50 Hz, showing the e-stop once latched)."""
    rec = Recorder(tmp_path / "rest.mcap")
    _estop_session(rec, reset_at=reset_at)
    for k in range(3000):
        t = 0.001 * k + 0.0008
        rec.measurement(t, a=0.01 * t if moving else 0.0)  # 10 mm/s, or at rest
        if k % 20 == 0:
            rec.state(t, estop=1.0 < t)
    inp = replay_input(rec.close(), rig=rig_cfg)
    acc = inp.accepted
    assert acc.resets == {verdict: 1}
    after = inp.scenario.operator_velocity(reset_at + 0.5)[0]
    assert after == (0.01 if verdict == "cleared" else 0.0)
    assert (acc.estops[0]["cleared_s"] is None) == (verdict != "cleared")


def test_cross_check_with_the_recorded_authority(tmp_path, rig_cfg):
    """States that name A while the replay has A holding agree; states naming B do not."""
    rec = Recorder(tmp_path / "authority.mcap")
    operator_session(rec, others=True)
    for k in range(90):
        rec.state(0.02 * k + 0.005, authority=A if k < 80 else B)
    acc = replay_input(rec.close(), rig=rig_cfg).accepted
    assert acc.states_checked == 90
    assert acc.authority_mismatches == 10 and acc.estop_mismatches == 0
    assert any("authority disagrees" in w and "10 of its 90" in w for w in acc.warnings())


def test_cli_replay_with_refused_commands_gives_the_clean_run(tmp_path, capsys):
    """The whole replay (lockstep run) of the session with the others' refused messages equals
    the run of A's messages alone."""
    results = []
    for path in _pair(tmp_path):
        assert main(["replay", str(path), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        results.append(out)
    clean, mixed = results
    for r in results:
        del r["wall_time_s"], r["scenario"], r["replay"]
    assert mixed == clean
    assert clean["estop"] is None
