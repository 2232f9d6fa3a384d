"""The sweep on Dask distributed: a ``LocalCluster`` on this machine (one single-threaded worker
process per core by default), or the scheduler of a cluster started the usual way (``dask
scheduler`` / ``dask worker``, or compose's ``sweep`` profile).

Each run is one task (:func:`runner.run_one`, keyed by the run's key), its row written to the
database as it comes back; a task whose worker died is a ``failed`` row. Only loopback: the local
cluster's scheduler and workers listen on 127.0.0.1, each HTTP endpoint on a free port (no fixed
port: two sweeps at once do not collide).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mechalab.protocol.errors import ConfigError
from mechalab.services.console.sweep.runner import failed_row, run_one
from mechalab.services.console.sweep.spec import Run, SweepSpec
from mechalab.services.console.sweep.store import Store, write_parquet

__all__ = ["SweepOutcome", "cluster", "run_sweep"]

CONNECT_TIMEOUT_S = 10.0  # [s] to reach a given scheduler before the sweep is refused


@dataclass
class SweepOutcome:
    sweep: str
    total: int
    skipped: int  # rows the database already had
    ran: int
    failed: int  # failed or timed out, of those run now
    results: Path
    rows: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    workers: int = 0


def check_scheduler(address: str) -> None:
    """The scheduler answers (exit 2 otherwise, before any run)."""
    import socket
    from urllib.parse import urlsplit

    from distributed import Client

    parts = urlsplit(address)
    if parts.scheme not in ("tcp", "tls") or not parts.hostname or parts.port is None:
        raise ConfigError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
    try:  # nothing listening is an answer at once (Dask's client would retry for its whole timeout)
        socket.create_connection((parts.hostname, parts.port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise ConfigError(f"--scheduler {address}: unreachable ({exc.strerror or exc})") from None
    try:
        with Client(address, timeout=CONNECT_TIMEOUT_S):
            pass
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {address}: unreachable ({type(exc).__name__}: {exc})") from None


@contextlib.contextmanager
def cluster(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: on ``scheduler``, else on a local cluster of ``workers`` processes (default:
    one per core), each one thread (a run is CPU-bound Python: one GIL each)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout=CONNECT_TIMEOUT_S) as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
                      dashboard_address="127.0.0.1:0", silence_logs=40, worker_dashboard_address="127.0.0.1:0") as lc, \
            Client(lc) as client:
        yield client


def run_sweep(spec: SweepSpec, out: Path, db_url: str | None = None, workers: int | None = None,
              scheduler: str | None = None, retry_failed: bool = False,
              progress: Callable[[int, int, int, int], None] | None = None,
              runs: list[Run] | None = None) -> SweepOutcome:
    """Every run of ``spec`` that the database has no row of, on Dask; then the results file
    (``out/results.parquet``, every run of the sweep). ``progress(done, failed, total, skipped)``
    after each run."""
    from distributed import as_completed

    t0 = time.monotonic()
    runs = spec.runs() if runs is None else runs
    store = Store(db_url or f"sqlite:///{(out / 'lab.db').resolve()}")
    try:
        store.register(spec)
        done = store.done([r.key for r in runs], retry_failed)
        pending = [r for r in runs if r.key not in done]
        ran = failed = 0
        n_workers = 0
        if progress is not None:
            progress(0, 0, len(runs), len(done))
        if pending:
            with cluster(workers, scheduler) as client:
                n_workers = len(client.scheduler_info().get("workers", {}))
                by_key = {r.key: r for r in pending}
                futures = [client.submit(run_one, r, key=f"mechalab-run-{r.key}", pure=False) for r in pending]
                for fut in as_completed(futures):
                    run = by_key[str(fut.key).removeprefix("mechalab-run-")]
                    try:
                        row = fut.result()
                    except Exception as exc:  # the worker died under it (killed, out of memory)
                        row = failed_row(run, "failed", f"worker lost: {type(exc).__name__}: {exc}"[:2000])
                    store.put(spec.id(), row)
                    ran += 1
                    failed += row["status"] != "ok"
                    if progress is not None:
                        progress(ran, failed, len(runs), len(done))
        rows = store.rows(runs)
        path = write_parquet(rows, [a.key for a in spec.axes], out / "results.parquet")
    finally:
        store.close()
    return SweepOutcome(spec.id(), len(runs), len(done), ran, failed, path, rows, time.monotonic() - t0, n_workers)
