"""Parallel robot rig loops: wall time per simulated second of the 2 kHz joint loop (computed
torque through the Lagrange-multiplier inverse dynamics, RK4 plant) together with the 120 Hz
camera (render + OpenCV detection), ball filter, visual law and planner — tracking a carried ball,
and hitting served balls — and the real-time factor (the service needs ≥ 1).

Baseline, measured in the same run: the same rig with numba's JIT disabled (the kernels as the
plain Python they are written in), in a subprocess. The last line is JSON.

    python bench/pkm_loops.py [--seconds 3] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(kind: str, seconds: float) -> float:
    """Wall seconds per simulated second."""
    from mechalab.services.pkm.rig import JOINT_DT, PkmRig

    rig = PkmRig(seed=1)
    rig.step(100)  # compiled kernels loaded, first frame done
    if kind == "track":
        rig.set_mode("track")
        rig.carry(1.0, 0.15)
    elif kind == "hit":
        rig.set_mode("hit")
        rig.serve(100, 2.2)
    n = round(seconds / JOINT_DT)
    t = time.perf_counter()
    rig.step(n)
    return (time.perf_counter() - t) / (n * JOINT_DT)


def camera_frame(frames: int = 500) -> float:
    import numpy as np

    from mechalab.services.pkm.camera import Camera, detect

    cam = Camera(seed=0)
    p = np.array([0.02, -0.01, 0.35])
    detect(cam.render(p))
    t = time.perf_counter()
    for _ in range(frames):
        detect(cam.render(p))
    return (time.perf_counter() - t) / frames


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--one", help=argparse.SUPPRESS)  # child mode: print one measurement
    a = ap.parse_args()
    if a.one:
        print(run(a.one, a.seconds))
        return
    res: dict[str, float] = {}
    for kind in ("track", "hit"):
        med = statistics.median(run(kind, a.seconds) for _ in range(a.repeats))
        res[f"{kind}_wall_per_sim_s"] = med
        res[f"{kind}_rtf"] = 1.0 / med
        print(f"rig, {kind:5s}: {med * 1e3:7.1f} ms per simulated second (2000 joint + 120 visual periods)   "
              f"real-time factor {1 / med:5.1f}")
    cam = statistics.median(camera_frame() for _ in range(a.repeats))
    res["camera_frame_us"] = cam * 1e6
    print(f"camera frame (render + detect): {cam * 1e6:.0f} µs  ({cam * 120 * 100:.1f} % of real time at 120 Hz)")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    base_s = min(0.25, a.seconds)
    out = [float(subprocess.run([sys.executable, __file__, "--one", "track", "--seconds", str(base_s)], env=env,
                                check=True, capture_output=True, text=True, cwd=ROOT).stdout.split()[-1])
           for _ in range(max(1, a.repeats // 2))]
    base = statistics.median(out)
    res["baseline_python_wall_per_sim_s"] = base
    res["baseline_python_rtf"] = 1.0 / base
    res["speedup_vs_python"] = base / res["track_wall_per_sim_s"]
    print(f"baseline, same rig without numba (plain Python kernels): {base * 1e3:.0f} ms per simulated second, "
          f"real-time factor {1 / base:.2f}; compiled is {res['speedup_vs_python']:.1f}x faster")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
