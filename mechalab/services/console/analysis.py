"""A recorded run, read back from the database as arrays: for reports, exports, replays, summaries.

Evaluation uses ground truth (the plant) against the reference the robots reported; what the
robots believed (their estimate) is kept beside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from sqlalchemy import Engine, func, select

from mechalab.protocol.errors import ConfigError
from mechalab.services.console import db

__all__ = ["RobotSeries", "Run", "latest_run", "load_run"]


@dataclass
class RobotSeries:
    robot: int
    t: np.ndarray  # telemetry stamps [s]
    estimate: np.ndarray  # (T, 3) what the robot believed
    reference: np.ndarray  # (T, 3)
    u: np.ndarray  # (T, 2) commanded v, ω
    state: list[str]
    mode: list[str]
    link: np.ndarray  # (T, 6) tx, rx, rejected, crc_errors, seq_gaps, lost
    truth_t: np.ndarray  # ground truth [s]
    truth: np.ndarray  # (T', 3)
    truth_vel: np.ndarray  # (T', 2)
    link_kind: str = "-"
    controller: str = "vfo"  # the last one it reported

    def truth_at(self, t: np.ndarray) -> np.ndarray:
        """Ground truth interpolated at times ``t`` (heading unwrapped for the interpolation)."""
        if self.truth_t.size == 0:
            return np.full((len(t), 3), np.nan)
        th = np.unwrap(self.truth[:, 2])
        out = np.column_stack([np.interp(t, self.truth_t, self.truth[:, 0]),
                               np.interp(t, self.truth_t, self.truth[:, 1]), np.interp(t, self.truth_t, th)])
        out[:, 2] = np.angle(np.exp(1j * out[:, 2]))
        return out

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and heading errors of the truth against the reference, at telemetry times."""
        tr = self.truth_at(self.t)
        e_pos = np.linalg.norm(tr[:, :2] - self.reference[:, :2], axis=1)
        e_head = np.angle(np.exp(1j * (self.reference[:, 2] - tr[:, 2])))
        return e_pos, e_head


@dataclass
class Run:
    run: str
    fleet: str
    scenario: dict[str, Any] | None
    robots: dict[int, RobotSeries] = field(default_factory=dict)
    frames: int = 0
    frame_span: float = 0.0  # [s] first to last capture
    counts: dict[str, int] = field(default_factory=dict)
    gaps: list[tuple[float, float, str]] = field(default_factory=list)

    @property
    def obstacles(self) -> np.ndarray:
        obs = (self.scenario or {}).get("obstacles") or []
        return np.array([[*o["center"], o["radius"]] for o in obs]).reshape(-1, 3)

    @property
    def arena(self) -> list[float]:
        return list((self.scenario or {}).get("arena") or [-2.0, -1.6, 2.0, 1.6])

    @property
    def pose_rate(self) -> float:
        return (self.frames - 1) / self.frame_span if self.frame_span > 0 else 0.0

    def min_distances(self) -> tuple[float | None, float | None]:
        """Least distance between robot centres, least clearance robot edge to obstacle edge."""
        series = [s for s in self.robots.values() if s.truth_t.size]
        if not series:
            return None, None
        t = np.unique(np.concatenate([s.truth_t for s in series]))
        pos = np.stack([s.truth_at(t)[:, :2] for s in series], axis=1)  # (T, N, 2)
        dmin = None
        if len(series) > 1:
            d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=3)
            iu = np.triu_indices(len(series), 1)
            dmin = float(np.nanmin(d[:, iu[0], iu[1]]))
        cmin = None
        obs = self.obstacles
        if len(obs):
            dob = np.linalg.norm(pos[:, :, None, :] - obs[None, None, :, :2], axis=3) - obs[None, None, :, 2] - 0.085
            cmin = float(np.nanmin(dob))
        return dmin, cmin


def latest_run(engine: Engine) -> str:
    with engine.connect() as conn:
        row = conn.execute(select(db.runs.c.run).order_by(db.runs.c.started.desc())).first()
    if row is None:
        raise ConfigError(f"no runs recorded in {engine.url}")
    return str(row[0])


def load_run(engine: Engine, run: str | None = None) -> Run:
    """Everything a report needs of one run (the latest when ``run`` is None)."""
    run = run or latest_run(engine)
    t, tr = db.telemetry, db.truth
    with engine.connect() as conn:
        head = conn.execute(select(db.runs).where(db.runs.c.run == run)).first()
        if head is None:
            known = [r[0] for r in conn.execute(select(db.runs.c.run).order_by(db.runs.c.started))]
            raise ConfigError(f"run {run!r} is not in {engine.url}; recorded runs: {', '.join(known) or 'none'}")
        scenario = yaml.safe_load(head.scenario) if head.scenario else None
        out = Run(run, head.fleet, scenario if isinstance(scenario, dict) else None)
        tel_rows = conn.execute(select(t).where(t.c.run == run).order_by(t.c.robot, t.c.stamp)).all()
        # labelled: Row.t is Row's own attribute
        truth_rows = conn.execute(select(tr.c.robot, tr.c.t.label("t_truth"), tr.c.x, tr.c.y, tr.c.theta, tr.c.v,
                                         tr.c.omega).where(tr.c.run == run).order_by(tr.c.robot, tr.c.t)).all()
        fr = conn.execute(select(func.count(), func.min(db.pose_frames.c.capture_time),
                                 func.max(db.pose_frames.c.capture_time)).where(db.pose_frames.c.run == run)).first()
        out.frames = int(fr[0] or 0)
        out.frame_span = float((fr[2] or 0) - (fr[1] or 0))
        for name, table in db.TABLES.items():
            if name != "runs":
                out.counts[name] = int(conn.execute(select(func.count()).select_from(table)
                                                    .where(table.c.run == run)).scalar() or 0)
        out.gaps = [(g.start, g.end, g.reason) for g in conn.execute(select(db.gaps).where(db.gaps.c.run == run))]
    truths: dict[int, list[Any]] = {}
    for r in truth_rows:
        truths.setdefault(r.robot, []).append(r)
    tels: dict[int, list[Any]] = {}
    for r in tel_rows:
        tels.setdefault(r.robot, []).append(r)
    for rid in sorted(set(tels) | set(truths)):
        rows = tels.get(rid, [])
        trs = truths.get(rid, [])
        out.robots[rid] = RobotSeries(
            rid, np.array([r.stamp for r in rows]), np.array([[r.x, r.y, r.theta] for r in rows]).reshape(-1, 3),
            np.array([[r.x_ref, r.y_ref, r.theta_ref] for r in rows]).reshape(-1, 3),
            np.array([[r.u_v, r.u_w] for r in rows]).reshape(-1, 2), [r.state for r in rows], [r.mode for r in rows],
            np.array([[r.link_tx, r.link_rx, r.link_rejected, r.link_crc_errors, r.link_seq_gaps, r.link_lost]
                      for r in rows]).reshape(-1, 6),
            np.array([r.t_truth for r in trs]), np.array([[r.x, r.y, r.theta] for r in trs]).reshape(-1, 3),
            np.array([[r.v, r.omega] for r in trs]).reshape(-1, 2), rows[-1].link_kind if rows else "-",
            rows[-1].controller if rows else "vfo")
    return out
