"""What the high level is told, as core types: the node translates each wire ``RobotCommand``
(addressed to a whole formation: per-robot offsets, a reference as kind + parameters) into one of
these for one robot, and each ``PoseFrame`` into arrays (:func:`pose_arrays`), so the high level
knows nothing of the wire — ``lab sim`` builds them directly.

A command the translation refuses (a set-point task without a target) becomes :class:`Refused`:
the high level still records it by its id, so a repeated copy is acknowledged again, not re-run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.messages import PoseFrame, RobotCommand
from mechalab.protocol.messages import Reference as WireReference
from mechalab.services.robot_agent.references import Reference, make_reference

__all__ = ["Command", "EStop", "Joystick", "NewReference", "Refused", "Release", "SetParams", "StartTask",
           "from_wire", "pose_arrays"]

TaskMode = Literal["idle", "joystick", "trajectory", "setpoint", "formation"]


@dataclass(frozen=True)
class EStop:
    """Latch the e-stop: zero velocity until :class:`Release`."""


@dataclass(frozen=True)
class Release:
    """Unlatch the e-stop."""


@dataclass(frozen=True)
class NewReference:
    """A new reference signal for the running trajectory/formation task ("Set Reference Signal
    Parameters"): the robot keeps its offset and controller.  ``t0`` 0: now."""

    kind: str
    trajectory: Reference
    t0: float = 0.0


@dataclass(frozen=True)
class SetParams:
    """New gains (a built-in law's, or a user's law's declared params), limits, reference."""

    gains: Mapping[str, float] = field(default_factory=dict)
    limits: Mapping[str, float] = field(default_factory=dict)
    reference: NewReference | None = None


@dataclass(frozen=True)
class Joystick:
    """Option 1 ``velocity``: (v m/s, ω rad/s); option 2 ``heading``: (speed m/s, heading rad)."""

    value: tuple[float, float]
    mode: Literal["velocity", "heading"] = "velocity"


@dataclass(frozen=True)
class StartTask:
    """A task for this robot: its reference is ``trajectory`` + ``offset`` from lab time ``t0``
    (0: now; negative starts mid-way), run by ``controller`` (None: the robot's own law)."""

    mode: TaskMode
    controller: str | None = None
    kind: str = ""  # the reference's kind ("setpoint", "circle", ...)
    trajectory: Reference | None = None
    offset: tuple[float, float] = (0.0, 0.0)
    t0: float = 0.0


@dataclass(frozen=True)
class Refused:
    """A command the translation refused, with its reason."""

    reason: str


Command = EStop | Release | SetParams | Joystick | StartTask | Refused


def _new_reference(ref: WireReference) -> NewReference:
    return NewReference(ref.kind, make_reference(ref.kind, dict(ref.params)), ref.t0)


def from_wire(cmd: RobotCommand, rid: int) -> Command:
    """What ``cmd`` asks of robot ``rid`` (one of its ``targets``, or every robot's broadcast)."""
    try:
        return _translate(cmd, rid)
    except ConfigError as exc:
        return Refused(str(exc))


def _translate(cmd: RobotCommand, rid: int) -> Command:
    if cmd.action == "estop":
        return EStop()
    if cmd.action == "release":
        return Release()
    if cmd.action == "params":
        return SetParams(dict(cmd.gains or {}), dict(cmd.limits or {}),
                         None if cmd.reference is None else _new_reference(cmd.reference))
    if cmd.action == "joystick":
        assert cmd.joystick is not None  # the message's own check
        return Joystick((float(cmd.joystick[0]), float(cmd.joystick[1])), cmd.joystick_mode)
    assert cmd.task is not None
    task = cmd.task
    if task.mode in ("idle", "joystick"):
        return StartTask(task.mode, task.controller)
    ref = task.reference
    assert ref is not None  # the message's own check
    own = cmd.offsets.get(str(rid)) if cmd.offsets else None  # a formation broadcast's slot for this robot
    if ref.kind == "setpoint":
        target = ref.target if ref.target is not None and own is None else own
        if target is None:
            raise ConfigError(f"set-point task for robot {rid} has no target")
        offset = target
    else:
        offset = own if own is not None else ref.offset
    return StartTask(task.mode, task.controller, ref.kind, make_reference(ref.kind, dict(ref.params)),
                     (float(offset[0]), float(offset[1])), ref.t0)


def pose_arrays(frame: PoseFrame) -> tuple[float, np.ndarray, np.ndarray]:
    """A pose frame as ``HighLevel.on_poses`` takes it: capture time, ids (K,), poses (K, 3)."""
    ids = np.array([p.id for p in frame.poses], dtype=np.int64)
    poses = np.array([(p.x, p.y, p.theta) for p in frame.poses], float).reshape(-1, 3)
    return frame.capture_time, ids, poses
