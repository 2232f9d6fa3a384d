"""E-stop on the live fleet under command load: ``--pairs`` e-stop/release pairs from a console
while a ``lab`` command runs every ``--every`` seconds (``mechalab/services/console/cmdload.py``: each a
fresh Python process joining the bus, what a user's typing costs the fleet). The
figure is, per e-stop, the time until every robot acked ``ESTOP`` (each ack's own lab-time stamp
less the send time: when the robot acted, not when the console read it); p50 / p99 / max, and the
slowest ones with the robot that was last. Baseline, in the same run: the same pairs with no
command load. Goal: p99 ≤ 50 ms, max ≤ 100 ms. The last line is JSON.

    python bench/estop.py [--robots 4] [--pairs 500] [--every 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
from pathlib import Path

import mechalab
from mechalab.services.console.cmdload import CommandLoad
from mechalab.services.console.launcher import Fleet, LaunchOptions


def pairs(lab: mechalab.Lab, n: int, period: float) -> tuple[list[float], list[tuple[float, int]]]:
    """n e-stop/release pairs, one every ``period`` s of wall time (a pace, so the load's commands
    fall among them): every robot's worst ack latency per e-stop [s], and the slowest (latency,
    last robot)."""
    worst: list[float] = []
    slow: list[tuple[float, int]] = []
    pace = threading.Event()
    for _ in range(n):
        pace.wait(period)
        res = lab.estop()  # LabError unless every robot acked
        last = max(res.latency, key=lambda r: res.latency[r])
        worst.append(res.latency[last])
        slow.append((res.latency[last], last))
        lab.estop(release=True)
    return worst, sorted(slow, reverse=True)[:5]


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--pairs", type=int, default=500)
    ap.add_argument("--every", type=float, default=2.0, help="seconds between the load's commands")
    ap.add_argument("--period", type=float, default=0.1, help="seconds between e-stops")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fleet = Fleet(LaunchOptions(port=0, profiles=("rigs",), robots=a.robots, rerun="off", recordings=Path(tmp),
                                    echo_logs=False,
                                    fleet=f"e{os.getpid()}"), out=lambda s: None)
        fleet.start()
        endpoint = f"tcp/127.0.0.1:{fleet.port}"
        load: CommandLoad | None = None
        try:
            with mechalab.connect(endpoint, fleet.opts.fleet, sender="bench") as lab:
                lab.poses(timeout=60.0, robots=range(1, a.robots + 1))  # the camera sees every robot
                quiet, _ = pairs(lab, max(20, a.pairs // 5), a.period)
                load = CommandLoad(endpoint, fleet.opts.fleet, a.every).start()
                loaded, slow = pairs(lab, a.pairs, a.period)
        finally:
            if load is not None:
                load.stop()
            fleet.stop()
    ms = [x * 1e3 for x in loaded]
    q = [x * 1e3 for x in quiet]
    out = {"bench": "estop", "robots": a.robots, "pairs": a.pairs, "load_commands": load.ran if load else 0,
           "estop_p50_ms": round(statistics.median(ms), 1), "estop_p99_ms": round(pct(ms, 0.99), 1),
           "estop_max_ms": round(max(ms), 1), "quiet_p50_ms": round(statistics.median(q), 1),
           "quiet_p99_ms": round(pct(q, 0.99), 1), "quiet_max_ms": round(max(q), 1),
           "over_50_ms": sum(x > 50 for x in ms), "slowest": [[round(s * 1e3, 1), r] for s, r in slow]}
    print(f"e-stop acked by all {a.robots} robots, {a.pairs} pairs under {load.ran if load else 0} lab commands: p50 "
          f"{out['estop_p50_ms']} ms, p99 {out['estop_p99_ms']} ms, max {out['estop_max_ms']} ms "
          f"({out['over_50_ms']} over 50 ms; slowest [ms, last robot] {out['slowest']})")
    print(f"baseline, no command load, {len(q)} pairs: p50 {out['quiet_p50_ms']} ms, p99 {out['quiet_p99_ms']} ms, "
          f"max {out['quiet_max_ms']} ms (ratio of the p99s {out['estop_p99_ms'] / max(out['quiet_p99_ms'], 0.1):.2f})")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
