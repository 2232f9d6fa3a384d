"""Drive the lab from Python: a formation task, the poses it produced, the spacing it kept, an
e-stop — everything through ``mechalab.connect``, as a user's own experiment script would.

    lab up &                                   # or any running fleet
    python examples/formation_script.py [--router tcp/127.0.0.1:7447] [--fleet lab] [--for 10]

Prints what it does, then one JSON line with the figures (frames, spacing kept, path lengths,
e-stop latency).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import mechalab

SPACING = 0.7  # [m] between neighbours of the line formation
FRAME_HZ = 25.0  # the localizer's broadcast rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--router", default=None, help="the fleet's router (default $LAB_ZENOH_CONNECT or :7447)")
    ap.add_argument("--fleet", default=None)
    ap.add_argument("--for", dest="span", type=float, default=10.0, help="seconds of poses to keep")
    args = ap.parse_args()
    with mechalab.connect(args.router, args.fleet, sender="script") as lab:
        ids = lab.wait_for(timeout=30.0)
        lab.poses(robots=ids, timeout=30.0)  # the camera sees every robot
        res = lab.task("formation", kind="circle", params={"radius": 0.6, "period": 40.0}, shape="line",
                       spacing=SPACING, start_in=0.5)
        print(f"formation acked by robots {sorted(res.acks)} "
              f"(slowest {max(res.latency.values()) * 1e3:.1f} ms)", flush=True)
        xy = []  # frames × robots × (x, y); a frame that misses a robot is left out
        for frame in lab.pose_frames(count=round(args.span * FRAME_HZ)):
            seen = {p.id: (p.x, p.y) for p in frame.poses}
            if all(r in seen for r in ids):
                xy.append([seen[r] for r in ids])
        stop = lab.estop()
        lab.estop(release=True)
        lab.task("idle")
    track = np.asarray(xy)
    gaps = np.linalg.norm(np.diff(track, axis=1), axis=2) if len(ids) > 1 else np.zeros((len(track), 0))
    path = np.linalg.norm(np.diff(track, axis=0), axis=2).sum(axis=0)
    figures = {"robots": ids, "frames": len(track), "spacing_m": SPACING,
               "neighbour_distance_final_m": [round(float(d), 3) for d in gaps[-1]] if gaps.size else [],
               "neighbour_distance_min_m": round(float(gaps.min()), 3) if gaps.size else None,
               "path_length_m": [round(float(p), 3) for p in path],
               "estop_ms": round(max(stop.latency.values()) * 1e3, 1)}
    print(f"{len(track)} frames; neighbours {figures['neighbour_distance_final_m']} m apart at the end "
          f"(wanted {SPACING}); e-stop acked in {figures['estop_ms']} ms")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
