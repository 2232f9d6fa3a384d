"""Helicopter rig loop: one 1 kHz control period (encoders, rate filter, model-following law,
RK4 plant step, reference model), without and with online identification.

Prints the median step time over repeats, the real-time factor (simulated seconds per wall
second; the rig needs ≥ 1) and, as the baseline measured in the same run, the plant step alone
(what the controller costs on top).  The last line is JSON.

    python bench/heli_loop.py [--seconds 5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from mechalab.services.heli.model import HeliPlant, hover_u1
from mechalab.services.heli.reference import Reference
from mechalab.services.heli.rig import HeliRig

SINE = Reference(kind="sine", elevation=0.1, travel=0.0, amplitude=(0.1, 0.6), period=12.0)


def time_rig(adapt: str, steps: int) -> float:
    rig = HeliRig(HeliPlant(), adapt=adapt)
    rig.set_reference(SINE)
    rig.step(100)  # warm
    t = time.perf_counter()
    rig.step(steps)
    return (time.perf_counter() - t) / steps


def time_plant(steps: int) -> float:
    plant = HeliPlant()
    u = hover_u1(plant.p) / 2
    t = time.perf_counter()
    for _ in range(steps):
        plant.step(u, u)
    return (time.perf_counter() - t) / steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    steps = int(a.seconds * 1000)
    res: dict[str, float] = {}
    for name, fn in (("plant_only", lambda: time_plant(steps)), ("control_loop", lambda: time_rig("off", steps)),
                     ("control_loop_integral_adapt", lambda: time_rig("integral", steps))):
        med = statistics.median(fn() for _ in range(a.repeats))
        res[f"{name}_us"] = med * 1e6
        res[f"{name}_rtf"] = 1e-3 / med
        print(f"{name:30s} {med * 1e6:8.1f} µs/period   real-time factor {1e-3 / med:6.1f}")
    res["controller_cost_ratio"] = res["control_loop_us"] / res["plant_only_us"]
    print(f"the full loop costs {res['controller_cost_ratio']:.1f}x the plant step alone (baseline)")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
