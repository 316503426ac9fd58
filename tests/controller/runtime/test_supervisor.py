"""Every rule of the supervisor, without a bus or a clock (times are given in ns)."""

from __future__ import annotations

import math

import pytest

from controller.runtime.authority import TOKEN_MIN_CHARS
from controller.runtime.supervisor import Limits, Supervisor
from rigsim.plant import RigStatus

MS = 1_000_000  # [ns]
TOKEN = "t" * TOKEN_MIN_CHARS


@pytest.fixture()
def limits(rig_cfg) -> Limits:
    return Limits.from_config(rig_cfg)


@pytest.fixture()
def sup(limits) -> Supervisor:
    return Supervisor(limits, watchdog_s=0.2, rig_timeout_s=0.05)


def test_limits_are_the_rig_ranges_with_the_margin(rig_cfg, limits):
    act, lim = rig_cfg.actuators, rig_cfg.limits
    assert limits.full_range == (act.a.range_m, act.b.range_m, act.gamma.range_rad)
    for r, full in zip(limits.range, limits.full_range, strict=True):
        assert r == pytest.approx(full * (1.0 - lim.range_margin))
    assert limits.speed_max == (
        lim.slider_speed_max_m_per_s,
        lim.slider_speed_max_m_per_s,
        lim.rotary_speed_max_rad_per_s,
    )


def test_the_limit_rule_trips_just_beyond_each_bound_and_on_nan(limits):
    ra, rb, rg = limits.range
    assert limits.position_trip("desired actuator", (ra, -rb, rg)) is None  # on the bound: allowed
    assert "a = " in limits.position_trip("desired actuator", (ra * 1.0001, 0.0, 0.0))
    assert "gamma" in limits.position_trip("measured actuator", (0.0, 0.0, -rg * 1.0001, 0.0))
    assert limits.position_trip("desired actuator", (math.nan, 0.0, 0.0)) is not None
    va, _, vg = limits.speed_max
    assert limits.speed_trip((va, 0.0, -vg)) is None
    assert "b'" in limits.speed_trip((0.0, -va * 1.001, 0.0))
    assert limits.strain_trip((limits.strain_max, 0.0)) is None
    assert "link 3" in limits.strain_trip((0.0, limits.strain_max * 1.01))


def test_a_desired_state_beyond_the_limits_latches_and_is_not_sent(sup, limits):
    assert sup.check_desired((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert not sup.check_desired((0.0, 0.0, 0.0), (limits.speed_max[0] * 1.01, 0.0, 0.0))
    assert sup.estop_reason.startswith("limit: desired actuator speed a'")
    # the first reason stays
    assert not sup.check_desired((limits.range[0] * 2, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert sup.estop_reason.startswith("limit: desired actuator speed")


def test_measured_actuators_and_strains_latch(sup, limits):
    sup.check_measured((0.0, 0.0, 0.0, -1.2), (0.0, 0.0))
    assert sup.estop_reason == ""
    sup.check_measured((0.0, limits.range[1] * 1.01, 0.0, -1.2), (0.0, 0.0))
    assert "measured actuator b" in sup.estop_reason


def test_the_rig_link_latches_rig_lost_only_after_the_rig_was_seen(sup):
    assert not sup.rig_link(False, 0, 10 * MS)  # never seen: not connected, nothing latched
    assert sup.estop_reason == ""
    assert sup.rig_link(True, 100 * MS, 120 * MS)
    assert sup.rig_link(True, 100 * MS, 149 * MS)
    assert not sup.rig_link(True, 100 * MS, 150 * MS)  # 50 ms without a measurement
    assert sup.estop_reason == "rig_lost"


def test_the_watchdog_and_the_lease_decide_whether_a_command_counts(sup):
    sup.accept_lease("console-1", TOKEN, "take", 0.5, 0)
    assert sup.command_fresh("console-1", TOKEN, 0, 199 * MS)
    assert not sup.command_fresh("console-1", TOKEN, 0, 200 * MS)  # older than the watchdog
    assert not sup.command_fresh("console-1", "x" * 20, 0, 10 * MS)  # not the holder's token
    sup.accept_lease("console-1", TOKEN, "release", 0.0, 20 * MS)
    assert not sup.command_fresh("console-1", TOKEN, 15 * MS, 20 * MS)  # released: stops at once


def _at_rest(sup: Supervisor, t0_s: float, seconds: float, q=(0.01, -0.02, 0.3), noise_counts: int = 3) -> float:
    """Feed ``seconds`` of 1 kHz measurements of a robot at rest at ``q`` from rig time ``t0_s``:
    the sliders' last micrometre toggling, gamma back-driven by link 3's 2 Hz bending by
    ``noise_counts`` counts, both quantised as the encoders are; the end time [s]."""
    count = 2 * math.pi / 2**17  # [rad]: one gamma count
    n = round(seconds * 1e3)
    for k in range(n):
        t = t0_s + k * 1e-3
        gamma = q[2] + round(noise_counts * math.sin(2 * math.pi * 2.0 * t)) * count
        sup.measured(t, (q[0] + (k % 2) * 1e-6, q[1], gamma, 0.0))
    return t0_s + n * 1e-3


def _period(sup: Supervisor, t_ms: float) -> None:
    sup.begin(round(t_ms * MS))


def test_a_reset_clears_only_at_measured_rest_after_the_latch_was_held_and_shown(sup):
    _period(sup, 0)
    assert sup.accept_estop("cli", 0, "from the command line") is None
    assert sup.accept_reset("intruder", 1, "", 0) == "no_authority"
    sup.accept_lease("console-1", TOKEN, "take", 0.5, 0)
    assert sup.accept_reset("console-1", 1, TOKEN, 1 * MS) is None
    # 5 ms after the latch, never shown in a state: too soon, whatever the robot does
    _period(sup, 5)
    assert sup.take_reset(rig_connected=True)[0] == "too_soon"
    sup.published(estop_shown=True)
    _period(sup, 150)
    # the robot still moves at 60 mm/s by its encoders (what the controller commands is zero while latched)
    for k in range(100):
        sup.measured(k * 1e-3, (0.06 * k * 1e-3, 0.0, 0.0, 0.0))
    why, detail = sup.take_reset(rig_connected=True)
    assert why == "moving" and "a moves at 60.0 mm/s" in detail
    # at rest, but for less than REST_HOLD_S: still refused
    t = _at_rest(sup, 0.1, 0.15)
    assert sup.take_reset(rig_connected=True)[0] == "moving"
    t = _at_rest(sup, t, 0.1)
    assert sup.take_reset(rig_connected=False)[0] == "no_rig"
    before = sup.estops_acted
    assert sup.accept_estop("console-2", 0, "pressed in the same period") is None
    assert sup.estops_acted == before + 1
    assert sup.take_reset(rig_connected=True)[0] == "estop_after_reset"
    _period(sup, 400)
    assert sup.take_reset(rig_connected=True) is None
    assert sup.estop_reason == ""
    assert sup.take_reset(rig_connected=True)[0] == "not_latched"
    assert sup.accept_reset("console-1", 1, TOKEN, 2 * MS) == "duplicate"  # the holder's repeat acts once


def test_an_e_stop_is_never_dropped_whatever_its_sender_and_seq_say(sup):
    """The poisoned dedup: a third party sends an e-stop as the holder with seq 2^63 - 1 while
    latched; after the reset, the holder's own next e-stops (seq 0, 1) still latch."""
    _period(sup, 0)
    assert sup.accept_estop("console-1", 0, "first") is None
    assert sup.accept_estop("console-1", 2**63 - 1, "poison") is None
    assert sup.estop_reason == "estop: first"  # the first reason stays
    sup.accept_lease("console-1", TOKEN, "take", 0.5, 0)
    sup.published(estop_shown=True)
    _at_rest(sup, 0.0, 0.3)
    _period(sup, 300)
    assert sup.accept_reset("console-1", 0, TOKEN, 300 * MS) is None
    assert sup.take_reset(rig_connected=True) is None
    for seq in (0, 1):
        _period(sup, 400 + seq)
        assert sup.accept_estop("console-1", seq, "pressed again") is None
        assert sup.estop_reason == "estop: pressed again"


def test_a_repeated_e_stop_only_holds_the_latch(sup):
    _period(sup, 0)
    for _ in range(3):  # the command line's repeats
        assert sup.accept_estop("cli", 0, "the same") is None
    assert sup.estop_reason == "estop: the same" and sup.estops_acted == 3


def test_rest_is_measured_through_the_encoders_quantisation_and_lost_on_a_restart(sup):
    rest = sup.rest
    assert rest.rest_s() == 0.0 and "no speed" in rest.moving_detail()
    t = _at_rest(sup, 0.0, 0.5, noise_counts=5)  # link 3's bending back-drives gamma a few counts
    assert rest.rest_s() == pytest.approx(0.5, abs=2 * rest.window_s)
    for k in range(60):  # 2 mm/s on b: moving
        sup.measured(t + k * 1e-3, (0.01, -0.02 + 2e-3 * k * 1e-3, 0.3, 0.0))
    assert rest.rest_s() == 0.0 and "b moves at 2.0 mm/s" in rest.moving_detail()
    t = _at_rest(sup, 1.0, 0.3)
    assert rest.rest_s() > 0.2
    sup.measured(0.001, (0.01, -0.02, 0.3, 0.0))  # a restarted rig: its time goes back
    assert rest.rest_s() == 0.0
    sup.measured(0.002, (math.nan, 0.0, 0.0, 0.0))
    assert rest.rest_s() == 0.0


def test_bad_timeouts_are_refused(limits):
    with pytest.raises(ValueError, match="watchdog_s"):
        Supervisor(limits, watchdog_s=0.0, rig_timeout_s=0.05)
    with pytest.raises(ValueError, match="watchdog_s"):
        Supervisor(limits, watchdog_s=0.2, rig_timeout_s=math.inf)


def test_parameters_come_from_the_holder_and_the_safety_groups_only_from_it(sup):
    names = ["avoidance.rho_m", "filters.desired_cutoff_hz", "feasibility.enabled"]
    nobody = sup.params_refusal("anyone", "", names, now_ns=0)
    assert set(nobody) == {"avoidance.rho_m", "feasibility.enabled"}  # the safety groups need the lease
    assert "take control" in nobody["feasibility.enabled"]
    assert sup.params_refusal("anyone", "", ["filters.desired_cutoff_hz"], now_ns=0) is None
    sup.accept_lease("console-1", TOKEN, "take", 0.5, 0)
    assert "console-1 holds" in sup.params_refusal("anyone", "", names, now_ns=MS)["request"]
    assert sup.params_refusal("console-1", TOKEN, names, now_ns=MS) is None


# --- the rig's report against what this controller commanded (check_rig) -------------------------
ME = "controller-1"


def _check(sup: Supervisor, status: RigStatus, encoders, setpoint, k: int) -> None:
    """The rig's report of period ``k``: rig time k ms, the controller's time k ms."""
    sup.check_rig(status, ME, encoders, setpoint, k * 1e-3, k * MS)


def _rig(**kw) -> RigStatus:
    return RigStatus(**{"controller": ME, **kw})


def test_a_rig_that_follows_its_controller_latches_nothing(sup):
    for k in range(300):
        _check(sup, _rig(), (0.005, -0.009, 0.09), (0.0, 0.0, 0.0), k)  # within the bound
    _check(sup, RigStatus(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 301)  # no claim (in-process rig)
    assert sup.estop_reason == ""


def test_foreign_setpoints_reported_by_the_rig_latch(sup):
    _check(sup, _rig(foreign_setpoints=3), (0, 0, 0), (0, 0, 0), 0)  # before this controller: baseline
    _check(sup, _rig(foreign_setpoints=3), (0, 0, 0), (0, 0, 0), 1)
    assert sup.estop_reason == ""
    _check(sup, _rig(foreign_setpoints=5), (0, 0, 0), (0, 0, 0), 2)
    assert sup.estop_reason == "foreign_setpoints: the rig dropped 2 setpoints of another sender"


def test_a_restarted_rig_counts_foreign_setpoints_from_zero(sup):
    _check(sup, _rig(foreign_setpoints=7), (0, 0, 0), (0, 0, 0), 0)
    _check(sup, _rig(foreign_setpoints=0), (0, 0, 0), (0, 0, 0), 1)  # a new rig process
    assert sup.estop_reason == ""
    _check(sup, _rig(foreign_setpoints=1), (0, 0, 0), (0, 0, 0), 2)
    assert sup.estop_reason.startswith("foreign_setpoints: the rig dropped 1 ")


def test_a_rig_claimed_by_another_controller_latches(sup):
    _check(sup, RigStatus(controller="controller-2"), (0, 0, 0), (0, 0, 0), 0)
    assert sup.estop_reason == "rig_claimed: the rig obeys controller-2, not this controller"


def test_a_rig_holding_on_a_refused_setpoint_latches_with_its_reason(sup):
    _check(sup, _rig(holding=True, reason="jump: a jumped to 0.05 from 0.0"), (0, 0, 0), (0.05, 0, 0), 0)
    assert sup.estop_reason == "rig_holding: jump: a jumped to 0.05 from 0.0"


def test_a_rig_waiting_for_its_controller_is_no_fault_until_the_motion_leaves_it(sup):
    """controller_lost: this controller stalled beyond the rig's timeout, has just started, or its
    setpoints are late on a loaded machine; its next setpoint claims the rig again. At rest that
    is harmless however long; a commanded motion that goes on without the rig departs from it."""
    lost = RigStatus(holding=True, reason="controller_lost: no setpoint of its controller for 20 ms")
    for k in range(500):
        _check(sup, lost, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), k)
    assert sup.estop_reason == ""
    for k in range(500, 601):
        _check(sup, lost, (0.0, 0.0, 0.0), (0.02, 0.0, 0.0), k)
    assert sup.estop_reason.startswith("rig_diverged: a 20 mm from its setpoint")


@pytest.mark.parametrize(
    ("axis", "offset", "text"),
    [(0, 0.0101, "a 10.1 mm"), (1, -0.02, "b 20 mm"), (2, 0.2, "gamma 0.2 rad"), (0, math.nan, "a nan mm")],
)
def test_encoders_away_from_the_setpoint_for_0_1_s_latch(sup, axis, offset, text):
    enc = [0.0, 0.0, 0.0]
    enc[axis] = offset
    for k in range(99):  # 98 ms beyond the bound: the servo may still catch up
        _check(sup, _rig(), enc, (0.0, 0.0, 0.0), k)
    assert sup.estop_reason == ""
    _check(sup, _rig(), enc, (0.0, 0.0, 0.0), 100)
    assert sup.estop_reason.startswith(f"rig_diverged: {text} from its setpoint for 0.1 s"), sup.estop_reason


def test_a_departure_that_recovers_starts_the_time_again(sup):
    for k in range(90):
        _check(sup, _rig(), (0.02, 0, 0), (0, 0, 0), k)
    _check(sup, _rig(), (0.0, 0, 0), (0, 0, 0), 90)  # back within the bound
    for k in range(91, 180):
        _check(sup, _rig(), (0.02, 0, 0), (0, 0, 0), k)
    assert sup.estop_reason == ""


def test_the_time_departed_counts_in_the_rigs_time_a_starved_rig_is_no_fault(sup):
    """A rig starved of the CPU: its reports come 5 ms apart in the controller's time but only
    1 ms apart in its own (it runs one period each): 99 reports away from the setpoint, 99 ms of
    its time, no latch, although half a second passed for the controller."""
    for k in range(99):
        sup.check_rig(_rig(), ME, (0.02, 0.0, 0.0), (0.0, 0.0, 0.0), k * 1e-3, 5 * k * MS)
    assert sup.estop_reason == ""


def test_a_stall_of_the_controller_restarts_the_time_departed(sup):
    """The controller stalls 50 ms: what the rig reports then is its silence; the count starts
    again from its first report after the stall."""
    for k in range(60):
        _check(sup, _rig(), (0.02, 0.0, 0.0), (0.0, 0.0, 0.0), k)
    for k in range(110, 200):  # 50 ms later; 90 ms more of reports
        _check(sup, _rig(), (0.02, 0.0, 0.0), (0.0, 0.0, 0.0), k)
    assert sup.estop_reason == ""
    for k in range(200, 211):
        _check(sup, _rig(), (0.02, 0.0, 0.0), (0.0, 0.0, 0.0), k)
    assert sup.estop_reason.startswith("rig_diverged")


def test_a_drained_backlog_of_old_reports_restarts_the_time_departed(sup):
    """After the controller's stall it reads the rig's queued reports 32 at a time: each one it
    sees is 32 ms of rig time after the last: the count starts with reports a period apart."""
    for j in range(10):
        sup.check_rig(_rig(), ME, (0.02, 0.0, 0.0), (0.0, 0.0, 0.0), 32e-3 * j, j * MS)
    assert sup.estop_reason == ""
