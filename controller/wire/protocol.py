"""The bus protocol: every Zenoh payload of flexteleop as a typed, schema-checked message.

The only implementation of ``docs/protocol.md`` (a test checks that the document names every
message and field defined here). Encoding: MessagePack maps via msgspec, one map per payload,
with the key ``type`` naming the message; decoding checks types, fixed array lengths and the
numeric bounds below, so a NaN, an infinity or an absurd magnitude never gets past
:func:`decode`. Every message carries a :class:`Header`-like prefix: ``schema`` (this module's
:data:`SCHEMA_VERSION`), ``sender`` (a process id string), ``seq`` (per sender and key, from 0)
and ``stamp_ns`` (the sender's monotonic clock [ns]). Units SI; frames: inertial, x along the
rail, y into the workspace, angles counter-clockwise; actuator order (a, b, gamma).

This module imports nothing of the controller or the rig but the numba-free error hierarchy
(:mod:`rigsim.errors`): the console, the controller and a rig adapter all use it
(``console -> protocol <- controller``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, TypeVar, cast, get_args, overload

import msgspec

from rigsim.errors import FlexTeleopError

SCHEMA_VERSION = 1
DEFAULT_PREFIX = "flexteleop/rig1"

# numeric bounds: far beyond anything physical, so that only garbage is refused here; the
# controller applies the real (configurable) limits after decoding
Pos = Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)]  # [m] or [rad]: the rig is ~1 m wide
Vel = Annotated[float, msgspec.Meta(ge=-10.0, le=10.0)]  # [m/s] or [rad/s]
Small = Annotated[float, msgspec.Meta(ge=-1.0, le=1.0)]  # strain [-], radius [m]
Current = Annotated[float, msgspec.Meta(ge=-1000.0, le=1000.0)]  # [A]
Time = Annotated[float, msgspec.Meta(ge=0.0, le=1e9)]  # [s]
Stamp = Annotated[int, msgspec.Meta(ge=0)]
Seq = Annotated[int, msgspec.Meta(ge=0)]
Name = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
Text = Annotated[str, msgspec.Meta(max_length=512)]
Micros = Annotated[float, msgspec.Meta(ge=0.0, le=1e7)]  # [us]
Token = Annotated[str, msgspec.Meta(max_length=64)]  # the operator lease's secret (controller.runtime.authority)

Vec3 = tuple[Pos, Pos, Pos]
Vel3 = tuple[Vel, Vel, Vel]


class Message(msgspec.Struct, frozen=True, kw_only=True, tag_field="type", forbid_unknown_fields=True):
    """Fields every message carries."""

    schema: int = SCHEMA_VERSION
    sender: Name
    seq: Seq
    stamp_ns: Stamp


# --- console -> controller ----------------------------------------------------------------------
CommandSource = Literal["gamepad", "mouse", "script"]


class OperatorCommand(Message, tag="operator_command", frozen=True, kw_only=True):
    """Desired EE velocity [vx m/s, vy m/s, omega rad/s] from the operator with authority."""

    velocity: Vel3
    source: CommandSource
    deadman: bool
    token: Token = ""


class Hand(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    hand_id: Annotated[int, msgspec.Meta(ge=0, le=1000)]
    position: tuple[Pos, Pos]  # [m]
    velocity: tuple[Vel, Vel]  # [m/s]
    radius: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]  # [m]


class Hands(Message, tag="hands", frozen=True, kw_only=True):
    """All hands (virtual, scripted or camera-tracked) at ``stamp_ns``; an empty list: none."""

    hands: Annotated[list[Hand], msgspec.Meta(max_length=32)]
    token: Token = ""


class Lease(Message, tag="lease", frozen=True, kw_only=True):
    """Operator authority: ``take`` (or renew) for ``duration_s``, or ``release``. ``token`` is
    the taker's secret (>= 16 characters); commands, hands, resets and parameter sets must carry
    it. The controller never publishes it."""

    action: Literal["take", "release"]
    duration_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0)]
    token: Token = ""


class EStop(Message, tag="estop", frozen=True, kw_only=True):
    """Latch the emergency stop (the rig holds) with an operator-given reason. Anyone may send
    it, and every one latches (idempotent: a repeat, or one while latched, keeps the latch);
    ``sender`` and ``seq`` are labels, not looked at."""

    reason: Text


class Reset(Message, tag="reset", frozen=True, kw_only=True):
    """Clear a latched e-stop: accepted only from the lease holder (its ``token``), and it clears
    only with the robot measured at rest and the e-stop held long enough (:class:`ResetVerdict`);
    repeats (same sender, ``seq`` not above the holder's last) act once."""

    token: Token = ""


ParamValue = float | int | bool | str | list[float]


class ParamsRequest(Message, tag="params_request", frozen=True, kw_only=True):
    """Query of the parameter queryable: ``get`` all, ``set`` some (``force``: accept weights
    that are not minimum phase), or ``check`` some: validate them and, for redefinition weights,
    compute the zero dynamics at the current pose, without applying anything."""

    op: Literal["get", "set", "check"]
    values: dict[Name, ParamValue] = {}
    force: bool = False
    token: Token = ""


class ParamSpec(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """How a parameter may be set: its group (paper section), label, unit, range and step; a
    console builds its controls from these. ``choices`` lists the values of a text parameter;
    for a list parameter the range holds for every element."""

    group: Name
    label: Text
    unit: Annotated[str, msgspec.Meta(max_length=16)] = ""
    kind: Literal["float", "bool", "choice", "floats"]
    minimum: float = 0.0
    maximum: float = 0.0
    step: float = 0.0
    choices: Annotated[list[Name], msgspec.Meta(max_length=16)] = []


class ZeroDynamicsInfo(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Zero-dynamics eigenvalues [1/s] (re, im) of a set of redefinition weights at the
    current pose, and the verdict (every real part < 0)."""

    weights: tuple[float, float, float, float]
    eigenvalues: Annotated[list[tuple[float, float]], msgspec.Meta(max_length=64)]
    minimum_phase: bool
    max_real_part: float


class ParamsReply(Message, tag="params_reply", frozen=True, kw_only=True):
    """``ok`` when every field was applied (``set``) or would be (``check``); ``errors`` maps
    refused fields to the reason; ``values`` are the parameters now in force (all of them);
    ``specs`` describe them; ``zero_dynamics`` answers a weights ``check`` or ``set``."""

    ok: bool
    values: dict[Name, ParamValue]
    errors: dict[Name, Text] = {}
    specs: dict[Name, ParamSpec] = {}
    zero_dynamics: ZeroDynamicsInfo | None = None


# --- controller -> rig ---------------------------------------------------------------------------
class ActuatorSetpoint(Message, tag="actuator_setpoint", frozen=True, kw_only=True):
    """Desired actuator positions q_a,d [m, m, rad] and velocities [m/s, m/s, rad/s], 1 kHz.
    ``token``: the sending controller's claim secret (>= 16 characters): the rig obeys one
    (sender, token) at a time and drops every other setpoint as foreign."""

    position: Vec3
    velocity: Vel3
    token: Token = ""


# --- rig -> controller ---------------------------------------------------------------------------
class Marker(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    hand_id: Annotated[int, msgspec.Meta(ge=0, le=1000)]
    position: tuple[Pos, Pos]


class CameraSample(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    t_capture_s: Time  # rig clock at capture (the frame arrives ~3 ms later)
    ee_pose: Vec3  # [x m, y m, theta rad]
    markers: Annotated[list[Marker], msgspec.Meta(max_length=32)]


class RigMeasurement(Message, tag="rig_measurement", frozen=True, kw_only=True):
    """Sensors after one servo period, at rig time ``t_s``."""

    t_s: Time
    encoders: tuple[Pos, Pos, Pos, Pos]  # a [m], b [m], gamma [rad], alpha [rad]
    strains: tuple[Small, Small]  # link 2, link 3 [-]
    currents: tuple[Current, Current, Current]  # [A]
    camera: CameraSample | None = None
    holding: bool = False  # the rig refused a setpoint, or lost its controller, and holds
    reason: Text = ""
    controller: Annotated[str, msgspec.Meta(max_length=64)] = ""  # sender id holding the rig's claim, "" if none
    foreign_setpoints: Annotated[int, msgspec.Meta(ge=0)] = 0  # setpoints dropped as not the claim's, since start


# --- controller -> console -------------------------------------------------------------------------
class StepTiming(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    p50_us: Micros  # step computation time
    p99_us: Micros
    max_us: Micros
    period_error_p50_us: Micros  # lateness of the period start against its deadline
    period_error_p99_us: Micros
    overruns: Annotated[int, msgspec.Meta(ge=0)]
    periods: Annotated[int, msgspec.Meta(ge=0)] = 0  # periods since the loop started
    period_error_p99_total_us: Micros = 0.0  # the lateness p99 over all of them (5 us bins)
    caught_up: Annotated[int, msgspec.Meta(ge=0)] = 0  # periods run late to catch up (time stays true)
    lost_periods: Annotated[int, msgspec.Meta(ge=0)] = 0  # periods dropped after a stall beyond the backlog
    # the rig's silences as the loop saw them: the time between two measurements (what the
    # supervisor's rig timeout is compared with), since the loop started
    rig_gap_p99_us: Micros = 0.0
    rig_gap_max_us: Micros = 0.0
    # an operator command's stamp to its first setpoint (one machine's monotonic clock)
    command_latency_p50_us: Micros = 0.0
    command_latency_p99_us: Micros = 0.0


Point2 = tuple[Pos, Pos]


# the controller's status each period, most severe last (controller.control.status: what each means)
StatusCode = Literal[
    "ok",
    "avoiding",
    "braking",
    "accel_limited",
    "velocity_scaled",
    "position_limited",
    "evading",
    "cannot_evade",
    "avoidance_saturated",
    "stopped_for_obstacle",
    "stale_input",
    "estop",
]
STATUS_CODES: tuple[str, ...] = get_args(StatusCode)


ResetResult = Literal["cleared", "not_latched", "too_soon", "no_rig", "moving", "estop_after_reset"]


class ResetVerdict(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """What became of the last reset the controller acted on (the lease holder's): ``sender``
    and ``seq`` are the reset message's, so its sender finds its own answer in the state;
    ``result`` ``cleared``, or why the e-stop still holds (``too_soon``: latched < 0.1 s or not
    yet shown in a state; ``no_rig``: no measurement; ``moving``: the encoders are not at rest
    for 0.2 s; ``estop_after_reset``: an e-stop came in the same period), ``detail`` in words."""

    sender: Name
    seq: Seq
    result: ResetResult
    detail: Text = ""


class ControllerState(Message, tag="controller_state", frozen=True, kw_only=True):
    """What the console shows (>= 30 Hz). ``links``: the inverse model's deformed links 1, 2, 3
    as polylines [m] (link 2 from O2 over B to the motor); ``y_unavoided``: the operator's path
    without the avoidance's displacement (its share of the applied command, braked the same);
    ``hands``: the hands the pipeline used (x, y, radius) [m]; ``markers``: the camera's hand
    markers (id, x, y); ``zone_radius_m``: the avoidance radius rho; ``joints``: A, B, O2, motor
    and EE of the inverse model [m]; ``ranges``: each actuator's range +- from its middle
    [m, m, rad]; ``status``: the period's :data:`STATUS_CODES` entry (the operator's first line
    of information)."""

    mode: Literal["flexible", "rigid"]
    estop: bool
    estop_reason: Text
    stale_input: bool
    rig_connected: bool
    authority: str  # sender id holding the lease, "" if none
    y_desired: Vec3  # [m, m, rad]
    y_model: Vec3  # the inverted model's output
    ee_measured: Vec3  # camera, latest frame
    q: Annotated[list[Pos], msgspec.Meta(max_length=16)]  # inverse model coordinates
    control_points: Annotated[list[tuple[Pos, Pos]], msgspec.Meta(max_length=64)]
    critical_distance_m: Annotated[float, msgspec.Meta(ge=-10.0, le=1e6)]
    critical_pair: tuple[int, int]
    b_pi: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
    braking: tuple[Small, Small, Small]
    residuals: tuple[Small, Small]  # loop [m], servo constraint
    timing: StepTiming
    dropped: dict[Name, Annotated[int, msgspec.Meta(ge=0)]]
    links: Annotated[list[Annotated[list[Point2], msgspec.Meta(max_length=64)]], msgspec.Meta(max_length=3)] = []
    y_unavoided: Vec3 = (0.0, 0.0, 0.0)
    hands: Annotated[list[tuple[Pos, Pos, Small]], msgspec.Meta(max_length=32)] = []
    markers: Annotated[list[tuple[int, Pos, Pos]], msgspec.Meta(max_length=32)] = []
    zone_radius_m: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.0
    joints: Annotated[list[Point2], msgspec.Meta(max_length=8)] = []
    ranges: Vec3 = (0.0, 0.0, 0.0)
    status: StatusCode = "ok"  # STATUS_CODES; ``status_detail``: which actuator, by how much, why
    status_detail: Text = ""
    command_scale: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 1.0  # the feasibility stage's s * mu
    reset_verdict: ResetVerdict | None = None  # the last reset acted on (None: none yet)


EventKind = Literal[
    "estop", "reset", "lease", "params", "rig", "obstacle_stop", "limit", "refused", "controller"
]


class ControllerEvent(Message, tag="controller_event", frozen=True, kw_only=True):
    """Something an operator should be able to look up afterwards (the console's event log,
    the controller's stderr, recordings): an e-stop latched (who, why), a reset (its verdict),
    the lease taken, released or lapsed, a parameter changed (who, old -> new), the rig
    connected or lost, an obstacle stop begun or ended, a limit scaling the command, a refusal.
    ``wall_time_s``: the controller's wall clock [s since the Unix epoch] (for people; ordering
    is ``seq``); ``text``: one line in operator words."""

    kind: EventKind
    text: Text
    wall_time_s: Annotated[float, msgspec.Meta(ge=0.0, le=1e11)]


class ParamsValues(Message, tag="params_values", frozen=True, kw_only=True):
    """The parameters in force (all of them, as ``params_reply.values``), published by the
    controller once a second and at once after a set changed them: a recording holds the
    values a session started with and every change at its time (``flexteleop replay`` applies
    them). ``preset``: the avoidance preset the controller started with; ``changed_by``: the
    sender of the set that changed ``previous`` (the changed parameters' values before it),
    "" and {} for the periodic publication."""

    values: dict[Name, ParamValue]
    preset: Name
    changed_by: Annotated[str, msgspec.Meta(max_length=64)] = ""
    previous: dict[Name, ParamValue] = {}


# --- recorder -> console, tools ----------------------------------------------------------------------
class RecorderStatus(Message, tag="recorder_status", frozen=True, kw_only=True):
    """A recorder's health (``flexteleop record``, controller.runtime.recording): ``recording``
    every second while it writes, then once ``stopped`` (the file is complete) or ``failed``
    (it cannot write: ``error`` says why; what it wrote stays readable, without a footer).
    ``file``: the path it writes; ``bytes_written`` [bytes] on disk; ``messages`` recorded."""

    state: Literal["recording", "stopped", "failed"]
    file: Text
    bytes_written: Annotated[int, msgspec.Meta(ge=0)]
    messages: Annotated[int, msgspec.Meta(ge=0)]
    error: Text = ""


MESSAGES = (
    OperatorCommand,
    Hands,
    Lease,
    EStop,
    Reset,
    ParamsRequest,
    ParamsReply,
    ActuatorSetpoint,
    RigMeasurement,
    ControllerState,
    RecorderStatus,
    ControllerEvent,
    ParamsValues,
)
AnyMessage = (
    OperatorCommand
    | Hands
    | Lease
    | EStop
    | Reset
    | ParamsRequest
    | ParamsReply
    | ActuatorSetpoint
    | RigMeasurement
    | ControllerState
    | RecorderStatus
    | ControllerEvent
    | ParamsValues
)

# key expressions under the prefix, and the message each carries
KEYS: dict[str, type[Message]] = {
    "console/cmd": OperatorCommand,
    "console/hands": Hands,
    "console/lease": Lease,
    "controller/estop": EStop,
    "controller/reset": Reset,
    "controller/params": ParamsRequest,  # a queryable; replies are ParamsReply
    "controller/setpoint": ActuatorSetpoint,
    "controller/hands": Hands,  # the hands the controller accepted (the holder's), for a rig's camera
    "rig/measurement": RigMeasurement,
    "controller/state": ControllerState,
    "recorder/status": RecorderStatus,
    "controller/events": ControllerEvent,
    "controller/params_values": ParamsValues,
}

_encoder = msgspec.msgpack.Encoder()
_decoders: dict[type[Message], msgspec.msgpack.Decoder[Any]] = {cls: msgspec.msgpack.Decoder(cls) for cls in MESSAGES}
_any_decoder = msgspec.msgpack.Decoder(AnyMessage)
# the type tag of each message, looked up once: msgspec.inspect walks the whole schema per call
# (up to milliseconds for a rig measurement), far too slow for a refusal on the 1 kHz path
_tags: dict[type[Message], str | int | None] = {
    cls: cast(msgspec.inspect.StructType, msgspec.inspect.type_info(cls)).tag for cls in MESSAGES
}


class ProtocolError(FlexTeleopError, ValueError):
    """A payload that is not a valid message; ``reason`` is the drop counter's key."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


def key(prefix: str, name: str) -> str:
    """The key expression of ``name`` (a :data:`KEYS` entry) under ``prefix``."""
    if name not in KEYS:
        raise ProtocolError("unknown_key", f"{name!r} is not one of {sorted(KEYS)}")
    return f"{prefix.rstrip('/')}/{name}"


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


M = TypeVar("M", bound=Message)


@overload
def decode(payload: bytes | bytearray | memoryview, expected: type[M]) -> M: ...
@overload
def decode(payload: bytes | bytearray | memoryview, expected: None = None) -> AnyMessage: ...
def decode(payload: bytes | bytearray | memoryview, expected: type[Message] | None = None) -> Message:
    """Decode and check one payload; raises :class:`ProtocolError` with a counter reason:
    ``malformed`` (not MessagePack or wrong types/lengths/bounds), ``wrong_type`` (another
    message than ``expected``), ``wrong_version`` (another schema), ``out_of_bounds``.

    The typed decoder runs first (one pass for a valid payload); only a refused payload is
    parsed again, generically, to name the reason.
    """
    try:
        msg = (_decoders[expected] if expected is not None else _any_decoder).decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise _classify(payload, expected, exc) from exc
    if msg.schema != SCHEMA_VERSION:
        raise ProtocolError("wrong_version", f"schema {msg.schema!r}, this side speaks {SCHEMA_VERSION}")
    return msg


def _classify(payload, expected: type[Message] | None, exc: Exception) -> ProtocolError:
    try:
        raw = msgspec.msgpack.decode(payload)
    except msgspec.DecodeError as inner:
        return ProtocolError("malformed", f"not MessagePack: {inner}")
    if not isinstance(raw, dict):
        return ProtocolError("malformed", "the payload is not a map")
    if raw.get("schema", SCHEMA_VERSION) != SCHEMA_VERSION:
        return ProtocolError("wrong_version", f"schema {raw.get('schema')!r}, this side speaks {SCHEMA_VERSION}")
    if expected is not None and raw.get("type") != _tags[expected]:
        return ProtocolError("wrong_type", f"expected {expected.__name__}, got type {raw.get('type')!r}")
    text = str(exc)
    reason = "out_of_bounds" if "Expected `float`" in text or "Expected `int`" in text else "malformed"
    return ProtocolError(reason, text)
