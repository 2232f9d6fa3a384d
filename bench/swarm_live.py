"""The live manipulator swarm — one process per member, over Zenoh — against ``lab sim``: the
real-time factor (swarm time advanced per wall second, from the step every member has left to the
last), and the deviation from the centralised run over the same span: final end-effector errors,
the largest state difference, the least avoidance value along the run and L. Baseline, in the
same run: ``lab sim``'s own real-time factor on one core over that span. The last line is JSON.

    python bench/swarm_live.py [--scenario F] [--sync free|lockstep] [--for S]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.messages import ManipulatorState, ServiceStats
from mechalab.protocol.scenario import scenario_with
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm
from mechalab.services.manipulator.swarm import domain_margins, terms
from mechalab.services.manipulator.watch import agent_counters

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios/manip_arrowhead_4.yaml")
    ap.add_argument("--sync", choices=["free", "lockstep"], default="free")
    ap.add_argument("--for", dest="span", type=float, default=20.0, help="swarm seconds to run live")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = scenario_with(a.scenario, Path(tmp) / "swarm.yaml", sync=a.sync)
        sc = load_manipulator_scenario(path)
        p = sc.params_()
        ids = [r.id for r in sc.robots]
        fleet = Fleet(LaunchOptions(port=0, rerun="off", recordings=Path(tmp), echo_logs=False,
                                    fleet=f"b{os.getpid()}", only=("robots",), scenario=path), out=lambda s: None)
        fleet.start()
        session = None
        seen: dict[int, dict[int, ManipulatorState]] = {r: {} for r in ids}
        first: dict[int, float] = {}  # step -> wall time it was complete
        try:
            session = open_session(BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",),
                                               fleet=fleet.opts.fleet))
            clock = clock_from_env()
            sub = Subscriber(session, keys.manipulator(fleet.opts.fleet, "*"), ManipulatorState, receiver="b",
                             clock=clock, mode="queue", order="all", maxlen=200_000)
            stats = Subscriber(session, keys.stats(fleet.opts.fleet, "manipulator"), ServiceStats, receiver="b",
                               clock=clock, mode="latest_per_key")
            version, k_end = 0, 0
            deadline = time.monotonic() + 3 * a.span + 60
            while k_end * sc.dt < a.span and time.monotonic() < deadline:
                for env in sub.drain():
                    k = round(env.body.t / sc.dt)
                    seen[env.body.robot][k] = env.body
                    if k not in first and all(k in s for s in seen.values()):
                        first[k] = time.monotonic()
                        k_end = max(k_end, k)
                version = sub.wait_newer(version, 0.5)
            stops = agent_counters(stats, [str(r) for r in ids], k_end, "manip.stops")
        finally:
            if session is not None:
                close_session(session)
            fleet.stop()
    moving = sorted(k for k in first if k >= 1)
    k0 = moving[0]
    wall = first[k_end] - first[k0]
    rtf = (k_end - k0) * sc.dt / wall if wall > 0 else float("nan")
    t0 = time.perf_counter()
    ref = run_swarm(sc, k_end * sc.dt, every=1)
    sim_rtf = k_end * sc.dt / (time.perf_counter() - t0)
    common = sorted(set.intersection(*(set(s) for s in seen.values())))
    X_live = np.array([[seen[r][k].state for r in ids] for k in common])
    X_ref = ref.X[common]
    err = lambda X: np.linalg.norm(X[:, :2] - terms(X, p).P, axis=1)  # noqa: E731
    e_live, e_ref = err(X_live[-1]), err(X_ref[-1])
    least = min(min(domain_margins(terms(x, p)).values()) for x in X_live[::5])
    L_live = np.array([seen[ids[0]][k].lyapunov for k in common])
    L_dev = float(np.max(np.abs(L_live - ref.L[common]) / np.abs(ref.L[common])))
    out = {"bench": "swarm_live", "scenario": sc.name, "sync": a.sync, "agents": len(ids),
           "swarm_s": round(k_end * sc.dt, 2), "real_time_factor": round(rtf, 3),
           "lab_sim_real_time_factor": round(sim_rtf, 2), "ratio_live_to_lab_sim": round(rtf / sim_rtf, 3),
           "max_final_error_difference_m": float(np.abs(e_live - e_ref).max()),
           "final_error_m": [round(float(e), 4) for e in e_live],
           "max_state_difference": float(np.abs(X_live - X_ref).max()), "L_max_relative_difference": L_dev,
           "min_margin": least, "steps_compared": len(common), "stops": stops}
    print(f"{sc.name}, sync {a.sync}, {len(ids)} agent processes: {out['swarm_s']} s of swarm time at "
          f"{rtf:.3f}x real time (lab sim on one core: {sim_rtf:.1f}x; live / lab sim {rtf / sim_rtf:.3f})")
    print(f"deviation from lab sim over {len(common)} steps: final errors {out['final_error_m']} m "
          f"(largest difference {out['max_final_error_difference_m']:.3g} m), any state "
          f"{out['max_state_difference']:.3g}, L {L_dev:.3g} relative; least avoidance value {least:.4g}; "
          f"stops for a silent peer {stops}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
