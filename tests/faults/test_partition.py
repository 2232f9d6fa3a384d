"""A network partition: robot 3's agent runs in its own network namespace, joined to the router's
by a veth pair; the link goes down for 2 s mid-formation.  The robot stops on its own (STALE: no
poses), the console sees it gone (liveliness lease), and when the link is back it rejoins by
itself — same process, same task."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol import keys
from mechalab.services.console.demo import Action, LiveContext
from mechalab.services.console.launcher import Fleet
from tests.conftest import free_port
from tests.faults.harness import chaos, report
from tests.helpers.netns import Island, provisioned

CUT_S = 2.0
pytestmark = [pytest.mark.live, pytest.mark.netns, pytest.mark.timeout(180)]


@pytest.fixture
def island() -> Iterator[Island]:
    with provisioned(Island.create) as isl:
        yield isl


def test_a_partitioned_robot_stops_is_seen_gone_and_rejoins(tmp_path: Path, island: Island) -> None:
    port = free_port()
    marks: dict[str, float] = {}

    def start_robot3(fleet: Fleet) -> None:
        fleet.spawn_extra("robot3", "robots", [*island.exec_prefix(), sys.executable, "-m",
                                               "mechalab.services.robot_agent", "--robots", "3"],
                          env={"LAB_ZENOH_CONNECT": f"tcp/{island.addr_root}:{port}",
                               "LAB_ZENOH_LISTEN": f"tcp/{island.addr_ns}:0"})
        want = keys.alive(fleet.opts.fleet, "robot_agent", "3")
        assert fleet.presence is not None and fleet.presence.wait_until(lambda a: want in a, 30.0)

    def cut(ctx: LiveContext) -> None:
        token = keys.alive(ctx.console.fleet, "robot_agent", "3")
        island.set_link(False)
        marks["cut"] = ctx.console.clock.now()
        t = time.monotonic()
        assert ctx.monitor.presence.wait_until(lambda a: token not in a, 5.0), "robot 3 still shown live"
        marks["seen_gone_s"] = time.monotonic() - t

    def restore(ctx: LiveContext) -> None:
        token = keys.alive(ctx.console.fleet, "robot_agent", "3")
        island.set_link(True)
        marks["restore"] = ctx.console.clock.now()
        t = time.monotonic()
        assert ctx.monitor.presence.wait_until(lambda a: token in a, 20.0), "robot 3 did not come back"
        marks["back_s"] = time.monotonic() - t

    run = chaos(tmp_path, None, duration=18.0, robots="1-2", port=port, port_listen=(f"tcp/{island.addr_root}:{port}",),
                after_start=start_robot3,
                actions=[Action(5.0, "cut robot 3's link", cut), Action(5.0 + CUT_S, "restore the link", restore)])
    assert run.result.task is not None and run.result.task.ok, run.output[-3000:]
    assert run.result.crashed == {}
    s3 = run.run.robots[3]
    # what robot 3 did while cut off, from its own ground truth once it could tell again: it stood still
    before = s3.truth[s3.truth_t < marks["cut"]][-1, :2]
    after_rows = s3.truth[s3.truth_t > marks["restore"]]
    assert len(after_rows), "no ground truth from robot 3 after the restore"
    moved = float(np.linalg.norm(after_rows[0, :2] - before))
    assert moved < 0.05, moved  # moving on it would have gone 0.29 m in 2 s; it stopped within ~0.2 s
    resumed = [t for t, r, old, new in run.transitions() if r == 3 and old == "STALE" and new == "RUN"
               and t > marks["cut"]]
    assert resumed, run.transitions()
    # the 1 s Zenoh lease: keep-alives go every lease/4, so the loss shows 0.75-1 s after the last one
    assert 0.6 < marks["seen_gone_s"] < 2.5, marks
    # The others.  Measured with Zenoh 1.10.2: when the router's lease on the cut-off session
    # expires, transmission from the Zenoh TX thread that served that link stalls until the link
    # heals (same with agents as peers, 4 TX threads, a 4 MB send buffer or a short
    # wait_before_close; a 4 s cut stalls 3 s).  Robots served by that thread see no poses and
    # hold still (STALE) — the safe answer — and go on within a frame or two of the heal.  What must
    # hold: nobody moves without poses, everybody runs again right after the heal, nobody collides.
    others_stale = {r: run.spells(r, "STALE", after=marks["cut"] - 0.1) for r in (1, 2)}
    for r in (1, 2):
        back = [t for t, rr, old, new in run.transitions() if rr == r and old == "STALE" and t > marks["cut"]]
        assert all(t < marks["restore"] + 0.5 for t in back), (r, back, marks)
        s_r = run.run.robots[r]
        e_r, _ = s_r.errors()
        assert e_r[s_r.t > marks["cut"]].max() < 0.05, (r, e_r[s_r.t > marks["cut"]].max())
    assert not run.summary["collision"], run.summary["min_robot_distance_m"]
    e_pos, _ = s3.errors()
    assert e_pos[s3.t > s3.t[-1] - 2.0].max() < 0.03  # back in its slot at the end
    report("partition_2s", {"seen_gone_after_s": marks["seen_gone_s"], "live_again_after_s": marks["back_s"],
                            "moved_while_cut_m": moved, "running_again_after_restore_s": resumed[0] - marks["restore"],
                            "final_error_mm": float(e_pos[-1]) * 1e3,
                            "others_stale_spells_s": others_stale})
