"""The manipulator swarm over a bad network: every agent's view of the others' states loses 20 %,
arrives 30 ± 20 ms late with 10 % reordered, 5 % twice and 3 % with a flipped bit. Lock-step and
the republished previous step keep the swarm moving; the checksum turns each corrupted copy into
a loss; so the trajectory is still ``lab sim``'s to the last bit, and every avoidance function
stays positive. The same under ``sync: free``: no agent waits, each predicts its peers by the law
and is corrected by what arrives; a lost copy changes nothing, and none is silent long enough
(``stale_after``) to stop an agent."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.messages import ManipulatorState, ServiceStats
from mechalab.protocol.scenario import scenario_with
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm
from mechalab.services.manipulator.swarm import domain_margins, terms
from mechalab.services.manipulator.watch import States, states_until
from tests.faults.harness import report

pytestmark = [pytest.mark.live, pytest.mark.timeout(240)]
ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios/manip_arrowhead_4.yaml"
SWARM_T = 2.0  # [s] of swarm time
STALE_AFTER = 1.0  # [s] sync free: a peer silent this long stops an agent (the scenario's: 0.5)
FAULTS = {"seed": 11, "rules": [{"key": "lab/*/robot/*/manip", "receiver": "manipulator.*", "loss": "20%",
                                 "delay_ms": 30, "jitter_ms": 20, "reorder": "10%", "duplicate": "5%",
                                 "corrupt": "3%"}]}


@pytest.mark.parametrize("sync", ["lockstep", "free"])
def test_swarm_under_loss_delay_duplication_and_corruption_is_still_lab_sims(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sync: str) -> None:
    # the network's worst silence here is ~0.1 s (20 % loss at 100 Hz, 30 + 3 x 20 ms of delay): the
    # stale limit doubled to 1 s judges that, not the machine — a 2-core VM once stalled an agent's
    # process past the scenario's 0.5 s, which stopped it, rightly, and so moved the trajectory
    scenario = scenario_with(SCENARIO, tmp_path / "swarm.yaml", sync=sync, stale_after=STALE_AFTER)
    sc = load_manipulator_scenario(scenario)
    monkeypatch.setenv("LAB_FAULTS", yaml.safe_dump(FAULTS))  # every service the launcher starts reads it
    fleet = Fleet(LaunchOptions(port=0, rerun="off", recordings=tmp_path, echo_logs=False, fleet=f"f{os.getpid()}",
                                only=("robots",), scenario=scenario), out=lambda s: None)
    fleet.start()
    session = None
    seen: States = {}
    k_end, wall = 0, 0.0
    agents = [str(r.id) for r in sc.robots]
    try:
        session = open_session(BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",),
                                           fleet=fleet.opts.fleet))
        clock = clock_from_env()
        sub = Subscriber(session, keys.manipulator(fleet.opts.fleet, "*"), ManipulatorState, receiver="t",
                         clock=clock, mode="queue", order="all", maxlen=100_000)
        stats = Subscriber(session, keys.stats(fleet.opts.fleet, "manipulator"), ServiceStats, receiver="t",
                           clock=clock, mode="latest_per_key")
        lags = Subscriber(session, keys.stats(fleet.opts.fleet, "manipulator"), ServiceStats, receiver="t",
                          clock=clock, mode="queue", order="all", maxlen=10_000)
        seen, k_end, wall = states_until(sub, [r.id for r in sc.robots], sc.dt, SWARM_T, timeout=120.0)
        # each agent's counters from a heartbeat sent after it had passed k_end
        counters: dict[str, dict[str, int]] = {}
        deadline = time.monotonic() + 10.0
        version = 0
        while len(counters) < len(agents) and time.monotonic() < deadline:
            for env in stats.latest_per_key().values():
                if env.body.instance in agents and env.body.counters.get("manip.step", 0) >= k_end:
                    counters[env.body.instance] = dict(env.body.counters)
            version = stats.wait_newer(version, 0.5)
        # the longest any agent's swarm loop went without running, over every heartbeat of the run
        lag_s = max((lp.late_max_ms for env in lags.drain() for lp in env.body.loops if lp.name == "swarm"),
                    default=0.0) / 1e3
    finally:
        if session is not None:
            close_session(session)
        fleet.stop()
    assert k_end * sc.dt >= SWARM_T, {r: max(s, default=0) for r, s in seen.items()}
    assert set(counters) == set(agents), counters
    # the faults happened, to every agent ...
    figures: dict[str, object] = {"sync": sync, "swarm_s": k_end * sc.dt, "wall_s": round(wall, 1),
                                  "loop_lag_max_ms": round(lag_s * 1e3, 1)}
    for a, c in counters.items():
        got = {k.removeprefix("rx.swarm."): v for k, v in c.items() if k.startswith("rx.swarm.")}
        assert got["fault.loss.dropped"] > 0 and got["fault.corrupt.packets"] > 0, got
        assert got["fault.duplicate.extra"] > 0 and got["fault.delay.reordered"] > 0, got
        assert got["rejected"] > 0, got  # the corrupted copies, caught by the checksum
        assert c.get("manip.stops", 0) == 0, (c, lag_s)  # never silent for stale_after: no agent stopped
        figures[a] = {k: got.get(k, 0) for k in ("received", "rejected", "fault.loss.dropped",
                                                 "fault.corrupt.packets", "fault.duplicate.extra",
                                                 "fault.delay.reordered")}
    # ... and changed nothing: the distributed run is the centralised one, bit for bit
    run = run_swarm(sc, k_end * sc.dt, every=1)
    assert len(run.X) == k_end + 1
    common = sorted(set.intersection(*(set(s) for s in seen.values())))
    worst = 0.0
    for k in common:
        X_live = np.array([seen[r.id][k].state for r in sc.robots])
        worst = max(worst, float(np.abs(X_live - run.X[k]).max()))
    assert worst == 0.0, worst
    margin = min(min(domain_margins(terms(run.X[k], sc.params_())).values()) for k in common)
    assert margin > 0, margin
    figures.update({"steps_compared": len(common), "largest_difference": worst, "smallest_avoidance": margin})
    report(f"swarm_faults_{sync}", figures)
