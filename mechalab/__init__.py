"""mechalab's public Python API: what a user's script, notebook or controller imports.

    import mechalab

    with mechalab.connect(router="tcp/127.0.0.1:7447") as lab:
        lab.wait_for(robots=[1, 2, 3])
        lab.task("formation", kind="lemniscate")
        print(lab.poses())

Everything here is re-exported from the implementation packages (``protocol``: the wire, the bus,
scenarios; ``services``: the lab's processes and the console); a name imported from ``mechalab``
keeps working when those move (docs/architecture.md, "The public API").
"""

from protocol.control import Controller
from protocol.errors import ConfigError, ScenarioError
from protocol.messages import HeliState, PkmState, PoseFrame, RobotPose, Telemetry
from protocol.scenario import Scenario, load_scenario
from services.console.client import HeliClient, Lab, LabError, PkmClient, RigAck, connect
from services.console.commands import SendResult

__all__ = [
    "ConfigError",
    "Controller",
    "HeliClient",
    "HeliState",
    "Lab",
    "LabError",
    "PkmClient",
    "PkmState",
    "PoseFrame",
    "RigAck",
    "RobotPose",
    "Scenario",
    "ScenarioError",
    "SendResult",
    "Telemetry",
    "connect",
    "load_scenario",
]
