"""mechalab: a distributed emulator of a mechatronics lab, and its public Python API.

    import mechalab

    with mechalab.connect(router="tcp/127.0.0.1:7447") as lab:
        lab.wait_for(robots=[1, 2, 3])
        lab.task("formation", kind="lemniscate")
        print(lab.poses())

The names below are the public API (a user's script, notebook or controller imports them from
here); ``mechalab.controllers`` is what a controller of your own imports. The implementation lives
in ``mechalab.protocol`` (the wire, the bus, scenarios) and ``mechalab.services`` (the lab's
processes and the console). The names are loaded when first used, so a service process that imports
``mechalab.protocol`` does not pay for the console's client (docs/architecture.md, "The public API").
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Controller": "mechalab.protocol.control",
    "ConfigError": "mechalab.protocol.errors",
    "ScenarioError": "mechalab.protocol.errors",
    "HeliState": "mechalab.protocol.messages",
    "PkmState": "mechalab.protocol.messages",
    "PoseFrame": "mechalab.protocol.messages",
    "RobotPose": "mechalab.protocol.messages",
    "Telemetry": "mechalab.protocol.messages",
    "Scenario": "mechalab.protocol.scenario",
    "load_scenario": "mechalab.protocol.scenario",
    "HeliClient": "mechalab.services.console.client",
    "Lab": "mechalab.services.console.client",
    "LabError": "mechalab.services.console.client",
    "PkmClient": "mechalab.services.console.client",
    "RigAck": "mechalab.services.console.client",
    "connect": "mechalab.services.console.client",
    "SendResult": "mechalab.services.console.commands",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:  # PEP 562: the public names, imported on first use
    if name not in _EXPORTS:
        raise AttributeError(f"module 'mechalab' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
