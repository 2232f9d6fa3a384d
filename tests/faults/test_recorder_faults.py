"""The recorder killed (-9) and restarted three times mid-run: SQLite's transactions keep the
database whole (integrity check; every frame row has exactly the pose rows it announces), each
time it was down is a row in ``gaps``, and the frames it missed are those inside the gaps — no
others."""

from __future__ import annotations

import signal
import sqlite3
import time
from pathlib import Path

import pytest

from mechalab.services.console import db
from mechalab.services.console.demo import Action, LiveContext
from mechalab.services.console.recorder import FLUSH_S, GAP_SETTLE_S
from tests.faults.harness import chaos, report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]

KILLS = (4.0, 6.13, 8.27)  # lab seconds after the task; odd phases against the 0.25 s flush
DOWN_S = 0.8


def _gap_rows(path: Path) -> int:
    con = sqlite3.connect(path)
    try:
        return int(con.execute("SELECT count(*) FROM gaps").fetchone()[0])
    except sqlite3.OperationalError:  # not created yet
        return 0
    finally:
        con.close()


def test_recorder_killed_and_restarted_keeps_a_consistent_database_and_records_its_gaps(tmp_path: Path) -> None:
    killed: list[float] = []

    def kill(ctx: LiveContext) -> None:
        # a restarted recorder writes the gap it was down for once GAP_SETTLE_S of recording has
        # passed: wait for that row before killing it again (restarting takes 1-4 s of a loaded
        # machine: it starts behind the fleet, at niceness 10; a kill before the row would leave
        # the outages to one gap). Bound: the settling time and a flush, with 5 s for the load
        db_file = ctx.fleet.run_dir / "lab.db"
        deadline = time.monotonic() + GAP_SETTLE_S + FLUSH_S + 5.0
        while killed and _gap_rows(db_file) < len(killed) and time.monotonic() < deadline:
            ctx.console.telemetry.wait_newer(ctx.console.telemetry.version, 0.25)  # wakes on the fleet's next sample
        assert _gap_rows(db_file) == len(killed), (f"restart {len(killed)}: no gap row", killed, live)
        killed.append(ctx.console.clock.now())
        ctx.fleet.kill("recorder", signal.SIGKILL)

    live: list[float] = []

    def restart(ctx: LiveContext) -> None:
        ctx.fleet.restart("recorder")  # returns once the new recorder's liveliness token is seen
        live.append(ctx.console.clock.now())

    actions = []
    for at in KILLS:
        actions += [Action(at, "kill -9 the recorder", kill), Action(at + DOWN_S, "restart the recorder", restart)]
    run = chaos(tmp_path, None, duration=14.0, actions=actions)
    assert run.result.task is not None and run.result.task.ok, run.output[-3000:]
    assert run.result.crashed == {}, run.result.crashed
    path = run.engine.url.database
    assert path is not None
    con = sqlite3.connect(path)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        torn = con.execute(
            "SELECT f.frame, f.found, (SELECT count(*) FROM poses p WHERE p.run = f.run AND p.frame = f.frame"
            " AND p.capture_time = f.capture_time) FROM pose_frames f WHERE f.run = ?"
            " AND f.found != (SELECT count(*) FROM poses p WHERE p.run = f.run AND p.frame = f.frame"
            " AND p.capture_time = f.capture_time)", (run.run.run,)).fetchall()
        assert torn == [], torn[:5]
        gaps = con.execute("SELECT start, \"end\", reason FROM gaps WHERE run = ? ORDER BY start",
                           (run.run.run,)).fetchall()
        rows = con.execute("SELECT frame, capture_time FROM pose_frames WHERE run = ? ORDER BY capture_time",
                           (run.run.run,)).fetchall()
        # per gap, the first row of any table stamped after its start, and the rows inside it — lab
        # time as the recorder stamps a row: a frame's capture time, else the message's stamp
        first_after, inside = [], []
        stamped = [(name, col.name) for name, col in db.STAMPS.items()]
        for start, end, _reason in gaps:
            firsts = [con.execute(f'SELECT min("{col}") FROM "{name}" WHERE run = ? AND "{col}" > ?',
                                  (run.run.run, start)).fetchone()[0] for name, col in stamped]
            first_after.append(min(t for t in firsts if t is not None))
            inside.append(sum(con.execute(f'SELECT count(*) FROM "{name}" WHERE run = ? AND "{col}" > ? '
                                          f'AND "{col}" < ?', (run.run.run, start, end)).fetchone()[0]
                              for name, col in stamped))
    finally:
        con.close()
    frames = [t for _, t in rows]
    assert len(gaps) == len(KILLS) == len(live), (gaps, killed, live)
    for (start, end, reason), t_kill, t_live, first, n_inside in zip(gaps, killed, live, first_after, inside,
                                                                      strict=True):
        # the gap covers the outage: it ends at the first row stored after it began — the new
        # recorder's first message, or earlier where it recovered rows captured while it was down
        # (the localizer's cache of recent frames, which its advanced subscriber queries; a
        # publisher's cache of telemetry): nothing is stored inside a gap, and it is no longer
        assert start <= t_kill + 0.3, (start, t_kill)
        assert end == first and n_inside == 0, (start, end, t_kill, first, n_inside, gaps, killed, live)
        # and ends with the new recorder's first message: a frame period (40 ms) after it went live,
        # plus the launcher's poll of the token (0.1 s) and 0.25 s of a loaded machine's scheduling
        assert end <= t_live + 0.04 + 0.1 + 0.25, (start, end, t_live)
        assert "not running" in reason
        assert not [t for t in frames if start < t < end], (start, end)
    # what it missed is what fell in the gaps, whatever the camera's rate: the frame numbers
    # skipped across each gap add up to the frames lost, and nowhere else is a number skipped
    in_gaps = 0
    for start, end, _ in gaps:
        before = max(f for f, t in rows if t <= start)
        after = min(f for f, t in rows if t >= end)
        in_gaps += after - before - 1
    lost = run.summary["frames_lost"]
    assert lost == in_gaps, (lost, in_gaps, gaps)
    report("recorder_kill_restart", {"kills": len(KILLS), "gaps_s": [round(e - s, 3) for s, e, _ in gaps],
                                     "frames_lost": lost, "frames_skipped_across_gaps": in_gaps,
                                     "frames_recorded": run.summary["frames_recorded"], "torn_rows": len(torn)})
