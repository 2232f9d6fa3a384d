"""The original console's "Write To File" text files: after the run from the database
(``lab export --csv DIR``) or while it runs (``lab write-to-file DIR``: the recorder appends every
batch it writes to the database to the files too).

``robot_<id>.csv`` — t, x, y, θ (estimate), x_ref, y_ref, θ_ref, e_pos, e_head, u_v, u_ω, state,
mode (the robot's telemetry); ``truth_<id>.csv`` — t, x, y, θ, v, ω; ``poses.csv`` — every pose
the camera broadcast; ``commands.csv`` and ``acks.csv``; ``gaps.csv`` if the recorder had any.
Both paths write the same columns from the same rows (the database's), by :data:`TEXT_FILES`.
"""

from __future__ import annotations

import csv
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from sqlalchemy import Engine, select

from mechalab.services.console import db

__all__ = ["TEXT_FILES", "TextWriter", "export_csv"]


@dataclass(frozen=True)
class TextFile:
    table: str  # the database table its rows come from
    name: Callable[[dict[str, Any]], str]  # the file a row goes to
    header: tuple[str, ...]
    columns: tuple[str, ...]  # the row's keys, in the header's order
    order: tuple[str, ...]  # the database columns a post-hoc export sorts by


def _cell(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, dict | list) else v


TEXT_FILES = (
    TextFile("telemetry", lambda r: f"robot_{r['robot']}.csv",
             ("t", "x", "y", "theta", "x_ref", "y_ref", "theta_ref", "e_pos", "e_head", "u_v", "u_w", "state", "mode"),
             ("stamp", "x", "y", "theta", "x_ref", "y_ref", "theta_ref", "e_pos", "e_head", "u_v", "u_w", "state",
              "mode"), ("robot", "stamp")),
    TextFile("truth", lambda r: f"truth_{r['robot']}.csv", ("t", "x", "y", "theta", "v", "omega"),
             ("t", "x", "y", "theta", "v", "omega"), ("robot", "t")),
    TextFile("poses", lambda r: "poses.csv", ("frame", "capture_time", "robot", "x", "y", "theta"),
             ("frame", "capture_time", "robot", "x", "y", "theta"), ("frame", "robot")),
    TextFile("commands", lambda r: "commands.csv", ("stamp", "sender", "cmd_id", "action", "targets", "body"),
             ("stamp", "sender", "cmd_id", "action", "targets", "body"), ("stamp",)),
    TextFile("acks", lambda r: "acks.csv", ("stamp", "cmd_id", "robot", "ok", "state", "reason"),
             ("stamp", "cmd_id", "robot", "ok", "state", "reason"), ("stamp",)),
    TextFile("gaps", lambda r: "gaps.csv", ("start", "end", "reason"), ("start", "end", "reason"), ("start",)),
)


def export_csv(engine: Engine, run: str, out: Path) -> list[Path]:
    """Every text file of ``run``, from the database."""
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, list[list[Any]]] = {}
    with engine.connect() as conn:
        for spec in TEXT_FILES:
            t = db.TABLES[spec.table]
            rows = conn.execute(select(t).where(t.c.run == run).order_by(*(t.c[c] for c in spec.order))).mappings()
            for r in rows:
                files.setdefault(spec.name(r), [list(spec.header)]).append([_cell(r[c]) for c in spec.columns])
    written = []
    for name, rows in files.items():
        with (out / name).open("w", newline="") as f:
            csv.writer(f).writerows(rows)
        written.append(out / name)
    return written


class TextWriter:
    """The live "Write To File": rows appended to the text files as the recorder writes them."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        directory.mkdir(parents=True, exist_ok=True)  # OSError: the caller refuses the command
        self._files: dict[str, tuple[TextIO, Any]] = {}
        self.rows = 0
        self._lock = threading.Lock()

    def write(self, batches: dict[str, list[dict[str, Any]]]) -> None:
        with self._lock:
            for spec in TEXT_FILES:
                for r in batches.get(spec.table, ()):
                    name = spec.name(r)
                    if name not in self._files:
                        path = self.directory / name
                        new = not path.exists() or path.stat().st_size == 0
                        f = path.open("a", newline="")
                        w = csv.writer(f)
                        if new:
                            w.writerow(spec.header)
                        self._files[name] = (f, w)
                    self._files[name][1].writerow([_cell(r.get(c)) for c in spec.columns])
                    self.rows += 1
            for f, _ in self._files.values():
                f.flush()

    def close(self) -> None:
        with self._lock:
            for f, _ in self._files.values():
                f.close()
            self._files.clear()
