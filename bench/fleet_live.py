"""The fleet live for ``--for`` seconds as a user runs it: ``lab up`` of every service (router,
localizer with the rendered camera, 4 robots over RS232, recorder, heli and pkm rigs, Rerun
recordings saved) on ``--scenario``, while a ``lab`` command runs every ``--every`` seconds
(``mechalab/services/console/cmdload.py``). Prints: pose frames later than their slot (a frame number
skipped, or published after its next slot began), STALE entered, board and control loop slots
missed, the e-stop at the end (until every robot acked), RSS and CPU per service, ``.rrd`` bytes
per second per service. Baseline, in the same run: the camera's nominal frame count over the span.
Goals (issue 16): frames late < 0.1 %, no STALE, loops < 0.5 % missed, e-stop ≤ 50 ms, RSS ≤ 150 MB,
every ``.rrd`` ≤ 200 kB/s. The last line is JSON.

    python bench/fleet_live.py [--for 300] [--robots 4] [--scenario scenarios/formation_4_obstacle.yaml]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import tempfile
import time
from pathlib import Path

import mechalab
from mechalab.protocol import keys
from mechalab.protocol.bus import Subscriber
from mechalab.protocol.messages import Event, PoseFrame, ServiceStats
from mechalab.services.console.cmdload import CommandLoad
from mechalab.services.console.launcher import Fleet, LaunchOptions

ROOT = Path(__file__).resolve().parents[1]
FRAME_HZ = 25.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--for", dest="span", type=float, default=300.0, help="seconds of the run")
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios/formation_4_obstacle.yaml"),
                    help="a fleet scenario, or 'none' for --robots in lab up's default layout")
    ap.add_argument("--every", type=float, default=3.0, help="seconds between the load's commands")
    ap.add_argument("--camera", choices=["rendered", "ideal"], default="rendered")
    ap.add_argument("--without", default="", help="services left out, comma separated (e.g. heli,pkm)")
    a = ap.parse_args()
    os.environ["LAB_CAMERA"] = a.camera  # lab up passes it to the localizer, as `LAB_CAMERA=ideal lab up` does
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp)
        scenario = None if a.scenario == "none" else Path(a.scenario)
        fleet = Fleet(LaunchOptions(port=0, profiles=("rigs",), robots=a.robots, scenario=scenario, rerun="save",
                                    recordings=rec,
                                    echo_logs=False, fleet=f"l{os.getpid()}",
                                    without=tuple(w for w in a.without.split(",") if w)), out=lambda s: None)
        fleet.start()
        endpoint = f"tcp/127.0.0.1:{fleet.port}"
        lab = load = None
        frames: list[tuple[int, float, float, float]] = []  # frame, capture, period, published
        stale: list[str] = []
        try:
            lab = mechalab.connect(endpoint, fleet.opts.fleet, sender="bench")
            con = lab.console
            name = fleet.opts.fleet
            ids = lab.wait_for(timeout=30.0)
            lab.poses(timeout=60.0, robots=ids)  # the camera sees every robot
            poses = Subscriber(con.session, keys.poses(name), PoseFrame, receiver="bench", clock=con.clock,
                               mode="queue", order="all", maxlen=100_000)
            events = Subscriber(con.session, keys.events(name), Event, receiver="bench", clock=con.clock,
                                mode="queue", order="all", maxlen=100_000)
            stats = Subscriber(con.session, keys.stats(name), ServiceStats, receiver="bench", clock=con.clock,
                               mode="latest_per_key")
            load = CommandLoad(endpoint, name, a.every).start()
            t0 = time.monotonic()
            version = 0
            lag_ms: dict[str, float] = {}
            stats_seen = -1
            while time.monotonic() - t0 < a.span:
                for env in poses.drain():
                    b = env.body
                    frames.append((b.frame, b.capture_time, b.period, env.stamp))
                for env in events.drain():
                    if "-> STALE" in env.body.text:
                        stale.append(env.body.text)
                if stats.version != stats_seen:  # a new heartbeat: each loop's worst lag over the run
                    stats_seen = stats.version
                    for env in stats.latest_per_key().values():
                        for lp in env.body.loops:
                            k = f"{env.body.service}/{env.body.instance}:{lp.name}"
                            lag_ms[k] = max(lag_ms.get(k, 0.0), lp.late_max_ms)
                version = poses.wait_newer(version, 0.5)
            load.stop()
            res = con.estop()
            estop_ms = max(res.latency.values()) * 1e3 if res.latency and not res.missing else float("nan")
            con.estop(release=True)
            final = {f"{e.body.service}/{e.body.instance}": e.body for e in stats.latest_per_key().values()}
        finally:
            if load is not None:
                load.stop()
            if lab is not None:
                lab.close()
            fleet.stop()
        rrd = {p.stem: p.stat().st_size for p in rec.rglob("*.rrd")}
    nums = [f[0] for f in frames]
    skipped = sum(max(0, b - a - 1) for a, b in itertools.pairwise(nums))
    published_late = sum(1 for _, cap, _per, pub in frames if pub - cap > 1.0 / FRAME_HZ)
    slots = (nums[-1] - nums[0] + 1) if nums else 0
    late_fraction = (skipped + published_late) / slots if slots else float("nan")
    loops: dict[str, dict[str, float]] = {}
    for key, s in final.items():
        for lp in s.loops:
            if lp.name in ("board", "control", "frame", "tick", "swarm"):
                total = lp.ticks + lp.missed
                loops[f"{key}:{lp.name}"] = {"missed": lp.missed, "slots": total,
                                             "fraction": lp.missed / total if total else 0.0,
                                             "lag_max_ms": round(lag_ms.get(f"{key}:{lp.name}", 0.0), 1)}
    robot_loops = [v for k, v in loops.items() if k.split(":")[1] in ("board", "control")]
    loop_missed = max((v["fraction"] for v in robot_loops), default=float("nan"))
    span = a.span
    out = {"bench": "fleet_live", "span_s": span, "camera": a.camera, "without": a.without, "robots": len(ids),
           "load_commands": load.ran if load else 0,
           "frames": len(frames), "frames_expected": round(span * FRAME_HZ), "frames_skipped": skipped,
           "frames_published_late": published_late, "frames_late_fraction": late_fraction,
           "stale_entered": len(stale), "loop_missed_fraction": loop_missed, "estop_ms": round(estop_ms, 1),
           "loops": loops, "rss_mb": {k: round(s.rss_mb) for k, s in final.items()},
           "cpu_percent": {k: round(s.cpu_percent) for k, s in final.items()},
           "rrd_bytes_per_s": {k: round(v / span) for k, v in rrd.items()}}
    print(f"{span:.0f} s live, {len(ids)} robots, {out['load_commands']} lab commands: {len(frames)} pose frames "
          f"({out['frames_expected']} slots nominal), {skipped} skipped + {published_late} published late = "
          f"{100 * late_fraction:.3f} % late; STALE entered {len(stale)}; robot loops missed at most "
          f"{100 * loop_missed:.3f} %; e-stop {estop_ms:.1f} ms")
    for k, v in sorted(loops.items()):
        print(f"  loop {k:36s} missed {v['missed']:6d} of {v['slots']:7d} ({100 * v['fraction']:.3f} %), "
              f"worst lag {v['lag_max_ms']:.0f} ms")
    for k in sorted(final):
        print(f"  {k:28s} RSS {out['rss_mb'][k]:4d} MB  CPU {out['cpu_percent'][k]:4d} %")
    for k, v in sorted(out["rrd_bytes_per_s"].items()):
        print(f"  {k + '.rrd':28s} {v / 1000:7.1f} kB/s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
