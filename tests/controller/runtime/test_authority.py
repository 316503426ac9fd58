"""The operator lease and the per-sender reset deduplication, without a bus."""

from __future__ import annotations

import pytest

from controller.runtime.authority import MAX_LEASE_S, TOKEN_MIN_CHARS, OperatorLease, SignalDeduplicator

TOKEN = "a" * TOKEN_MIN_CHARS
OTHER = "b" * TOKEN_MIN_CHARS
S = 1_000_000_000  # [ns] per second


def test_the_holder_commands_with_its_token_and_nobody_else_does():
    lease = OperatorLease()
    assert lease.authorize("console-1", TOKEN, 0) == "no_authority"  # nobody holds it yet
    assert lease.take("console-1", TOKEN, 0.5, 0) is None
    assert lease.authorize("console-1", TOKEN, S // 4) is None
    # the published sender id with another (or no) token: a spoof
    assert lease.authorize("console-1", OTHER, S // 4) == "no_authority"
    assert lease.authorize("console-1", "", S // 4) == "no_authority"
    assert lease.authorize("console-2", TOKEN, S // 4) == "no_authority"
    assert lease.holder(S // 4) == "console-1"


def test_a_held_lease_cannot_be_taken_or_released_by_another_sender():
    lease = OperatorLease()
    lease.take("console-1", TOKEN, 0.5, 0)
    assert lease.take("console-2", OTHER, 0.5, S // 10) == "no_authority"
    assert lease.take("console-1", OTHER, 0.5, S // 10) == "no_authority"  # the holder's id, wrong token
    assert lease.release("console-2", OTHER, S // 10) == "no_authority"
    assert lease.holder(S // 10) == "console-1"
    assert lease.release("console-1", TOKEN, S // 10) is None
    assert lease.holder(S // 10) == ""
    assert lease.take("console-2", OTHER, 0.5, S // 10) is None


def test_the_lease_expires_without_renewal_and_renewal_extends_it():
    lease = OperatorLease()
    lease.take("console-1", TOKEN, 0.5, 0)
    assert lease.take("console-1", TOKEN, 0.5, 4 * S // 10) is None  # renewed at 0.4 s: until 0.9 s
    assert lease.authorize("console-1", TOKEN, 8 * S // 10) is None
    assert lease.authorize("console-1", TOKEN, 10 * S // 10) == "no_authority"
    assert lease.holder(10 * S // 10) == ""
    assert lease.take("console-2", OTHER, 0.5, 10 * S // 10) is None  # free again for anyone


def test_a_lease_lapses_within_max_lease_s_whatever_duration_its_holder_asked_for():
    """A dead holder that asked for 60 s blocks the next operator (a reset) for 1 s at most."""
    lease = OperatorLease()
    assert lease.take("console-1", TOKEN, 60.0, 0) is None
    assert lease.holder(int(MAX_LEASE_S * S)) == "console-1"
    assert lease.holder(int(MAX_LEASE_S * S) + 1) == ""
    assert lease.take("reset-2", OTHER, 1.0, int(MAX_LEASE_S * S) + 1) is None


def test_a_short_token_is_refused():
    lease = OperatorLease()
    assert lease.take("console-1", "x" * (TOKEN_MIN_CHARS - 1), 0.5, 0) == "weak_token"
    assert lease.holder(0) == ""


def test_signals_are_deduplicated_per_sender_not_across_senders():
    d = SignalDeduplicator()
    assert d.is_new("cli-estop", 0)
    assert not d.is_new("cli-estop", 0)  # the command line's repeats
    assert d.is_new("console-1", 0)  # another sender's seq 0 acts (the defect of issue 15)
    assert d.is_new("console-1", 1)
    assert not d.is_new("console-1", 1)
    assert not d.is_new("console-1", 0)  # an old one, late
    assert d.is_new("cli-estop", 5)


def test_a_flood_of_senders_only_ever_makes_a_forgotten_repeat_act_again():
    d = SignalDeduplicator(capacity=4)
    assert d.is_new("real", 3)
    for k in range(4):
        assert d.is_new(f"flood-{k}", 0)
    assert d.is_new("real", 3)  # forgotten: acts once more (a reset still needs the lease and rest)
    assert not d.is_new("real", 3)
    with pytest.raises(ValueError, match="capacity"):
        SignalDeduplicator(capacity=0)
