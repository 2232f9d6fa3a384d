"""How a sweep scales on this machine: runs per second on 1 and on 2 local Dask workers (their
ratio is the scaling), against the same runs called in-process one after the other (``run_one``,
what ``lab sim`` does for one run) — the baseline of the same run of this benchmark.

The runs: a two-robot formation under Bernoulli pose loss (noisy camera), every run its own seed.
The sweep's wall time includes starting its cluster (its workers load the compiled kernels once
each), so the overhead per run is what a sweep of this many runs pays beyond the runs themselves.

    python bench/sweep_scale.py [--runs 24] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from mechalab.services.console.sweep.engine import cluster, run_sweep
from mechalab.services.console.sweep.runner import run_one
from mechalab.services.console.sweep.spec import SweepSpec

SCENARIO = {
    "name": "sweep_scale", "duration": 20.0, "seed": 0, "camera": "noisy",
    "robots": [{"id": 1, "pose": [0.3, -0.9, 1.57], "controller": "vfo_apf"},
               {"id": 2, "pose": [-0.3, 0.9, -1.57], "controller": "vfo_apf"}],
    "reference": {"kind": "lemniscate", "center": [0.0, 0.0], "a": 1.2, "b": 0.5, "period": 40.0,
                  "offsets": {1: [0.0, 0.35], 2: [0.0, -0.35]}},
    "faults": {"rules": [{"key": "lab/*/poses", "loss": 0.2}]},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds a run")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sweep_scale.yaml"
        path.write_text(yaml.safe_dump({**SCENARIO, "duration": a.duration}))
        spec = SweepSpec.build(path, [], f"0-{a.runs - 1}")
        runs = spec.runs()
        run_one(runs[0])  # the kernels loaded (from numba's cache) before the clock starts
        per_run = []
        for r in runs:
            t = time.perf_counter()
            row = run_one(r)
            per_run.append(time.perf_counter() - t)
            assert row["status"] == "ok", row
        inproc = sum(per_run)
        t = time.perf_counter()
        with cluster(workers=1) as client:
            client.submit(sum, [1]).result()
        start_s = time.perf_counter() - t
        out: dict[int, dict[str, float]] = {}
        for workers in (1, 2):
            res = run_sweep(spec, Path(tmp) / f"w{workers}", workers=workers, runs=runs)
            assert res.ran == a.runs and res.failed == 0, res
            out[workers] = {"wall_s": res.wall_s, "runs_per_s": res.ran / res.wall_s}
    base = a.runs / inproc
    print(f"in-process, one after the other: {statistics.median(per_run):.3f} s a run (median), "
          f"{base:.2f} runs/s (baseline)")
    for w, f in out.items():
        print(f"lab sweep, {w} local worker{'s' if w > 1 else ''}: {f['runs_per_s']:.2f} runs/s "
              f"({f['wall_s']:.1f} s for {a.runs}, cluster start included), ratio to in-process "
              f"{f['runs_per_s'] / base:.2f}")
    scaling = out[2]["runs_per_s"] / out[1]["runs_per_s"]
    overhead = out[1]["wall_s"] / a.runs - inproc / a.runs
    print(f"scaling 1 -> 2 workers: {scaling:.2f}x; overhead per run on one worker: {1e3 * overhead:.0f} ms "
          f"(a local cluster starts in {start_s:.1f} s)")
    print(json.dumps({"bench": "sweep_scale", "runs": a.runs, "duration_s": a.duration,
                      "in_process_s_per_run": statistics.median(per_run), "in_process_runs_per_s": base,
                      "workers_1_runs_per_s": out[1]["runs_per_s"], "workers_2_runs_per_s": out[2]["runs_per_s"],
                      "scaling_2_over_1": scaling, "overhead_s_per_run": overhead, "cluster_start_s": start_s,
                      "ratio_1_worker_to_in_process": out[1]["runs_per_s"] / base}))


if __name__ == "__main__":
    main()
