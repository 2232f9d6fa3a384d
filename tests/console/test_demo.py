"""``lab demo`` end to end, reduced to a few seconds of formation tracking: the whole fleet through
the real localizer, the task acked, the recorder losing nothing, e-stop within 100 ms, and one Rerun
recording (one id, with its blueprint) across the services."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from services.console.cli import app
from services.console.fleet_figures import FIGURES

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]


def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    res = CliRunner(env={"COLUMNS": "160"}).invoke(app, ["demo", "--for", "6", "--recordings", str(tmp_path),
                                                         "--no-live"])
    out = res.output
    assert res.exit_code == 0, out[-3000:]
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames_lost"] == 0 and summary["frames_recorded"] > 100
    assert 24.0 < summary["pose_rate_hz"] < 26.0
    assert summary["estop_ms"] < 100.0
    assert set(summary["robots"]) == {"1", "2", "3", "4"}
    for rid, m in summary["robots"].items():
        assert m["link"]["kind"] == "rs232" and m["link"]["rx"] > 500, rid
        assert m["link"]["crc_errors"] == 0 and m["link"]["lost"] == 0, rid
    assert summary["min_robot_distance_m"] > 0.3  # the square formation's 0.7 m side, less transients
    for needle in ("tracking (ground truth against reference", "pose frames recorded / published", "e-stop",
                   f"rerun {run_dir}/", "lab.db"):
        assert needle in " ".join(out.split()), needle
    assert {p.name for p in (run_dir / "report").glob("*.png")} >= {f"{name}.png" for name in FIGURES}
    rrds = sorted(run_dir.glob("*.rrd"))
    assert [p.name for p in rrds] == ["heli.rrd", "localizer.rrd", "pkm.rrd", "robots-1-4.rrd"]
    seconds = summary["frames_published"] / 25.0  # of camera; every service ran at least that long
    for rrd in rrds:  # recordings a person can keep: ≤ 200 kB per second (camera frames as JPEG)
        assert rrd.stat().st_size <= 200e3 * seconds, (rrd.name, rrd.stat().st_size / seconds)
        reader = RrdReader(rrd)
        assert [r.recording_id for r in reader.recordings()] == [run_dir.name], rrd
        assert reader.blueprints(), f"{rrd.name} has no blueprint"
    cam = {str(c.entity_path) for c in RrdReader(run_dir / "localizer.rrd").stream()}
    assert {"/camera/image", "/camera/detections"} <= cam or any(p.startswith("/camera/") for p in cam), cam
