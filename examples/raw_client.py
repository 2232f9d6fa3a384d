"""Read the lab's poses with nothing of mechalab: plain Zenoh and msgpack, as the README's wire
section describes them — what a third-party tool (another language, another lab) needs.

    python examples/raw_client.py [--router tcp/127.0.0.1:7447] [--fleet lab] [--frames 10]

Prints one JSON line per pose frame: frame number, capture time and every robot's (id, x, y, θ).
"""

from __future__ import annotations

import argparse
import itertools
import json
import zlib
from collections.abc import Iterator
from typing import Any

import msgpack
import zenoh


def pose_frames(router: str, fleet: str = "lab") -> Iterator[dict[str, Any]]:
    """Every pose frame's body, as it arrives; a frame whose CRC-32 does not match is skipped."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([router]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        subscriber = session.declare_subscriber(f"lab/{fleet}/poses")  # held: dropped, it is undeclared
        for sample in subscriber:
            raw = sample.payload.to_bytes()
            packed, crc = raw[:-4], int.from_bytes(raw[-4:], "big")  # the msgpack array, its CRC-32
            if zlib.crc32(packed) != crc:
                continue
            tag, _version, _sender, _incarnation, _seq, _stamp, body = msgpack.unpackb(packed)
            if tag == "pose_frame":
                yield body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--router", default="tcp/127.0.0.1:7447")
    ap.add_argument("--fleet", default="lab")
    ap.add_argument("--frames", type=int, default=10, help="stop after this many frames (0: never)")
    args = ap.parse_args()
    frames = pose_frames(args.router, args.fleet)
    for body in itertools.islice(frames, args.frames or None):
        poses = [[p["id"], round(p["x"], 4), round(p["y"], 4), round(p["theta"], 4)] for p in body["poses"]]
        print(json.dumps({"frame": body["frame"], "t": body["capture_time"], "poses": poses}), flush=True)
    frames.close()  # leaves the session


if __name__ == "__main__":
    main()
