"""Typed messages of the lab bus.

Every message class is a frozen pydantic model in *strict* mode: an int is not a bool, a string is
not a number, NaN and ±inf are refused, unknown fields are refused, and every list, string and
number has a size or range bound.  The codec (:mod:`mechalab.protocol.codec`) wraps the body in an envelope
(type tag, schema version, sender, incarnation, sequence number, timestamp).

Units: metres, radians, seconds, volts, newton-metres, unless a field comment says otherwise.
Times are lab time (:mod:`mechalab.protocol.clock`): wall clock scaled by ``time_scale`` since the run epoch.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, model_validator

__all__ = [
    "MESSAGE_TYPES",
    "Ack",
    "Body",
    "Event",
    "GroundTruth",
    "HeliCommand",
    "HeliReference",
    "HeliState",
    "LinkStats",
    "LoopStats",
    "ManipulatorState",
    "Message",
    "MissCounter",
    "PkmCommand",
    "PkmState",
    "PoseFrame",
    "RadioFrame",
    "RecorderCommand",
    "Reference",
    "RerunBatch",
    "RobotCommand",
    "RobotPose",
    "ServiceStats",
    "Task",
    "Telemetry",
]

# --- bounded scalar types ------------------------------------------------------------------------
MAX_ROBOTS = 255  # one cc2500 address byte; 255 is the radio broadcast address
RobotId = Annotated[int, Field(ge=0, le=254)]
Count = Annotated[int, Field(ge=0, le=2**63 - 1)]
Coord = Annotated[float, Field(ge=-1.0e3, le=1.0e3)]  # [m] position in the lab frame
Angle = Annotated[float, Field(ge=-1.0e4, le=1.0e4)]  # [rad] unwrapped angles may exceed ±π
Duration = Annotated[float, Field(ge=0.0, le=1.0e7)]  # [s]
Stamp = Annotated[float, Field(ge=-1.0e12, le=1.0e12)]  # [s] lab time
Real = Annotated[float, Field(ge=-1.0e9, le=1.0e9)]  # any finite physical quantity
Name = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$")]
Text = Annotated[str, StringConstraints(max_length=500)]
Vec2 = Annotated[list[Real], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[Real], Field(min_length=3, max_length=3)]

RobotState = Literal["IDLE", "RUN", "ESTOP", "WATCHDOG", "STALE", "PROXIMITY", "OFFLINE"]
TaskMode = Literal["idle", "trajectory", "setpoint", "formation", "joystick"]
ControllerName = Literal["vfo", "vfo_apf", "vfo_dyn", "do", "lyapunov"]
ReferenceKind = Literal["setpoint", "circle", "lemniscate", "sinusoid", "line"]


class _Model(BaseModel):
    """Strict, frozen, closed: what the wire needs."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


class Message(_Model):
    """Base of every top-level message.  ``TAG`` names it on the wire, ``VERSION`` its schema."""

    TAG: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1


# --- localization ---------------------------------------------------------------------------------
class RobotPose(_Model):
    id: RobotId
    x: Coord
    y: Coord
    theta: Angle  # [rad] heading in (-π, π]


class MissCounter(_Model):
    """How many frames in a row (since it was last seen) a robot was not found."""

    id: RobotId
    misses: Count


class PoseFrame(Message):
    """One camera frame's broadcast: the information of the original console line."""

    TAG: ClassVar[str] = "pose_frame"
    frame: Count  # camera frame counter
    capture_time: Stamp  # [s] exposure mid-point
    period: Duration  # [s] measured frame period (the original's "Period 39.9 ms")
    processing_time: Duration  # [s] capture -> poses
    poses: Annotated[list[RobotPose], Field(max_length=MAX_ROBOTS)]
    not_found: Annotated[list[MissCounter], Field(max_length=MAX_ROBOTS)] = []

    @model_validator(mode="after")
    def _unique_ids(self) -> PoseFrame:
        ids = [p.id for p in self.poses]
        if len(set(ids)) != len(ids):
            raise ValueError(f"poses: robot ids must be unique, got {sorted(ids)}")
        return self


class Body(_Model):
    """True state of one body (a robot)."""

    robot: RobotId
    kind: Literal["mobile", "manipulator"] = "mobile"
    x: Coord
    y: Coord
    theta: Angle
    v: Real  # [m/s]
    omega: Real  # [rad/s]
    radius: Annotated[float, Field(gt=0.0, le=2.0)] = 0.085  # [m]
    leds_failed: Annotated[int, Field(ge=0, le=255)] = 0  # bit mask of dead LEDs (fault injection)


class GroundTruth(Message):
    """True state of the bodies one plant simulates; for the renderer and evaluation only, never
    for control.  One message per simulating process and tick (not per robot: the world
    simulation is not a robot's identity, and batching keeps a 64-robot fleet cheap)."""

    TAG: ClassVar[str] = "truth"
    t: Stamp  # [s] lab time of the state
    bodies: Annotated[list[Body], Field(max_length=MAX_ROBOTS)]


# --- commands -------------------------------------------------------------------------------------
class Reference(_Model):
    """A reference signal: a common trajectory plus this robot's formation offset (seed 000)."""

    kind: ReferenceKind
    params: Annotated[dict[Name, Real], Field(max_length=16)] = {}
    offset: Vec2 = [0.0, 0.0]  # [m] formation offset l_xi, l_yi
    target: Vec2 | None = None  # [m] set-point target (kind == setpoint)
    t0: Stamp = 0.0  # [s] lab time at which s = 0, shared by the whole formation


class Task(_Model):
    mode: TaskMode
    controller: ControllerName | None = None
    reference: Reference | None = None

    @model_validator(mode="after")
    def _needs_reference(self) -> Task:
        if self.mode in ("trajectory", "setpoint", "formation") and self.reference is None:
            raise ValueError(f"task mode {self.mode!r} needs a reference")
        return self


class RobotCommand(Message):
    """Console -> robot: task, parameters, joystick, e-stop.  ``targets`` empty means every robot."""

    TAG: ClassVar[str] = "robot_cmd"
    cmd_id: Count
    action: Literal["task", "params", "estop", "release", "joystick"]
    targets: Annotated[list[RobotId], Field(max_length=MAX_ROBOTS)] = []
    task: Task | None = None
    gains: Annotated[dict[Name, Real], Field(max_length=16)] | None = None
    limits: Annotated[dict[Name, Real], Field(max_length=8)] | None = None
    joystick: Vec2 | None = None  # Option 1 "velocity": [v m/s, ω rad/s]; Option 2 "heading": [speed m/s, heading rad]
    joystick_mode: Literal["velocity", "heading"] = "velocity"
    # "Set Reference Signal Parameters": a new reference for the running task (offsets kept)
    reference: Reference | None = None
    # per-robot tasks of a formation broadcast: robot id -> reference offset / target
    offsets: Annotated[dict[Name, Vec2], Field(max_length=MAX_ROBOTS)] | None = None

    @model_validator(mode="after")
    def _payload_matches_action(self) -> RobotCommand:
        need = {"task": self.task, "joystick": self.joystick}
        if self.action in need and need[self.action] is None:
            raise ValueError(f"action {self.action!r} needs field {self.action!r}")
        if self.action == "params" and self.gains is None and self.limits is None and self.reference is None:
            raise ValueError("action 'params' needs 'gains', 'limits' or 'reference'")
        return self


class Ack(Message):
    """Reply of a robot or rig to one command (by ``cmd_id``)."""

    TAG: ClassVar[str] = "ack"
    cmd_id: Count
    robot: RobotId | None = None  # None for the rigs
    ok: bool
    state: Name
    reason: Text = ""


# --- robot telemetry ------------------------------------------------------------------------------
class LinkStats(_Model):
    """Counters of the high-level <-> low-level link (RS232 or cc2500)."""

    kind: Literal["rs232", "cc2500", "ideal"]
    tx_frames: Count = 0
    rx_frames: Count = 0
    rx_rejected: Count = 0  # CRC, framing, size or decode failures
    crc_errors: Count = 0
    seq_gaps: Count = 0  # frames missing according to sequence numbers
    lost: Count = 0  # dropped by the fault layer / radio


class Telemetry(Message):
    TAG: ClassVar[str] = "telemetry"
    robot: RobotId
    state: RobotState
    mode: TaskMode
    controller: Name  # a built-in's name, or a user's law's (its class name)
    pose: Vec3  # what the controller believes: camera pose + dead reckoning
    pose_age: Real  # [s] since the last camera pose used; -1 if none yet
    reference: Vec3  # [m, m, rad]
    error_position: Real  # [m]
    error_heading: Real  # [rad]
    u: Vec2  # [m/s, rad/s] commanded (after the limits)
    u_raw: Vec2 = [0.0, 0.0]  # [m/s, rad/s] the controller's controls before the limits (scaling/saturation)
    apf: bool = False  # inside some APF interaction area
    wheel_speed: Vec2  # [rad/s] measured, left/right
    torque: Vec2  # [N·m] applied, left/right
    battery: Annotated[float, Field(ge=0.0, le=30.0)]  # [V]
    ir_min: Annotated[float, Field(ge=0.0, le=10.0)]  # [m] closest IR proximity reading
    link: LinkStats
    cmd_id: Count = 0  # last command executed
    # [s lab] the control tick the sample describes (pose, reference, controls); the envelope's
    # stamp is when it was sent, later by the tick's work. None: an older sender (use the stamp)
    t: Stamp | None = None


class ManipulatorState(Message):
    """State of one 2-link mobile manipulator (seed 001), exchanged between swarm members."""

    TAG: ClassVar[str] = "manip_state"
    robot: RobotId
    t: Stamp
    state: Annotated[list[Real], Field(min_length=9, max_length=9)]  # x,y,θ1,θ2,θ3,v,ω1,ω2,ω3
    control: Annotated[list[Real], Field(min_length=4, max_length=4)] = [0.0, 0.0, 0.0, 0.0]
    lyapunov: Real = 0.0
    ready: bool = False  # sync free, before the start: the sender has heard every member (all ready: go)


# --- radio ----------------------------------------------------------------------------------------
class RadioFrame(Message):
    """One cc2500 air packet (length, address, payload, CRC-16) carried over the bus."""

    TAG: ClassVar[str] = "radio"
    channel: Annotated[int, Field(ge=0, le=255)]
    packet: Annotated[bytes, Field(min_length=4, max_length=66)]


# --- rigs -----------------------------------------------------------------------------------------
class HeliReference(_Model):
    kind: Literal["setpoint", "step", "ramp", "sine"]
    elevation: Real = 0.0  # [rad]
    travel: Real = 0.0  # [rad]
    amplitude: Vec2 = [0.0, 0.0]  # [rad] elevation, travel (sine)
    period: Annotated[float, Field(gt=0.0, le=1.0e4)] = 20.0  # [s] (sine)
    rate: Vec2 = [0.0, 0.0]  # [rad/s] elevation, travel (ramp)


class HeliCommand(Message):
    TAG: ClassVar[str] = "heli_cmd"
    cmd_id: Count
    action: Literal["reference", "start", "stop", "adapt", "gust", "reset"]
    reference: HeliReference | None = None
    adapt: Literal["off", "de", "integral", "integral_dist"] | None = None
    gust: Real | None = None  # [N·m] travel-axis disturbance torque

    @model_validator(mode="after")
    def _payload(self) -> HeliCommand:
        if self.action == "reference" and self.reference is None:
            raise ValueError("action 'reference' needs field 'reference'")
        if self.action == "adapt" and self.adapt is None:
            raise ValueError("action 'adapt' needs field 'adapt'")
        if self.action == "gust" and self.gust is None:
            raise ValueError("action 'gust' needs field 'gust'")
        return self


class HeliState(Message):
    TAG: ClassVar[str] = "heli_state"
    t: Stamp
    mode: Name
    adapt: Name
    angles: Vec3  # [rad] elevation, pitch, travel (encoder readings)
    rates: Vec3  # [rad/s] estimated
    voltages: Vec2  # [V] front, back
    reference: Vec2  # [rad] model outputs: elevation, travel
    error: Vec2  # [rad] e1, e2
    params: Annotated[list[Real], Field(max_length=16)] = []  # estimated p1..p10 (+ extra terms)


class PkmCommand(Message):
    TAG: ClassVar[str] = "pkm_cmd"
    cmd_id: Count
    action: Literal["serve", "track", "hit", "stop", "home"]
    target: Vec3 | None = None  # [m] desired ball position in the camera frame
    velocity: Vec3 | None = None  # [m/s] desired relative velocity at impact (hit)
    params: Annotated[dict[Name, Real], Field(max_length=16)] = {}


class PkmState(Message):
    TAG: ClassVar[str] = "pkm_state"
    t: Stamp
    mode: Name
    q: Vec3  # [rad] actuated joints
    dq: Vec3  # [rad/s]
    ee: Vec3  # [m] end-effector (paddle) position, world frame
    ee_velocity: Vec3  # [m/s]
    ball: Vec3 | None = None  # [m] estimated ball position, camera frame
    error: Vec3 = [0.0, 0.0, 0.0]  # [m] visual error e = p* - p_cb
    condition: Real = 0.0  # Jacobian condition index (1/cond)
    served: Count = 0
    hits: Count = 0
    misses: Count = 0  # planned contacts that did not happen, and balls no contact could be planned for
    guard: Count = 0  # visual periods the workspace/singularity guard braked
    joint_hz: Real = 0.0  # achieved loop rates, in rig time while the loops ran (not braked)
    visual_hz: Real = 0.0


class RecorderCommand(Message):
    """Console -> recorder: the original's "Write To File" switched on (into ``directory``, on the
    recorder's machine) or off while the run goes."""

    TAG: ClassVar[str] = "recorder_cmd"
    cmd_id: Count
    action: Literal["text_on", "text_off"]
    directory: Annotated[str, StringConstraints(min_length=1, max_length=500)] | None = None

    @model_validator(mode="after")
    def _payload(self) -> RecorderCommand:
        if self.action == "text_on" and self.directory is None:
            raise ValueError("action 'text_on' needs field 'directory'")
        return self


# --- service plumbing -----------------------------------------------------------------------------
class LoopStats(_Model):
    name: Name
    nominal_hz: Annotated[float, Field(ge=0.0, le=1.0e6)]
    achieved_hz: Annotated[float, Field(ge=0.0, le=1.0e7)]
    jitter_ms: Annotated[float, Field(ge=0.0, le=1.0e6)]
    missed: Count
    ticks: Count = 0  # ticks run since start (missed / (ticks + missed): the fraction of slots lost)
    late_max_ms: Annotated[float, Field(ge=0.0, le=1.0e7)] = 0.0  # the longest the loop did not run past a
    # due time, over its recent window (200 ticks): a stalled process shows here, not in the rate


class ServiceStats(Message):
    """Heartbeat of every service, once a second."""

    TAG: ClassVar[str] = "stats"
    service: Name
    instance: Name
    pid: Annotated[int, Field(ge=0, le=2**31)]
    host: Annotated[str, StringConstraints(max_length=128)] = ""
    rss_mb: Annotated[float, Field(ge=0.0, le=1.0e6)]
    cpu_percent: Annotated[float, Field(ge=0.0, le=1.0e4)]
    uptime_s: Duration
    loops: Annotated[list[LoopStats], Field(max_length=32)] = []
    counters: Annotated[dict[Annotated[str, StringConstraints(max_length=64)], Count], Field(max_length=256)] = {}
    info: Annotated[dict[Name, Annotated[str, StringConstraints(max_length=200)]], Field(max_length=64)] = {}


class Event(Message):
    """Something an operator should see in the log and the database."""

    TAG: ClassVar[str] = "event"
    level: Literal["debug", "info", "warning", "error"]
    text: Text
    fields: Annotated[dict[Name, Real | bool | Text], Field(max_length=32)] = {}


# --- recordings ------------------------------------------------------------------------------
RERUN_BATCH_BYTES = 192 * 1024  # [B] a batch's records (a camera frame as JPEG is ~20 kB)


class RerunBatch(Message):
    """A service -> the Rerun writer (``mechalab.services.console.rerun_writer``): what the service
    logged since its last batch, for the recording ``service`` (``<service>.rrd`` of the run).
    ``records`` is msgpack of :mod:`mechalab.protocol.rerun_bus`'s records (each checked there:
    archetype, fields, array dtypes and sizes); the services never import rerun-sdk."""

    TAG: ClassVar[str] = "rerun_batch"
    service: Name
    blueprint: Literal["", "fleet", "heli", "pkm"] = ""  # the recording's default blueprint
    flush_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 1.0  # [s] the writer's batching of this recording
    records: Annotated[bytes, Field(max_length=RERUN_BATCH_BYTES)]


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TAG: cls
    for cls in (
        PoseFrame,
        GroundTruth,
        RobotCommand,
        Ack,
        Telemetry,
        ManipulatorState,
        RadioFrame,
        HeliCommand,
        HeliState,
        PkmCommand,
        PkmState,
        RecorderCommand,
        ServiceStats,
        Event,
        RerunBatch,
    )
}
