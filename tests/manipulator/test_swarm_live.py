"""The swarm live: ``lab up``'s launcher with a ``kind: manipulator`` scenario starts one agent
process per manipulator (the robot agent's manipulator variant), under both ``sync`` modes:
``lockstep`` (each agent waits for every peer's step) and ``free`` (each at its own rate, peers
predicted by the law and corrected by their messages, never waiting). The trajectories are
``lab sim``'s to the last bit (free: as long as no agent stopped for a silent peer, which the
agents' counters say), L falls, every avoidance function stays positive, the recorder stores the
states and ``lab report`` draws the seed's panels from the database."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.messages import ManipulatorState, ServiceStats
from mechalab.protocol.scenario import scenario_with
from mechalab.services.console.cli import app
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm
from mechalab.services.manipulator.swarm import domain_margins, terms
from mechalab.services.manipulator.watch import States, agent_counters, states_until

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]
ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios/manip_arrowhead_4.yaml"
SWARM_T = 8.0  # [s] of swarm time to run live


@pytest.mark.parametrize("sync", ["lockstep", "free"])
def test_swarm_runs_live_as_separate_processes(tmp_path: Path, sync: str) -> None:
    scenario = scenario_with(SCENARIO, tmp_path / "swarm.yaml", sync=sync)
    sc = load_manipulator_scenario(scenario)
    p = sc.params_()
    fleet = Fleet(LaunchOptions(port=0, rerun="off", recordings=tmp_path, echo_logs=False, fleet=f"s{os.getpid()}",
                                only=("robots", "recorder"), scenario=scenario), out=lambda s: None)
    fleet.start()
    session = None
    seen: States = {}
    k_end, wall = 0, 0.0
    try:
        session = open_session(BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",),
                                           fleet=fleet.opts.fleet))
        sub = Subscriber(session, keys.manipulator(fleet.opts.fleet, "*"), ManipulatorState, receiver="t",
                         clock=clock_from_env(), mode="queue", order="all", maxlen=100_000)
        live = {k for k in fleet.presence.alive() if "/manipulator/" in k} if fleet.presence else set()
        assert len(live) == len(sc.robots), live  # one agent process per manipulator
        stats = Subscriber(session, keys.stats(fleet.opts.fleet, "manipulator"), ServiceStats, receiver="t",
                           clock=clock_from_env(), mode="latest_per_key")
        seen, k_end, wall = states_until(sub, [r.id for r in sc.robots], sc.dt, SWARM_T, timeout=60.0)
        stops = agent_counters(stats, [str(r.id) for r in sc.robots], k_end, "manip.stops")
    finally:
        if session is not None:
            close_session(session)
        fleet.stop()
    assert k_end * sc.dt >= SWARM_T, {r: max(s, default=0) for r, s in seen.items()}
    common = sorted(set.intersection(*(set(s) for s in seen.values())))
    # the agents start stepping once all are up, and this subscriber may join steps later (on a
    # loaded machine, 2 s of swarm time later): what it saw runs from common[0] (the real-time
    # factor, from the steps' completion times, is bench/swarm_live.py's)
    print(f"live swarm: steps {common[0]}..{k_end} seen ({(k_end - common[0]) * sc.dt:.2f} s of swarm time) "
          f"in {wall:.1f} s wall")
    # the distributed trajectory is the centralised one
    run = run_swarm(sc, k_end * sc.dt, every=1)
    X_live = np.array([seen[r.id][k_end].state for r in sc.robots])
    diff = np.abs(X_live - run.X[-1]).max()
    print(f"live vs lab sim at t = {k_end * sc.dt:.2f} s: largest difference of any state {diff:.3g}")
    print(f"sync {sync}: stops for a silent peer per agent {stops}")
    if sync == "lockstep" or not any(stops.values()):
        assert diff == 0.0  # the same closed loop, peers exact or predicted exactly: bit for bit
    # L falls from the swarm's start, lab sim's L at step 0 (the same initial state), not from the
    # first state this subscriber saw: joined at 2 s, that was L = 639 of 948 already
    Ls = [seen[sc.robots[0].id][k].lyapunov for k in common[1:]]
    assert Ls[-1] < 0.5 * float(run.L[0]), (common[0], Ls[0], Ls[-1])
    worst = min(min(domain_margins(terms(np.array([seen[r.id][k].state for r in sc.robots]), p)).values())
                for k in common[::10])
    assert worst > 0, worst
    # the recorder stored every member's states; lab report draws the panels from the database
    res = CliRunner().invoke(app, ["report", fleet.run_id, "--recordings", str(tmp_path),
                                   "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "swarm run" in res.output and (tmp_path / "rep" / "b_formation.png").is_file()
