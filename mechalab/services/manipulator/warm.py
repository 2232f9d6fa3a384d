"""Compile every kernel a swarm agent runs under ``law: gradient`` into numba's cache (or load them
from it), for the ahead-of-time extension to be built from (``python -m mechalab.protocol.compiled
manipulator``). The kernels take the scenario's parameters packed into floats and float64 arrays
(:func:`mechalab.services.manipulator.kernel.pack`), whatever their sizes: one small swarm — a
leader, a follower, an obstacle — compiles what every scenario calls."""

from __future__ import annotations

from mechalab.services.manipulator.kernel import warm as warm_params
from mechalab.services.manipulator.scenario import parse_manipulator_scenario

SWARM = {
    "kind": "manipulator", "name": "warm", "duration": 1.0, "dt": 0.01,
    "robot": {"l1": 2.0, "b1": 1.0, "l2": 1.2, "l3": 1.2, "eps": [0.2, 0.1, 0.3]},
    "workspace": [60.0, 50.0],
    "limits": {"v_max": 10.0, "phi_max": 1.2217305, "w2_max": 1.0, "w3_max": 1.0},
    "robots": [{"id": 0, "state": [10, 30, 0.0, 1.05, -2.09, 2, 0.3, 0.1, 0.1], "target": [54.0, 30.0]},
               {"id": 1, "state": [15, 35, 0.0, 1.05, -2.09, 2, 0.3, 0.1, 0.1], "ghost": [-7.5, -5.0],
                "target": [59.0, 35.0]}],
    "final_orientation": [0.0, 0.785, -1.571],
    "max_distance": {"0-1": 8.0, "1-0": 8.0},
    "heading_error": 0.2,
    "obstacles": [{"center": [25.0, 32.0], "radius": 2.5}],
}


def warm() -> None:
    warm_params(parse_manipulator_scenario(SWARM).params_())


if __name__ == "__main__":
    warm()
