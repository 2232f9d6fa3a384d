"""A small bus program the live tests run as a separate process.

    python -m tests.helpers.bus_peer sub  KIND COUNT TIMEOUT   -> prints one JSON line of what arrived
    python -m tests.helpers.bus_peer pub  KIND COUNT PERIOD    -> waits for the subscriber's token, publishes
    python -m tests.helpers.bus_peer token NAME                -> holds a liveliness token until killed
    python -m tests.helpers.bus_peer idle NAME                 -> an idle service: token and heartbeat

KIND: small (64-byte radio frame), 1k (event of ~1 kB), big (pose frame of 254 robots, ~10 kB).
Connection settings come from the environment (LAB_ZENOH_*, LAB_FLEET, LAB_FAULTS).
"""

from __future__ import annotations

import json
import os
import sys
import time

from mechalab.protocol import keys
from mechalab.protocol.bus import Presence
from mechalab.protocol.messages import Event, Message, PoseFrame, RadioFrame, RobotPose
from mechalab.protocol.node import ServiceNode


def make(kind: str, i: int) -> Message:
    if kind == "small":
        return RadioFrame(channel=1, packet=i.to_bytes(4, "big") * 15 + b"\x00\x00\x00\x00")
    if kind == "1k":
        return Event(level="info", text=f"{i:08d}" + "x" * 492, fields={f"f{k}": float(k) for k in range(20)})
    return PoseFrame(frame=i, capture_time=float(i), period=0.04, processing_time=0.004,
                     poses=[RobotPose(id=r, x=r * 0.01, y=-r * 0.01, theta=0.1) for r in range(254)])


TYPES = {"small": RadioFrame, "1k": Event, "big": PoseFrame}


def main(argv: list[str]) -> int:
    role = argv[0]
    if role in ("token", "idle"):  # idle: an idle service skeleton, with its heartbeat
        node = ServiceNode(argv[1], heartbeat=role == "idle", handle_signals=True)
        print("ready", flush=True)
        node.wait()
        node.close()
        return 0
    kind, count = argv[1], int(argv[2])
    if role == "sub":
        timeout = float(argv[3])
        node = ServiceNode("sub", heartbeat=False)
        sub = node.subscriber(keys.everything(node.fleet).replace("**", "test/*"), TYPES[kind], mode="queue",
                              order="all", maxlen=100_000)
        token = node.session.liveliness().declare_token(keys.alive(node.fleet, "sub-ready", "0"))  # keep a reference
        done = Presence(node.session, keys.alive(node.fleet, "pub-done", "*"))
        got: list[int] = []
        intact = True
        deadline = time.monotonic() + timeout
        while len(got) < count and time.monotonic() < deadline:
            env = sub.get(timeout=0.2)
            if env is None:
                if done.alive():  # the publisher has sent everything and nothing more is queued
                    break
                continue
            got.append(env.seq)
            intact &= env.body == make(kind, env.seq)
        print(json.dumps({"received": len(got), "in_order": got == sorted(got), "intact": intact,
                          "counters": node.counters.snapshot(), "faults": sub.fault_counts()}), flush=True)
        token.undeclare()
        node.close()
        return 0
    if role == "pub":
        period = float(argv[3])
        node = ServiceNode("pub", heartbeat=False)
        ready = Presence(node.session, keys.alive(node.fleet, "sub-ready", "*"))
        if not ready.wait_until(bool, float(os.environ.get("BUS_PEER_READY_TIMEOUT", "20"))):
            print("subscriber never became ready", file=sys.stderr)
            return 1
        pub = node.publisher(keys.everything(node.fleet).replace("**", f"test/{kind}"), TYPES[kind], block=True)
        t0 = time.monotonic()
        for i in range(count):
            pub.put(make(kind, i))
            delay = t0 + (i + 1) * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing the publication rate
        # tell the subscriber we are done, and hold that until it has gone
        done = node.session.liveliness().declare_token(keys.alive(node.fleet, "pub-done", "0"))
        ready.wait_until(lambda alive: not alive, 10.0)
        done.undeclare()
        ready.undeclare()
        node.close()
        return 0
    raise SystemExit(f"unknown role {role}")


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
