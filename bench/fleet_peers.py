"""mechalab's offline sim against a peer: 16 robots on a circle swap to their antipodes through the
centre. mechalab: ``lab sim`` (the FleetSim of ``lab sim``: 1 ms wheel dynamics with motors,
firmware, RS232 link, 50 Hz VFO + APF, 25 Hz ideal camera) with each robot's setpoint its
antipode. IR-SIM (pip ``ir-sim``; installed on demand into ``.bench-venv``, not a dependency of
mechalab): the same starts and goals, differential-drive robots of the same radius and top speed
(0.3 m/s: mechalab's scenario limit, IR-SIM's vel_max) under its RVO
behaviour at its usual 0.1 s step, the same duration. Each side runs in its own process, on one
core, one after the other; the figure is simulated seconds per wall second (the real-time
factor), the ratio mechalab / IR-SIM, collisions and how many robots reached their goals. Also
64 robots (mechalab only: its real-time factor, over ``--large-duration``).  Each side runs
``--repeat`` times, alternated (the machine's speed drifts by tens of per cent over minutes): the
figures are the medians, and the ratio also run by run.  Every run is a fresh process that
times ``--inner`` runs of the scenario and reports the one of median wall time (the VM also has
slow spells of a second or two, which a single 1-s run of mechalab's would take whole);
mechalab's are timed after a 1 s warm-up run in it (loading the compiled kernels from numba's
cache takes ~1.6 s of a first run), as IR-SIM's clock starts after its environment is built.  The
last line is JSON.

    python bench/fleet_peers.py [--robots 16] [--duration 40] [--large 64] [--large-duration 90] [--repeat 3]
                                [--inner 3]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".bench-venv"
RADIUS = 0.086  # [m] a robot's footprint (0.172 m apart is contact)
V_MAX = 0.3  # [m/s] both sides
REACHED = 0.1  # [m] a robot reached its goal (IR-SIM's goal threshold too)


def ring(n: int, r: float) -> list[tuple[float, float, float]]:
    """n starts on a circle, facing the centre."""
    return [(r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n), 2 * math.pi * k / n + math.pi)
            for k in range(n)]


def ring_radius(n: int) -> float:
    """Room on the circle for n robots 2.5 footprints apart (1.3 m for 16)."""
    return max(1.3, 2.5 * 2 * RADIUS * n / (2 * math.pi))


def mechalab(n: int, duration: float, inner: int = 1) -> dict[str, float | int]:
    """``inner`` timed runs in a process of its own (as IR-SIM's: neither side inherits the other's
    heap or caches), after a 1 s warm-up run there that loads the compiled kernels from numba's
    cache; the figures of the run of median wall time."""
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one", str(n), str(duration), str(inner)],
                         check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def mechalab_here(n: int, duration: float) -> dict[str, float | int]:
    """One run of ``lab sim``'s FleetSim in this process, timed."""
    from mechalab.protocol.scenario import parse_scenario
    from mechalab.services.robot_agent.sim import FleetSim

    r = ring_radius(n)
    starts = ring(n, r)
    lim = r + 0.6
    sc = parse_scenario({
        "name": f"swap_{n}", "duration": duration, "seed": 1, "arena": [-lim, -lim, lim, lim], "camera": "ideal",
        "limits": {"v_max": V_MAX},  # IR-SIM's speed (mechalab's default is 0.6 m/s)
        "robots": [{"id": k + 1, "pose": list(p), "controller": "vfo_apf"} for k, p in enumerate(starts)],
        "reference": {"kind": "setpoint", "targets": {k + 1: [-p[0], -p[1]] for k, p in enumerate(starts)}}})
    sim = FleetSim(sc)
    t = time.perf_counter()
    res = sim.run()
    wall = time.perf_counter() - t
    m = res.metrics
    reached = sum(1 for v in m["robots"].values() if v["final_position_error_m"] <= REACHED)
    return {"rtf": duration / wall, "wall_s": wall, "collisions": int(m["collisions"]), "converged": reached,
            "min_distance_m": m["min_robot_distance_m"]}


IRSIM_RUN = r'''
import json, statistics, sys, time
import numpy as np
import irsim
world, duration, inner = sys.argv[1], float(sys.argv[2]), int(sys.argv[4])
walls = []
for _ in range(inner):  # the environment made anew each time, its clock started after
    env = irsim.make(world, display=False, log_level="ERROR")
    steps = round(duration / env.step_time)
    t = time.perf_counter()
    collisions = 0
    for _ in range(steps):
        env.step()
        collisions += sum(bool(r.collision) for r in env.robot_list)
    walls.append(time.perf_counter() - t)
    reached = sum(bool(np.linalg.norm(r.state[:2, 0] - r.goal[:2, 0]) <= float(sys.argv[3])) for r in env.robot_list)
    env.end(0)
wall = statistics.median(walls)
print(json.dumps({"rtf": duration / wall, "wall_s": wall, "collisions": collisions, "converged": reached}))
'''


def ensure_irsim() -> Path:
    py = VENV / "bin" / "python"
    if not py.exists() or subprocess.run([str(py), "-c", "import irsim"], capture_output=True).returncode:
        print("installing ir-sim into .bench-venv (once) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", "ir-sim"], check=True)
    return py


def irsim(n: int, duration: float, inner: int = 1) -> dict[str, float | int]:
    py = ensure_irsim()
    r = ring_radius(n)
    starts = ring(n, r)
    half = r + 0.6
    world = {
        "world": {"height": 2 * half, "width": 2 * half, "step_time": 0.1, "sample_time": 0.1,
                  "offset": [-half, -half], "collision_mode": "stop", "control_mode": "auto"},
        "robot": [{"number": n, "distribution": {"name": "manual"}, "kinematics": {"name": "diff"},
                   "shape": {"name": "circle", "radius": RADIUS},
                   "state": [[x, y, th] for x, y, th in starts], "goal": [[-x, -y, th] for x, y, th in starts],
                   "goal_threshold": REACHED, "vel_max": [V_MAX, 2.0], "vel_min": [-V_MAX, -2.0],
                   "behavior": {"name": "rvo", "vxmax": V_MAX, "vymax": V_MAX, "acce": 1.0, "factor": 1.0}}]}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "swap.yaml"
        path.write_text(yaml.safe_dump(world))
        out = subprocess.run([str(py), "-c", IRSIM_RUN, str(path), str(duration), str(REACHED), str(inner)], check=True,
                             capture_output=True, text=True, cwd=tmp)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _num(x: float, digits: int) -> float | None:
    """Rounded, or None where there is no figure (JSON has no NaN)."""
    return None if math.isnan(x) else round(x, digits)


def _median_run(runs: list[dict[str, float | int]]) -> dict[str, float | int]:
    """The run with the median real-time factor (its other figures with it; the same every run for
    a deterministic sim), with every run's factor under "rtfs"."""
    order = sorted(runs, key=lambda r: r["rtf"] if not math.isnan(r["rtf"]) else 0.0)
    out = dict(order[len(order) // 2])
    out["rtfs"] = [round(r["rtf"], 2) for r in runs]  # type: ignore[assignment]
    return out


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--one":  # one side's runs, in their own process (see mechalab)
        n, duration, inner = int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
        mechalab_here(n, 1.0)
        runs = sorted((mechalab_here(n, duration) for _ in range(inner)), key=lambda r: r["wall_s"])
        print(json.dumps(runs[len(runs) // 2]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=16)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--large", type=int, default=64, help="a second, larger fleet: mechalab's figure alone (0: none)")
    ap.add_argument("--large-duration", type=float, default=90.0,
                    help="its run [s] (64 robots at 0.3 m/s need ~90 s to cross a 4.4 m circle through the crowd)")
    ap.add_argument("--peer", choices=["irsim", "none"], default="irsim",
                    help="none: mechalab's side only (the suite's smoke run, where IR-SIM cannot be installed)")
    ap.add_argument("--inner", type=int, default=3,
                    help="timed runs inside each side's process, its median wall time counts (a VM's seconds-long "
                         "slow spells hit mechalab's 1-s runs harder than IR-SIM's 3-s ones)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each side, alternated (the VM's speed drifts): the medians are compared")
    a = ap.parse_args()
    if a.repeat < 1 or a.inner < 1:
        ap.error("--repeat and --inner must be at least 1")
    ours_runs, peer_runs = [], []
    for _ in range(a.repeat):  # alternated, so that a slow minute of the machine hits both sides
        ours_runs.append(mechalab(a.robots, a.duration, a.inner))
        peer_runs.append(irsim(a.robots, a.duration, a.inner) if a.peer == "irsim"
                         else {"rtf": math.nan, "collisions": -1, "converged": -1})
    ours, peer = _median_run(ours_runs), _median_run(peer_runs)
    ratio = ours["rtf"] / peer["rtf"]
    # each run against its neighbour in time
    paired = sorted(o["rtf"] / p["rtf"] for o, p in zip(ours_runs, peer_runs, strict=True))
    print(f"{a.robots} robots swapping to their antipodes, {a.duration:.0f} s simulated, one core each, "
          f"median of {a.repeat} alternated runs (mechalab {ours['rtfs']}, IR-SIM {peer['rtfs']}):")
    print(f"  mechalab lab sim (1 ms plant, firmware, link, VFO + APF): {ours['rtf']:.1f}x real time, "
          f"{ours['collisions']} collisions, {ours['converged']}/{a.robots} at their goals "
          f"(closest pair {ours['min_distance_m']:.3f} m)")
    print(f"  IR-SIM RVO (0.1 s step):                                  {peer['rtf']:.1f}x real time, "
          f"{peer['collisions']} collision steps, {peer['converged']}/{a.robots} at their goals")
    print(f"  ratio mechalab / IR-SIM: {ratio:.2f} (of the medians); run by run "
          f"{', '.join(f'{x:.2f}' for x in paired)}")
    out = {"bench": "fleet_peers", "robots": a.robots, "duration_s": a.duration, "mechalab_rtf": round(ours["rtf"], 2),
           "irsim_rtf": _num(peer["rtf"], 2), "ratio": _num(ratio, 3), "collisions": ours["collisions"],
           "converged": ours["converged"], "irsim_collisions": peer["collisions"], "irsim_converged": peer["converged"],
           "ratio_paired_median": _num(paired[len(paired) // 2], 3), "repeat": a.repeat,
           "mechalab_rtfs": ours["rtfs"], "irsim_rtfs": [_num(x, 2) for x in peer["rtfs"]]}
    if a.large:
        big = _median_run([mechalab(a.large, a.large_duration, a.inner) for _ in range(a.repeat)])
        print(f"  mechalab, {a.large} robots, {a.large_duration:.0f} s: {big['rtf']:.1f}x real time {big['rtfs']}, "
              f"{big['collisions']} collisions, "
              f"{big['converged']}/{a.large} at their goals")
        out.update({f"mechalab_rtf_{a.large}": round(big["rtf"], 2), f"mechalab_rtfs_{a.large}": big["rtfs"],
                    f"duration_s_{a.large}": a.large_duration,
                    f"collisions_{a.large}": big["collisions"],
                    f"converged_{a.large}": big["converged"]})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
