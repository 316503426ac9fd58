"""The protocol: every message round-trips; garbage is refused with a reason, never crashes;
docs/protocol.md names every message, field and key."""

from __future__ import annotations

import math
import random
from pathlib import Path

import msgspec
import pytest

from controller.wire import protocol as P

DOC = (Path(__file__).resolve().parents[3] / "docs" / "protocol.md").read_text()


def _examples() -> list[P.Message]:
    h = {"sender": "test-1", "seq": 7, "stamp_ns": 123456789}
    return [
        P.OperatorCommand(**h, velocity=(0.1, -0.05, 0.2), source="gamepad", deadman=True),
        P.Hands(**h, hands=[P.Hand(hand_id=1, position=(1.1, 0.4), velocity=(0.0, 0.1), radius=0.03)]),
        P.Lease(**h, action="take", duration_s=0.5),
        P.EStop(**h, reason="operator pressed e-stop"),
        P.Reset(**h),
        P.ParamsRequest(**h, op="set", values={"rho_m": 0.35, "weights": [0.9, 1.1, 0.8, 0.5]}, force=False),
        P.ParamsReply(**h, ok=False, values={"rho_m": 0.29}, errors={"sigma": "must be > 0"}),
        P.ParamsReply(
            **h,
            ok=True,
            values={"avoidance.rho_m": 0.29},
            specs={"avoidance.rho_m": P.ParamSpec(group="avoidance", label="rho", unit="m", kind="float", maximum=1.0)},
            zero_dynamics=P.ZeroDynamicsInfo(
                weights=(0.9, 1.1, 0.8, 0.5), eigenvalues=[(-0.8, 12.0)], minimum_phase=True, max_real_part=-0.8
            ),
        ),
        P.ActuatorSetpoint(**h, position=(0.01, -0.02, 0.3), velocity=(0.1, 0.0, -0.2), token="c" * 32),
        P.ControllerEvent(**h, kind="estop", text="E-STOP latched by console (pid 4242)", wall_time_s=1.8e9),
        P.ParamsValues(
            **h, values={"avoidance.rho_m": 0.29, "feasibility.mode": "closest"}, preset="table3",
            changed_by="console-1-ab", previous={"avoidance.rho_m": 0.3},
        ),  # fmt: skip
        P.RecorderStatus(
            **h, state="failed", file="/tmp/s.mcap", bytes_written=65536, messages=120,
            error="cannot write /tmp/s.mcap: the disk is full",
        ),  # fmt: skip
        P.RigMeasurement(
            **h,
            t_s=1.25,
            encoders=(0.01, -0.02, 0.3, -1.19),
            strains=(1e-5, -2e-4),
            currents=(1.0, -0.5, 0.1),
            camera=P.CameraSample(
                t_capture_s=1.247, ee_pose=(1.27, 0.57, 0.7), markers=[P.Marker(hand_id=1, position=(1.1, 0.4))]
            ),
            controller="controller-1",
            foreign_setpoints=2,
        ),
        P.ControllerState(
            **h,
            mode="flexible",
            estop=False,
            estop_reason="",
            stale_input=False,
            rig_connected=True,
            authority="console-1",
            y_desired=(1.27, 0.57, 0.7),
            y_model=(1.27, 0.57, 0.7),
            ee_measured=(1.27, 0.57, 0.7),
            q=[0.0] * 7,
            control_points=[(1.27, 0.57)] * 5,
            critical_distance_m=0.3,
            critical_pair=(0, 0),
            b_pi=1.0,
            braking=(1.0, 1.0, 1.0),
            residuals=(1e-12, 1e-12),
            timing=P.StepTiming(
                p50_us=40.0, p99_us=90.0, max_us=200.0, period_error_p50_us=3.0, period_error_p99_us=20.0, overruns=0
            ),
            dropped={"malformed": 0},
            links=[[(0.0, 0.0), (0.15, -0.39)]] * 3,
            y_unavoided=(1.27, 0.57, 0.7),
            hands=[(1.1, 0.4, 0.0)],
            markers=[(1, 1.1, 0.4)],
            zone_radius_m=0.35,
            joints=[(0.0, 0.0), (0.61, 0.0), (0.155, -0.391), (0.914, 0.26), (1.275, 0.57)],
            ranges=(0.2, 0.12, 1.6),
            reset_verdict=P.ResetVerdict(sender="console-1", seq=3, result="moving", detail="a moves at 12.0 mm/s"),
        ),
    ]


def test_every_message_type_has_an_example_and_round_trips():
    examples = _examples()
    assert {type(m) for m in examples} == set(P.MESSAGES)
    for m in examples:
        assert P.decode(P.encode(m), type(m)) == m
        assert P.decode(P.encode(m)) == m  # also through the union decoder


def test_the_document_names_every_message_field_and_key():
    for cls in P.MESSAGES:
        info = msgspec.inspect.type_info(cls)
        assert f"`{info.tag}`" in DOC, cls.__name__
        for f in info.fields:
            assert f"`{f.name}`" in DOC, f"{cls.__name__}.{f.name}"
    for nested in (P.Hand, P.Marker, P.CameraSample, P.StepTiming, P.ParamSpec, P.ZeroDynamicsInfo):
        for f in msgspec.inspect.type_info(nested).fields:
            assert f"`{f.name}`" in DOC, f"{nested.__name__}.{f.name}"
    for name in P.KEYS:
        assert f"`{name}`" in DOC
    for reason in ("malformed", "out_of_bounds", "wrong_type", "wrong_version"):
        assert f"`{reason}`" in DOC


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d.update(velocity=[math.nan, 0.0, 0.0]), "out_of_bounds"),
        (lambda d: d.update(velocity=[math.inf, 0.0, 0.0]), "out_of_bounds"),
        (lambda d: d.update(velocity=[1e6, 0.0, 0.0]), "out_of_bounds"),
        (lambda d: d.update(velocity=[0.0, 0.0]), "malformed"),
        (lambda d: d.update(schema=2), "wrong_version"),
        (lambda d: d.update(source="telepathy"), "malformed"),
        (lambda d: d.pop("deadman"), "malformed"),
        (lambda d: d.update(extra=1), "malformed"),
        (lambda d: d.update(type="hands"), "wrong_type"),
    ],
)
def test_bad_payloads_are_refused_with_their_reason(mutate, reason):
    raw = msgspec.msgpack.decode(P.encode(_examples()[0]))
    mutate(raw)
    with pytest.raises(P.ProtocolError) as err:
        P.decode(msgspec.msgpack.encode(raw), P.OperatorCommand)
    assert err.value.reason == reason


def test_fuzzed_payloads_never_escape_as_anything_but_protocol_errors():
    rng = random.Random(1)
    good = [P.encode(m) for m in _examples()]
    outcomes = {"ok": 0}
    for i in range(10_000):
        base = bytearray(rng.choice(good))
        kind = i % 4
        if kind == 0:
            payload = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64)))
        elif kind == 1:
            payload = bytes(base[: rng.randint(0, len(base))])  # truncated
        elif kind == 2:
            for _ in range(rng.randint(1, 4)):
                base[rng.randrange(len(base))] = rng.getrandbits(8)  # bit rot
            payload = bytes(base)
        else:
            payload = bytes(base) + bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 8)))
        try:
            P.decode(payload, P.OperatorCommand)
            outcomes["ok"] += 1
        except P.ProtocolError as exc:
            outcomes[exc.reason] = outcomes.get(exc.reason, 0) + 1
    assert sum(outcomes.values()) == 10_000
    assert set(outcomes) <= {"ok", "malformed", "out_of_bounds", "wrong_type", "wrong_version"}


def test_keys_live_under_the_prefix():
    assert P.key("flexteleop/rigA", "controller/setpoint") == "flexteleop/rigA/controller/setpoint"
    with pytest.raises(P.ProtocolError):
        P.key("flexteleop/rigA", "controller/nothing")


def test_the_protocol_module_imports_neither_controller_nor_rig_code_but_the_error_hierarchy():
    import ast

    tree = ast.parse(Path(P.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    project = {m for m in imported if m and m.split(".")[0] in ("rigsim", "controller")}
    assert project == {"rigsim.errors"}, project
