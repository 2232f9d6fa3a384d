"""Wall time per simulated second of ``lab sim`` for N = 1, 4, 16, 64 robots, on one core.

The fleet is a grid formation (0.7 m pitch, beyond the APF interaction radius) tracking a circle
with VFO + dynamics (``vfo_dyn``: torque control, 1 kHz plant, 50 Hz high level, 25 Hz camera).
Baseline, measured in the same run: the same model as a plain per-robot Python loop — each robot
its own simulation, every compiled kernel (plant, firmware, VFO, IR, odometry) replaced by its
interpreted Python source (numba's ``py_func``).  Prints medians and the ratio; target: 16 robots
with dynamics at >= 20x real time.  The last line is JSON.

    python bench/fleet_step.py [--controller vfo_dyn] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import time
from collections.abc import Iterator

from mechalab.protocol.scenario import parse_scenario
from mechalab.services.robot_agent import dynamics, estimator, firmware, motor, sensors, vfo
from mechalab.services.robot_agent.sim import FleetSim

KERNELS = [(dynamics, "rates"), (dynamics, "rhs"), (dynamics, "rk4_step"), (motor, "driver_current"),
           (motor, "brake_current"),
           (motor, "battery_voltage"), (firmware, "board_substeps"), (firmware, "rk4_step"),
           (firmware, "driver_current"), (firmware, "brake_current"), (firmware, "battery_voltage"),
           (sensors, "_ir_kernel"), (vfo, "vfo_kernel"), (vfo, "derivs"), (vfo, "_wrap"),
           (estimator, "_odometry"), (estimator, "_odo_at")]


def scenario(n: int, controller: str, duration: float) -> object:
    side = math.ceil(math.sqrt(n))
    pitch = 0.7
    half = (side - 1) * pitch / 2
    robots, offsets = [], {}
    for k in range(n):
        ox, oy = -half + pitch * (k % side), -half + pitch * (k // side)
        robots.append({"id": k + 1, "pose": [ox + 0.3, oy + 0.05, 1.57], "controller": controller})
        offsets[k + 1] = [ox, oy]
    lim = half + 1.0
    return parse_scenario({
        "name": f"bench_{n}", "duration": duration, "seed": 1, "arena": [-lim, -lim, lim, lim],
        "robots": robots, "reference": {"kind": "circle", "radius": 0.3, "period": 30.0, "offsets": offsets}})


@contextlib.contextmanager
def interpreted() -> Iterator[None]:
    """Every compiled kernel replaced by its Python source, for the baseline."""
    saved = [(m, name, getattr(m, name)) for m, name in KERNELS]
    try:
        for m, name, fn in saved:
            setattr(m, name, fn.py_func)
        yield
    finally:
        for m, name, fn in saved:
            setattr(m, name, fn)


def vectorized(n: int, controller: str, duration: float) -> float:
    """Wall seconds per simulated second, whole fleet in one simulation."""
    sim = FleetSim(scenario(n, controller, duration))  # type: ignore[arg-type]
    t = time.perf_counter()
    res = sim.run()
    wall = time.perf_counter() - t
    assert res.metrics["collisions"] == 0
    return wall / duration


def per_robot_python(n: int, controller: str, duration: float) -> float:
    """Wall seconds per simulated second, one interpreted simulation per robot."""
    sc = scenario(n, controller, duration)
    total = 0.0
    with interpreted():
        for r in sc.robots:  # type: ignore[attr-defined]
            one = sc.model_copy(update={"robots": [r], "reference": sc.reference.model_copy(  # type: ignore[attr-defined]
                update={"offsets": {r.id: sc.reference.offsets[r.id]}})})  # type: ignore[attr-defined]
            sim = FleetSim(one)
            t = time.perf_counter()
            sim.run()
            total += time.perf_counter() - t
    return total / duration


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="vfo_dyn", choices=("vfo", "vfo_apf", "vfo_dyn", "do"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="1,4,16,64")
    args = ap.parse_args()
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    vectorized(1, args.controller, 0.2)  # compile / load the kernels once
    results = {}
    for n in (int(s) for s in args.sizes.split(",")):
        dur = 10.0 if n <= 16 else 5.0
        fast = statistics.median(vectorized(n, args.controller, dur) for _ in range(args.repeats))
        base_dur = 1.0 if n <= 4 else 0.5  # the baseline is slow: fewer simulated seconds
        base = statistics.median(per_robot_python(n, args.controller, base_dur)
                                 for _ in range(max(1, args.repeats // 2)))
        results[n] = {"wall_ms_per_sim_s": fast * 1e3, "real_time_factor": 1.0 / fast,
                      "baseline_wall_ms_per_sim_s": base * 1e3, "baseline_real_time_factor": 1.0 / base,
                      "speedup": base / fast}
        r = results[n]
        print(f"N={n:3d}  lab sim {r['wall_ms_per_sim_s']:8.1f} ms per simulated s ({r['real_time_factor']:6.1f}x "
              f"real time)   per-robot Python loop {r['baseline_wall_ms_per_sim_s']:9.1f} ms "
              f"({r['baseline_real_time_factor']:5.2f}x)   speedup {r['speedup']:6.1f}x", flush=True)
    target = results.get(16, {}).get("real_time_factor")
    if target is not None:
        print(f"target: 16 robots with dynamics >= 20x real time on one core: {target:.1f}x "
              f"({'met' if target >= 20 else 'NOT met'})")
    print(json.dumps({"bench": "fleet_step", "controller": args.controller, "one_core": True,
                      "sizes": {str(k): v for k, v in results.items()},
                      "rtf_16": target, "target_rtf_16": 20.0, "met": bool(target and target >= 20)}))


if __name__ == "__main__":
    main()
