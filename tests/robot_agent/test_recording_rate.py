"""A robots process's saved Rerun recording stays under issue 16's 200 kB/s however many robots it
hosts: the host's own logging (:meth:`RobotHost._log_rerun`, 10 Hz) saved as a live run saves it
(its rows batched into one chunk per entity every :func:`rerun_flush_s`), over simulated seconds."""

from __future__ import annotations

from pathlib import Path

import pytest

from mechalab.protocol.recording import SAVE_FLUSH_S, RecordingSettings, start_recording
from mechalab.protocol.rerun_log import blueprint as rerun_blueprint
from mechalab.services.robot_agent.node import CONTROL_HZ, TELEMETRY_EVERY, RobotHost, rerun_flush_s

BUDGET_B_PER_S = 200_000  # issue 16: every .rrd of a run


def test_up_to_sixteen_robots_flush_every_second_and_more_proportionally_less_often() -> None:
    assert [rerun_flush_s(n) for n in (1, 4, 16)] == [SAVE_FLUSH_S] * 3
    assert [rerun_flush_s(n) / SAVE_FLUSH_S for n in (17, 32, 33, 64)] == [2, 2, 3, 4]


@pytest.mark.parametrize("n", [4, 16, 32, 64])
def test_a_robots_recording_stays_within_the_budget(tmp_path: Path, n: int) -> None:
    seconds, flush_ticks = 8, round(rerun_flush_s(n) * CONTROL_HZ)
    host = RobotHost(list(range(1, n + 1)))
    settings = RecordingSettings("save", "rate", tmp_path)
    # flushed by hand below, on simulated time: the batcher's own tick is on the wall clock, and a
    # slow run (at idle priority beside the live tests) crossed it within a simulated tick (211 kB/s)
    host.rec = start_recording("robots", settings, blueprint=rerun_blueprint, save_flush_s=3600.0)
    for k in range(round(seconds * CONTROL_HZ)):
        if k % TELEMETRY_EVERY == 0:
            host._log_rerun(k / CONTROL_HZ)
        if (k + 1) % flush_ticks == 0:
            assert host.rec is not None  # the logging never failed (it drops the recording if it does)
            host.rec.flush()  # the rows of a flush tick become their chunks, as the batcher does live
    assert host.rec is not None
    host.rec.disconnect()
    rate = settings.path_for("robots").stat().st_size / seconds
    print(f"{n} robots: {rate / 1e3:.1f} kB/s")
    assert rate < BUDGET_B_PER_S, rate
