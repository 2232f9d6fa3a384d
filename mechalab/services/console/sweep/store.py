"""Where a sweep's rows live: the run database's ``sweeps`` and ``sweep_runs`` tables (every row
written as its run ends, so an interrupted sweep keeps what it did), and one Parquet table of the
sweep's rows in grid order, written from the database.

The Parquet columns: ``run_key``, ``scenario``, ``mode``, ``seed``, one column per grid key (named
as given, ``faults.rules[0].loss``), ``status``, ``error``, then the figures (``runner.METRICS``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, insert, select, update

from mechalab.services.console import db
from mechalab.services.console.sweep.runner import METRICS
from mechalab.services.console.sweep.spec import Run, SweepSpec

__all__ = ["Store", "read_results", "write_parquet"]

_ARROW = {"int": "int64", "float": "float64", "bool": "bool_", "str": "string"}


class Store:
    """The sweep tables of one database (``connect``ed, schema made)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.engine: Engine = db.connect(url)

    def close(self) -> None:
        self.engine.dispose()

    def register(self, spec: SweepSpec) -> None:
        """The sweep's spec, once (a sweep run again keeps its first record)."""
        with self.engine.begin() as conn:
            if conn.execute(select(db.sweeps.c.sweep).where(db.sweeps.c.sweep == spec.id())).first() is None:
                conn.execute(insert(db.sweeps).values(sweep=spec.id(), created=time.time(), spec=spec.to_dict()))

    def done(self, keys: list[str], retry_failed: bool = False) -> set[str]:
        """Which of ``keys`` have a row (only the ``ok`` ones with ``retry_failed``)."""
        t = db.sweep_runs
        out: set[str] = set()
        with self.engine.connect() as conn:
            for k in range(0, len(keys), 500):
                q = select(t.c.run_key).where(t.c.run_key.in_(keys[k:k + 500]))
                if retry_failed:
                    q = q.where(t.c.status == "ok")
                out.update(r[0] for r in conn.execute(q))
        return out

    def put(self, sweep: str, row: dict[str, Any]) -> None:
        """One run's row (replacing a failed one run again)."""
        t = db.sweep_runs
        values = {"sweep": sweep, "scenario": row["scenario"], "mode": row["mode"], "seed": row["seed"],
                  "params": row["params"], "status": row["status"], "error": row["error"],
                  "figures": {k: _jsonable(row.get(k)) for k in METRICS}, "finished": time.time()}
        with self.engine.begin() as conn:
            if conn.execute(select(t.c.run_key).where(t.c.run_key == row["run_key"])).first() is None:
                conn.execute(insert(t).values(run_key=row["run_key"], **values))
            else:
                conn.execute(update(t).where(t.c.run_key == row["run_key"]).values(**values))

    def rows(self, runs: list[Run]) -> list[dict[str, Any]]:
        """The rows of ``runs``, in their order (those without one left out)."""
        t = db.sweep_runs
        got: dict[str, Any] = {}
        keys = [r.key for r in runs]
        with self.engine.connect() as conn:
            for k in range(0, len(keys), 500):
                for r in conn.execute(select(t).where(t.c.run_key.in_(keys[k:k + 500]))):
                    got[r.run_key] = r
        out = []
        for run in runs:
            r = got.get(run.key)
            if r is None:
                continue
            out.append({"run_key": r.run_key, "scenario": r.scenario, "mode": r.mode, "seed": r.seed,
                        "params": dict(run.params), "status": r.status, "error": r.error,
                        **{k: _from_json(r.figures.get(k), METRICS[k]) for k in METRICS}})
        return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and v != v:  # NaN: JSON has none
        return None
    return v


def _from_json(v: Any, kind: str) -> Any:
    if v is None:
        return float("nan") if kind == "float" else None
    return v


def write_parquet(rows: list[dict[str, Any]], axes: list[str], path: Path) -> Path:
    """The rows as one Parquet table (grid keys as columns, typed as their values)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols: dict[str, list[Any]] = {"run_key": [], "scenario": [], "mode": [], "seed": []}
    for a in axes:
        cols[a] = []
    cols["status"], cols["error"] = [], []
    for k in METRICS:
        cols[k] = []
    for r in rows:
        for c in cols:
            cols[c].append(r["params"].get(c) if c in axes else r.get(c))
    fields = [pa.field("run_key", pa.string()), pa.field("scenario", pa.string()), pa.field("mode", pa.string()),
              pa.field("seed", pa.int64())]
    for a in axes:
        vals = [v for v in cols[a] if v is not None]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)
        fields.append(pa.field(a, pa.float64() if numeric else pa.string()))
        if not numeric:
            cols[a] = [None if v is None else str(v) for v in cols[a]]
    fields += [pa.field("status", pa.string()), pa.field("error", pa.string())]
    fields += [pa.field(k, getattr(pa, _ARROW[kind])()) for k, kind in METRICS.items()]
    table = pa.table({f.name: pa.array(cols[f.name], type=f.type) for f in fields})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


def read_results(paths: list[Path]) -> list[dict[str, Any]]:
    """Rows of one or more results files (Parquet), as dicts; a file's grid keys in ``"axes"``."""
    import pyarrow.parquet as pq

    fixed = {"run_key", "scenario", "mode", "seed", "status", "error", *METRICS}
    out: list[dict[str, Any]] = []
    for p in paths:
        table = pq.read_table(p)
        axes = [c for c in table.column_names if c not in fixed]
        for r in table.to_pylist():
            r["axes"] = axes
            r["source"] = p.name
            out.append(r)
    return out
