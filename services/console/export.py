"""``lab export --csv DIR``: the original console's "Write To File" text files, from the database.

``robot_<id>.csv`` — t, x, y, θ (estimate), x_ref, y_ref, θ_ref, e_pos, e_head, u_v, u_ω, state,
mode (the robot's telemetry); ``truth_<id>.csv`` — t, x, y, θ, v, ω; ``poses.csv`` — every pose
the camera broadcast; ``commands.csv`` and ``acks.csv``; ``gaps.csv`` if the recorder had any.
"""

from __future__ import annotations

import csv
from pathlib import Path

from sqlalchemy import Engine, select

from services.console import db

__all__ = ["export_csv"]


def _write(path: Path, header: list[str], rows: list) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def export_csv(engine: Engine, run: str, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    t = db.telemetry
    files = []
    with engine.connect() as conn:
        robots = sorted({r[0] for r in conn.execute(select(t.c.robot).where(t.c.run == run).distinct())})
        cols = [t.c.stamp, t.c.x, t.c.y, t.c.theta, t.c.x_ref, t.c.y_ref, t.c.theta_ref, t.c.e_pos, t.c.e_head,
                t.c.u_v, t.c.u_w, t.c.state, t.c.mode]
        for rid in robots:
            rows = conn.execute(select(*cols).where(t.c.run == run, t.c.robot == rid).order_by(t.c.stamp)).all()
            files.append(_write(out / f"robot_{rid}.csv", ["t", "x", "y", "theta", "x_ref", "y_ref", "theta_ref",
                                                             "e_pos", "e_head", "u_v", "u_w", "state", "mode"],
                                [tuple(r) for r in rows]))
        tr = db.truth
        for rid in sorted({r[0] for r in conn.execute(select(tr.c.robot).where(tr.c.run == run).distinct())}):
            rows = conn.execute(select(tr.c.t, tr.c.x, tr.c.y, tr.c.theta, tr.c.v, tr.c.omega)
                                .where(tr.c.run == run, tr.c.robot == rid).order_by(tr.c.t)).all()
            files.append(_write(out / f"truth_{rid}.csv", ["t", "x", "y", "theta", "v", "omega"],
                                [tuple(r) for r in rows]))
        p = db.poses
        rows = conn.execute(select(p.c.frame, p.c.capture_time, p.c.robot, p.c.x, p.c.y, p.c.theta)
                            .where(p.c.run == run).order_by(p.c.frame, p.c.robot)).all()
        files.append(_write(out / "poses.csv", ["frame", "capture_time", "robot", "x", "y", "theta"],
                            [tuple(r) for r in rows]))
        c = db.commands
        rows = conn.execute(select(c.c.stamp, c.c.sender, c.c.cmd_id, c.c.action, c.c.targets, c.c.body)
                            .where(c.c.run == run).order_by(c.c.stamp)).all()
        files.append(_write(out / "commands.csv", ["stamp", "sender", "cmd_id", "action", "targets", "body"],
                            [tuple(r) for r in rows]))
        a = db.acks
        rows = conn.execute(select(a.c.stamp, a.c.cmd_id, a.c.robot, a.c.ok, a.c.state, a.c.reason)
                            .where(a.c.run == run).order_by(a.c.stamp)).all()
        files.append(_write(out / "acks.csv", ["stamp", "cmd_id", "robot", "ok", "state", "reason"],
                            [tuple(r) for r in rows]))
        g = db.gaps
        rows = conn.execute(select(g.c.start, g.c.end, g.c.reason).where(g.c.run == run)).all()
        if rows:
            files.append(_write(out / "gaps.csv", ["start", "end", "reason"], [tuple(r) for r in rows]))
    return files
