"""``lab replay RUN``: a recorded run from the database back into a Rerun recording (.rrd)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mechalab.protocol.recording import APPLICATION_ID
from mechalab.protocol.rerun_log import blueprint, log_scene, send_fleet_trace
from mechalab.services.console.analysis import Run

__all__ = ["write_replay"]


def write_replay(run: Run, out: Path) -> Path:
    import rerun as rr

    robots = [s for s in run.robots.values() if s.t.size]
    if not robots:
        raise ValueError(f"run {run.run} has no telemetry to replay")
    t = np.unique(np.concatenate([s.t for s in robots]))
    t = t[(t >= max(s.t[0] for s in robots)) & (t <= min(s.t[-1] for s in robots))]
    if t.size < 2:
        t = robots[0].t

    def at(series: np.ndarray, times: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(t, times, series[:, k]) for k in range(series.shape[1])])

    truth = np.stack([s.truth_at(t) for s in robots], axis=1)
    ref = np.stack([at(s.reference, s.t) for s in robots], axis=1)
    est = np.stack([at(s.estimate, s.t) for s in robots], axis=1)
    vel = np.stack([at(s.truth_vel, s.truth_t) if s.truth_t.size else np.zeros((len(t), 2)) for s in robots], axis=1)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"replay-{run.run}")
    rec.save(out, default_blueprint=blueprint(camera=False))
    ids = [s.robot for s in robots]
    log_scene(rec, run.arena, run.obstacles, ids)
    send_fleet_trace(rec, ids, t, truth, ref, vel, est)
    rec.flush()
    rec.disconnect()
    return out
