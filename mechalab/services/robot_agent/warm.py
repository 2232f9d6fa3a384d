"""Compile every kernel a robots process runs into numba's cache (or load them from it).

Run by ``lab up`` before the fleet starts when the cache may be cold (a fresh checkout, changed
sources): compiling in the service itself — ~12 s of CPU on this 2-core VM, beside the pkm's ~21 s
and the rest of the fleet starting — outlasted the launcher's wait for the services to go live.
"""

from __future__ import annotations

from mechalab.protocol.scenario import parse_scenario
from mechalab.services.robot_agent.highlevel import HighLevel
from mechalab.services.robot_agent.sim import FleetSim


def warm() -> None:
    """Every law once (``HighLevel.warm_up``), then a 0.2 s ``lab sim`` of two robots: the plant,
    firmware, sensors, estimator, neighbour views and the evaluation's kernels."""
    HighLevel([0]).warm_up()
    sc = parse_scenario({"name": "warm", "duration": 0.2, "seed": 0, "arena": [-1, -1, 1, 1], "camera": "ideal",
                         "robots": [{"id": 1, "pose": [-0.3, 0.0, 0.0], "controller": "vfo_apf"},
                                    {"id": 2, "pose": [0.3, 0.0, 3.14], "controller": "vfo_apf"}],
                         "reference": {"kind": "setpoint", "targets": {1: [0.3, 0.0], 2: [-0.3, 0.0]}}})
    FleetSim(sc).run()


if __name__ == "__main__":
    warm()
