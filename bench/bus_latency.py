"""Round-trip latency between two processes: Zenoh (raw bytes, and the typed lab bus) vs raw UDP.

Starts a router and an echo process, then ping-pongs 64-byte and 1 kB messages from this process.
Baseline: a UDP socket ping-pong between the same two processes, measured in the same run.
Prints median and p99 per case and the ratio of medians against UDP; the last line is JSON.

    python bench/bus_latency.py [--n 2000]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np

from mechalab.protocol.bus import BusSettings, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.codec import decode, encode
from mechalab.protocol.messages import Event, RadioFrame

SIZES = {"64B": 64, "1kB": 1024}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int) -> None:
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.02)
    raise SystemExit(f"router did not come up on {port}")


def typed_message(size: int) -> Event | RadioFrame:
    """A lab message whose encoding is about ``size`` bytes."""
    if size <= 64:
        return RadioFrame(channel=1, packet=b"p" * 42)
    return Event(level="info", text="x" * 480, fields={f"f{i:02d}": float(i) for i in range(30)})


# --- echo side (a separate process) ---------------------------------------------------------------
def echo(router: str, udp_port: int) -> None:
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", udp_port))

    def udp_loop() -> None:
        while True:
            data, addr = udp.recvfrom(65536)
            udp.sendto(data, addr)

    threading.Thread(target=udp_loop, daemon=True).start()
    session = open_session(BusSettings(connect=(router,)))
    pubs = {name: session.declare_publisher(f"bench/pong/{name}", express=True) for name in SIZES}
    typed_pubs = {name: session.declare_publisher(f"bench/tpong/{name}", express=True) for name in SIZES}
    clock = LabClock()
    seq = [0]

    def raw_cb(name: str):  # noqa: ANN202
        return lambda s: pubs[name].put(s.payload.to_bytes())

    def typed_cb(name: str):  # noqa: ANN202
        def cb(s) -> None:  # noqa: ANN001
            env = decode(s.payload.to_bytes())
            seq[0] += 1
            typed_pubs[name].put(encode(env.body, sender="echo", seq=seq[0], stamp=clock.now()))

        return cb

    subs = [session.declare_subscriber(f"bench/ping/{n}", raw_cb(n)) for n in SIZES]
    subs += [session.declare_subscriber(f"bench/tping/{n}", typed_cb(n)) for n in SIZES]
    token = session.liveliness().declare_token("bench/echo-ready")
    print("echo ready", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait()
    del subs, token
    close_session(session)


# --- ping side --------------------------------------------------------------------------------------
def _stats(rtts: list[float]) -> dict[str, float]:
    a = np.array(rtts) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99))}


def ping_udp(port: int, size: int, n: int) -> list[float]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(1.0)
    payload = b"u" * size
    out = []
    for i in range(n + 50):
        t = time.perf_counter()
        s.sendto(payload, ("127.0.0.1", port))
        s.recvfrom(65536)
        if i >= 50:  # warm-up
            out.append(time.perf_counter() - t)
    return out


def ping_zenoh(session, name: str, payload_fn, n: int, typed: bool) -> list[float]:  # noqa: ANN001
    got = threading.Event()
    prefix = "t" if typed else ""
    sub = session.declare_subscriber(f"bench/{prefix}pong/{name}", lambda s: got.set())
    pub = session.declare_publisher(f"bench/{prefix}ping/{name}", express=True)
    out = []
    try:
        for i in range(n + 50):
            got.clear()
            t = time.perf_counter()
            pub.put(payload_fn(i))
            if not got.wait(2.0):
                raise SystemExit(f"no pong for {prefix}{name} #{i}")
            if i >= 50:
                out.append(time.perf_counter() - t)
    finally:
        sub.undeclare()
        pub.undeclare()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--echo", nargs=2, metavar=("ROUTER", "UDP_PORT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        echo(args.echo[0], int(args.echo[1]))
        return
    port, udp_port = _free_port(), _free_port()
    router = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, LAB_ROUTER_LISTEN=router, LAB_RERUN="off")
    procs = [subprocess.Popen([sys.executable, "-m", "mechalab.protocol.router"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        _wait_port(port)
        procs.append(subprocess.Popen([sys.executable, __file__, "--echo", router, str(udp_port)], env=env,
                                      stdout=subprocess.PIPE, start_new_session=True))
        assert procs[1].stdout is not None
        procs[1].stdout.readline()
        session = open_session(BusSettings(connect=(router,)))
        from mechalab.protocol.bus import Presence

        Presence(session, "bench/echo-ready").wait_until(bool, 10.0)
        clock = LabClock()
        results: dict[str, dict[str, float]] = {}
        for name, size in SIZES.items():
            msg = typed_message(size)
            wire = len(encode(msg, sender="ping", seq=0, stamp=0.0))
            samples: dict[str, list[float]] = {"udp": [], "raw": [], "typed": []}
            rounds = 5  # interleave the three so CPU frequency and load affect them alike
            for _ in range(rounds):
                samples["udp"] += ping_udp(udp_port, size, args.n // rounds)
                samples["raw"] += ping_zenoh(session, name, lambda i, s=size: b"z" * s, args.n // rounds, typed=False)
                samples["typed"] += ping_zenoh(session, name, lambda i, m=msg: encode(m, sender="ping", seq=i,
                                               stamp=clock.now()), args.n // rounds, typed=True)
            udp, raw, typed = (_stats(samples[k]) for k in ("udp", "raw", "typed"))
            results[name] = {
                "udp_median_ms": udp["median_ms"], "udp_p99_ms": udp["p99_ms"],
                "zenoh_median_ms": raw["median_ms"], "zenoh_p99_ms": raw["p99_ms"],
                "typed_median_ms": typed["median_ms"], "typed_p99_ms": typed["p99_ms"], "typed_wire_bytes": wire,
                "ratio_zenoh_vs_udp": raw["median_ms"] / udp["median_ms"],
                "ratio_typed_vs_udp": typed["median_ms"] / udp["median_ms"],
            }
            r = results[name]
            print(f"{name:>4}: UDP {r['udp_median_ms']:.3f} ms (p99 {r['udp_p99_ms']:.3f})  "
                  f"Zenoh {r['zenoh_median_ms']:.3f} ms (p99 {r['zenoh_p99_ms']:.3f})  "
                  f"lab bus typed ({wire} B) {r['typed_median_ms']:.3f} ms (p99 {r['typed_p99_ms']:.3f})  "
                  f"ratio Zenoh/UDP {r['ratio_zenoh_vs_udp']:.2f}, typed/UDP {r['ratio_typed_vs_udp']:.2f}")
        close_session(session)
        print(json.dumps({"bench": "bus_latency", "n": args.n, **{f"{k}_{m}": v for k, d in results.items()
                                                                  for m, v in d.items()}}))
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


if __name__ == "__main__":
    main()
