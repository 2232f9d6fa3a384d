"""What ``lab sweep`` and ``lab sweep-report`` do, behind their thin typer commands: every input
checked first (a :class:`ConfigError` is exit 2 with nothing started), then the runs with a
progress bar (done, failed, ETA), the results table, and the figures when asked."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console as RichConsole
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from mechalab.protocol.errors import ConfigError
from mechalab.services.console.sweep.engine import check_scheduler, run_sweep
from mechalab.services.console.sweep.report import write_report
from mechalab.services.console.sweep.spec import Mode, SweepSpec
from mechalab.services.console.sweep.store import read_results
from mechalab.services.console.views import show, sweep_table

__all__ = ["report_command", "run_command"]

MAX_WORKERS = 256


def run_command(scenario: Path, grid: list[str], seeds: str, mode: Mode, workers: int | None, scheduler: str | None,
                out: Path | None, db_url: str | None, duration: float | None, timeout: float, report: bool,
                retry_failed: bool, quiet: bool, console: RichConsole) -> None:
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers and --scheduler: one or the other (a cluster's workers are its own)")
    if workers is not None and not 1 <= workers <= MAX_WORKERS:
        raise ConfigError(f"--workers {workers}: must be in [1, {MAX_WORKERS}]")
    spec = SweepSpec.build(scenario, grid, seeds, mode, duration, timeout)
    runs = spec.runs()  # every combination's scenario checked before anything runs
    if scheduler is not None:
        check_scheduler(scheduler)
    if mode == "live" and workers is None and scheduler is None:
        workers = 1  # a live run is a whole fleet: one at a time on this machine
    out = out or Path("sweeps") / str(spec.data.get("name", scenario.stem))
    console.print(f"sweep {spec.id()}: {len(runs)} runs ({len(spec.combinations())} combinations x "
                  f"{len(spec.seeds)} seeds, {mode}) -> {out}/", highlight=False)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console, disable=quiet, transient=False) as prog:
        task = prog.add_task("runs", total=len(runs))

        def progress(done: int, failed: int, total: int, skipped: int) -> None:
            prog.update(task, completed=skipped + done, total=total,
                        description=f"runs: {done} done, {failed} failed, {skipped} already in the database")

        outcome = run_sweep(spec, out, db_url, workers, scheduler, retry_failed, progress, runs)
    show(console, sweep_table(outcome.rows, [a.key for a in spec.axes]))
    per_run = outcome.wall_s / outcome.ran if outcome.ran else 0.0
    console.print(f"{outcome.ran} runs now ({outcome.failed} failed or timed out), {outcome.skipped} from before; "
                  f"{outcome.wall_s:.1f} s on {outcome.workers or '-'} workers"
                  + (f" ({per_run:.2f} s a run)" if outcome.ran else ""), highlight=False)
    console.print(f"results: {outcome.results}", highlight=False)
    if report:
        files = write_report(read_results([outcome.results]), out / "report")
        console.print(f"figures: {out / 'report'}/ ({', '.join(f.name for f in files)})", highlight=False)


def report_command(results: list[Path], out: Path | None, console: RichConsole) -> None:
    for p in results:
        if not p.is_file():
            raise ConfigError(f"{p}: no such results file")
    try:
        rows = read_results(results)
    except Exception as exc:  # pyarrow's own errors for a file that is not Parquet
        raise ConfigError(f"{', '.join(map(str, results))}: not a results file ({exc})") from None
    if not rows:
        raise ConfigError("the results hold no rows")
    out = out or results[0].parent / "report"
    files = write_report(rows, out)
    console.print(f"figures: {out}/ ({', '.join(f.name for f in files)})", highlight=False)
