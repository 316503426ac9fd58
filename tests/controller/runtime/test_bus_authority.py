"""Every e-stop acts, and only the operator resets or commands: a real controller and rig, two
real consoles (:class:`console.link.ConsoleLink`), the command line and a spoofing session, all
on one Zenoh bus (issue 15, items 1 and 2)."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from processes import Bus, Operator, reset_until_clear, running_system

from console.link import ConsoleLink
from controller.wire import protocol as P
from controller.wire.bus import BusOptions

pytestmark = pytest.mark.slow


def _cli(port: int, prefix: str, *args: str) -> subprocess.CompletedProcess:
    bus = ["--prefix", prefix, "--connect", f"tcp/127.0.0.1:{port}"]
    return subprocess.run(
        [sys.executable, "-m", "controller.cli", *args, *bus], capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def system():
    with running_system() as system:
        yield system


def _dropped(bus: Bus, reason: str) -> int:
    return bus.latest().dropped.get(reason, 0)


def _reset_as_operator(bus: Bus) -> None:
    reset_until_clear(bus)
    bus.send("console/lease", P.Lease(**bus.auth(), action="release", duration_s=0.0))
    bus.wait_for(lambda s: s.authority == "", timeout=2.0)


def test_every_e_stop_acts_whichever_sender_used_its_seq_before(system):
    """The command line's e-stop (seq 0), then each of two fresh consoles' first press (seq 0
    too): every one latches, and none is ever dropped as a repeat, whatever its sender and seq
    say."""
    bus, port, prefix = system
    opts = BusOptions(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",))
    cli = _cli(port, prefix, "estop", "--reason", "from the command line")
    assert cli.returncode == 0, cli.stderr
    assert "from the command line" in bus.wait_for(lambda s: s.estop, 2.0).estop_reason
    _reset_as_operator(bus)
    consoles = [ConsoleLink(opts), ConsoleLink(opts)]
    try:
        time.sleep(0.5)  # routes to the controller
        for k, console in enumerate(consoles):
            dup0 = _dropped(bus, "duplicate")
            console.estop(f"console {k} first press")  # seq 0 of a new sender
            s = bus.wait_for(lambda s: s.estop, 2.0)
            assert f"console {k} first press" in s.estop_reason
            _reset_as_operator(bus)
            assert _dropped(bus, "duplicate") == dup0  # nothing of it taken for a repeat
        # the poisoned dedup (issue 25): while latched, a third party sends an e-stop in the
        # name of console 0 with seq 2^63 - 1; after the reset, console 0's next press latches
        bus.send("controller/estop", P.EStop(sender="intruder", seq=1, stamp_ns=time.monotonic_ns(), reason="x"))
        bus.wait_for(lambda s: s.estop, 2.0)
        dup0 = _dropped(bus, "duplicate")
        poison = P.EStop(sender=consoles[0].sender, seq=2**63 - 1, stamp_ns=time.monotonic_ns(), reason="poison")
        bus.send("controller/estop", poison)
        time.sleep(0.1)
        _reset_as_operator(bus)
        consoles[0].estop("the next press")
        assert "the next press" in bus.wait_for(lambda s: s.estop, 2.0).estop_reason
        assert _dropped(bus, "duplicate") == dup0
        _reset_as_operator(bus)
    finally:
        for c in consoles:
            c.close()


def test_only_the_lease_holder_resets_commands_and_sets_parameters(system):
    """With an operator driving: a foreign e-stop latches, but a foreign reset, a command spoofed
    with the holder's published id, the command line's reset and a foreign parameter set are all
    refused and counted; the robot does not move again until the operator resets."""
    bus, port, prefix = system
    intruder = Bus(f"tcp/127.0.0.1:{port}", prefix)
    try:
        with Operator(bus, (0.01, 0.0, 0.0)):
            holder = bus.wait_for(lambda s: s.authority != "" and not s.stale_input, 2.0).authority
            assert holder == "test-console"
            h = {"sender": "intruder", "seq": 1, "stamp_ns": time.monotonic_ns()}
            intruder.send("controller/estop", P.EStop(**h, reason="foreign e-stop"))
            bus.wait_for(lambda s: s.estop, 2.0)
            refused0 = _dropped(bus, "no_authority")
            # a reset with no token, and one with the holder's published id but a guessed token
            intruder.send("controller/reset", P.Reset(sender="intruder", seq=2, stamp_ns=time.monotonic_ns()))
            spoof = {"sender": holder, "seq": 10_000, "stamp_ns": time.monotonic_ns(), "token": "x" * 32}
            intruder.send("controller/reset", P.Reset(**spoof))
            intruder.send(
                "console/cmd", P.OperatorCommand(**spoof, velocity=(0.05, 0.0, 0.0), source="gamepad", deadman=True)
            )
            reply = _params(intruder, {"avoidance.rho_m": 0.2, "braking.enabled": False}, sender="intruder")
            assert not reply.ok and "no_authority" in reply.errors["request"], reply.errors
            cli = _cli(port, prefix, "reset", "--timeout", "1")
            # refused because the operator holds the lease -- or, if the operator's thread starved
            # past the lease while the command line started (measured once, the suite's compiles on
            # the other core), because a reset needs the lease: refused either way
            assert cli.returncode == 1 and "refused" in cli.stderr, cli.stderr
            assert "test-console holds the lease" in cli.stderr or "nobody holds the lease" in cli.stderr, cli.stderr
            time.sleep(0.3)
            s = bus.latest()
            assert s.estop and "foreign e-stop" in s.estop_reason
            # 2 resets, 1 command, 1 parameter set, the command line's lease take (and its reset)
            assert s.dropped.get("no_authority", 0) - refused0 >= 5, s.dropped
            values = _params(bus, {}, op="get").values
            assert values["avoidance.rho_m"] != 0.2 and values["braking.enabled"] is True
            # the operator resets: only now may the robot move again
            reset_until_clear(bus)
    finally:
        intruder.close()


def test_the_command_line_resets_when_nobody_operates(system):
    bus, port, prefix = system
    bus.wait_for(lambda s: s.authority == "", 2.0)
    assert _cli(port, prefix, "estop").returncode == 0
    bus.wait_for(lambda s: s.estop, 2.0)
    cli = _cli(port, prefix, "reset")
    assert cli.returncode == 0, cli.stderr
    s = bus.wait_for(lambda s: not s.estop, 2.0)
    assert np.all(np.isfinite(s.y_desired))


def _params(bus: Bus, values: dict, op: str = "set", sender: str | None = None) -> P.ParamsReply:
    """One parameter query as the test console (with its token), or as ``sender`` (without)."""
    h = bus.auth() if sender is None else {**bus.header(), "sender": sender}
    req = P.ParamsRequest(**h, op=op, values=values)
    replies = list(bus.session.get(P.key(bus.opts.prefix, "controller/params"), payload=P.encode(req), timeout=5.0))
    assert replies and replies[0].ok is not None
    return P.decode(bytes(replies[0].ok.payload.to_bytes()), P.ParamsReply)


def test_only_the_holders_hands_reach_the_rigs_camera(system):
    """A console without the lease sends a hand: the controller drops it and the rig's simulated
    camera never sees it (no phantom marker); the holder's hand is seen."""
    bus, port, prefix = system
    intruder = Bus(f"tcp/127.0.0.1:{port}", prefix, sender="intruder")
    hand = P.Hand(hand_id=7, position=(1.0, 0.6), velocity=(0.0, 0.0), radius=0.05)
    try:
        bus.wait_for(lambda s: s.authority == "", 2.0)
        for _ in range(20):
            intruder.send("console/hands", P.Hands(**intruder.auth(), hands=[hand]))
            time.sleep(0.02)
        time.sleep(0.3)  # camera frames at ~100 Hz, delayed ~10 ms
        s = bus.latest()
        assert not s.markers and not s.hands, (s.markers, s.hands)
        with Operator(bus, (0.0, 0.0, 0.0)):
            bus.wait_for(lambda s: s.authority == bus.sender, 2.0)
            bus.send("console/hands", P.Hands(**bus.auth(), hands=[hand]))
            s = bus.wait_for(lambda s: any(m[0] == 7 for m in s.markers), 2.0)
            assert [h[:2] for h in s.hands] == [pytest.approx([1.0, 0.6])]
            bus.send("console/hands", P.Hands(**bus.auth(), hands=[]))
    finally:
        intruder.close()
