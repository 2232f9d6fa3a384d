"""Recorder write rate: messages of a 16-robot fleet turned into rows and inserted into SQLite.

A second of the fleet at full rate is 25 pose frames (16 poses each), 50 ground-truth batches
(16 bodies), 160 telemetry samples: 25 + 400 + 800 + 160 = 1385 rows.  The recorder writes what it
received every 0.25 s in one transaction (``executemany``); the baseline, measured in the same run,
is one transaction per message — the obvious first version.  Prints medians over repeats and how
many times faster than the fleet produces rows each is.  The last line is JSON.

    python bench/recorder_rate.py [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from typing import Any

from sqlalchemy import insert

from mechalab.protocol.codec import Envelope
from mechalab.protocol.messages import Body, GroundTruth, LinkStats, PoseFrame, RobotPose, Telemetry
from mechalab.services.console import db
from mechalab.services.console.recorder import FLUSH_S, to_rows

N = 16
ROWS_PER_S = 25 * (1 + N) + 50 * N + 10 * N


def fleet_seconds(seconds: float) -> list[tuple[float, str, Envelope[Any]]]:
    """(time, table, envelope) of ``seconds`` of a 16-robot fleet, in time order."""
    out: list[tuple[float, str, Envelope[Any]]] = []
    for k in range(int(seconds * 50)):
        t = k / 50
        if k % 2 == 0:
            body = PoseFrame(frame=k // 2, capture_time=t, period=0.04, processing_time=0.005,
                             poses=[RobotPose(id=r, x=0.1 * r, y=0.2, theta=0.3) for r in range(1, N + 1)])
            out.append((t, "pose_frames", Envelope("pose_frame", 1, "localizer.0", 1, k // 2, t, body)))
        truth = GroundTruth(t=t, bodies=[Body(robot=r, x=0.1 * r, y=0.2, theta=0.3, v=0.2, omega=0.1)
                                         for r in range(1, N + 1)])
        out.append((t, "truth", Envelope("truth", 1, "robots.1-16", 1, k, t, truth)))
        if k % 5 == 0:
            for r in range(1, N + 1):
                tel = Telemetry(robot=r, state="RUN", mode="formation", controller="vfo_apf", pose=[0.1, 0.2, 0.3],
                                pose_age=0.02, reference=[0.1, 0.2, 0.3], error_position=0.002, error_heading=0.01,
                                u=[0.2, 0.1], wheel_speed=[5.0, 5.1], torque=[0.01, 0.01], battery=12.4,
                                ir_min=0.2, link=LinkStats(kind="rs232", tx_frames=k, rx_frames=k))
                out.append((t, "telemetry", Envelope("telemetry", 1, f"robot_agent.{r}", 1, k // 5, t, tel)))
    return out


def batched(msgs: list[tuple[float, str, Envelope[Any]]], url: str) -> tuple[float, int]:
    engine = db.connect(url)
    rows = 0
    t0 = time.perf_counter()
    k = 0
    while k < len(msgs):  # one flush per FLUSH_S of fleet time, as the recorder does
        t_end = msgs[k][0] + FLUSH_S
        batch: dict[str, list[Envelope[Any]]] = {}
        while k < len(msgs) and msgs[k][0] < t_end:
            batch.setdefault(msgs[k][1], []).append(msgs[k][2])
            k += 1
        with engine.begin() as conn:
            for table, envs in batch.items():
                for name, r in to_rows("bench", table, envs).items():
                    if r:
                        conn.execute(insert(db.TABLES[name]), r)
                        rows += len(r)
    took = time.perf_counter() - t0
    engine.dispose()
    return took, rows


def per_message(msgs: list[tuple[float, str, Envelope[Any]]], url: str) -> tuple[float, int]:
    engine = db.connect(url)
    rows = 0
    t0 = time.perf_counter()
    for _, table, env in msgs:
        with engine.begin() as conn:
            for name, r in to_rows("bench", table, [env]).items():
                if r:
                    conn.execute(insert(db.TABLES[name]), r)
                    rows += len(r)
    took = time.perf_counter() - t0
    engine.dispose()
    return took, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="fleet seconds written per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    msgs = fleet_seconds(args.seconds)
    res: dict[str, list[float]] = {"batched": [], "per_message": []}
    rows = 0
    with tempfile.TemporaryDirectory() as d:
        for rep in range(args.repeats):
            for name, fn in (("batched", batched), ("per_message", per_message)):
                took, rows = fn(msgs, f"sqlite:///{d}/{name}{rep}.db")
                res[name].append(rows / took)
    b, p = statistics.median(res["batched"]), statistics.median(res["per_message"])
    print(f"16 robots at full rate produce {ROWS_PER_S} rows/s; {rows} rows per repeat ({args.seconds:g} s)")
    print(f"batched (0.25 s transactions): {b:10.0f} rows/s  = {b / ROWS_PER_S:6.1f}x the fleet's rate")
    print(f"baseline (one per message):    {p:10.0f} rows/s  = {p / ROWS_PER_S:6.1f}x the fleet's rate")
    print(f"batched / baseline: {b / p:.1f}x")
    print(json.dumps({"bench": "recorder_rate", "robots": N, "fleet_rows_per_s": ROWS_PER_S,
                      "batched_rows_per_s": round(b), "baseline_rows_per_s": round(p),
                      "batched_headroom": round(b / ROWS_PER_S, 2), "ratio_vs_baseline": round(b / p, 2)}))


if __name__ == "__main__":
    main()
