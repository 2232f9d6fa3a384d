"""What a controller of your own imports: the protocol, what a law observes and follows, the
commands it may return, and how it declares its parameters (``mechalab/protocol/robot_control.py``)."""

from mechalab.protocol.control import Controller
from mechalab.protocol.robot_control import (
    ENTRY_POINT_GROUP,
    Observation,
    ParamSpec,
    Target,
    Torques,
    Velocity,
    Wheels,
    declared_params,
    param,
)

__all__ = ["ENTRY_POINT_GROUP", "Controller", "Observation", "ParamSpec", "Target", "Torques", "Velocity", "Wheels",
           "declared_params", "param"]
