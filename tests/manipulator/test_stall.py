"""Stalls — an equilibrium short of the targets — detected the same way offline and in the live
agents, and shown by ``lab status``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol.messages import ServiceStats
from mechalab.services.console.status import FleetStatus, ServiceRow
from mechalab.services.console.views import swarm_line
from mechalab.services.manipulator.node import SwarmMember
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import SwarmRun, run_swarm
from mechalab.services.manipulator.stall import WINDOW, StallDetector
from mechalab.services.manipulator.swarm import terms

ROOT = Path(__file__).resolve().parents[2]
SC = load_manipulator_scenario(ROOT / "scenarios/manip_stall_2.yaml")


@pytest.fixture(scope="module")
def run() -> SwarmRun:
    return run_swarm(SC)


def test_lab_sim_reports_the_stall_and_what_holds_it(run: SwarmRun) -> None:
    st = run.metrics()["stall"]
    assert st is not None, run.metrics()
    # the follower, its ghost target inside the obstacle, held by the obstacle's barrier
    assert 1 in st["outside"] and st["L"] > 0.0
    assert "F·γ/FO A1" in [k for k, _ in st["held_by"]]
    speeds = np.abs(run.X[:, :, 5:]).max(axis=(1, 2))
    k = int(np.searchsorted(run.t, st["since_s"]))
    assert speeds[k] < 1e-3 <= speeds[k - 1]  # the rest began at the sample the stall names
    assert run.t[-1] >= st["since_s"] + WINDOW


def test_a_swarm_that_moves_again_is_no_longer_stalled(run: SwarmRun) -> None:
    p = run.params
    det = StallDetector(p)
    for t, X in zip(run.t, run.X, strict=True):
        det.update(float(t), X, terms(X, p))
    assert det.stall is not None
    moving = run.X[-1].copy()
    moving[0, 5] = 0.1  # the leader given a push
    assert det.update(float(run.t[-1]) + 0.1, moving, terms(moving, p)) is None and det.stall is None


def test_live_members_detect_the_stall_lab_sim_does(run: SwarmRun) -> None:
    """The agents' detector over their steps, from lab sim's state 2 s before the rest began:
    every member finds the stall, at lab sim's rest instant."""
    st = run.metrics()["stall"]
    k0 = int(np.searchsorted(run.t, st["since_s"] - 2.0))
    members = [SwarmMember(SC, r.id) for r in SC.robots]
    for m in members:
        m.X, m.k = run.X[k0].copy(), round(run.t[k0] / SC.dt)
        m.stalls = StallDetector(m.p)
    found = {}
    for _ in range(round((2.0 + WINDOW + 1.0) / SC.dt)):
        for m in members:
            for other in members:
                if other is not m:
                    t, x, _u, _L = other.message()
                    m.receive(other.robot, t, list(x))
        for m in members:
            m.advance()
            if m.new_stall is not None:
                found[m.robot] = m.new_stall
    assert set(found) == {r.id for r in SC.robots}
    for s in found.values():
        assert abs(s.since - st["since_s"]) < 0.1 + 1e-9  # lab sim samples every 0.1 s, agents every step
        assert s.outside == tuple(st["outside"])


def _row(instance: str, swarm: str) -> ServiceRow:
    return ServiceRow("manipulator", instance, ServiceStats(service="manipulator", instance=instance, pid=1, rss_mb=1.0,
                                                            cpu_percent=0.0, uptime_s=1.0, info={"swarm": swarm}))


def test_lab_status_shows_the_swarm_state() -> None:
    assert swarm_line(FleetStatus()) is None
    assert swarm_line(FleetStatus(services=[_row("0", "moving"), _row("1", "moving")])) == "swarm: moving (2 members)"
    line = swarm_line(FleetStatus(services=[_row("0", "moving"), _row("1", "stalled since t = 25.1 s, L = 3.9")]))
    assert line is not None and "STALLED" in line and "25.1 s" in line
