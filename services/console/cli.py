"""``lab``: the operator console of mechalab.

Each command is a thin wrapper over a plain function of this package, so tests call the function
directly or run the command through typer's ``CliRunner``.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from protocol.bus import BusSettings
from protocol.errors import ConfigError
from services.console.launcher import Fleet, LaunchError, LaunchOptions
from services.console.status import ServiceRow, collect_status

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
console = Console()
err_console = Console(stderr=True)


def fail(msg: str, code: int = 2) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {msg}", highlight=False)
    return typer.Exit(code)


# --- lab up -----------------------------------------------------------------------------------
def run_fleet(opts: LaunchOptions, duration: float | None, out=console.print) -> int:  # noqa: ANN001
    """Start the fleet, watch it, stop it; 0 if nothing crashed."""
    fleet = Fleet(opts, out=lambda s: out(s, highlight=False, markup=False, soft_wrap=True))
    stop = threading.Event()
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def _stop(_sig: int, _frm: object) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        for s in previous:
            signal.signal(s, _stop)
    try:
        fleet.start()
        fleet.run(duration, stop)
    except LaunchError as exc:
        out(f"[lab] {exc}", highlight=False, markup=False)
        return 1
    finally:
        codes = fleet.stop()
        if threading.current_thread() is threading.main_thread():
            for s, h in previous.items():
                signal.signal(s, h)
        out(f"[lab] stopped: {', '.join(f'{n}={c}' for n, c in codes.items())}", highlight=False, markup=False)
    return 1 if fleet.crashed else 0


@app.command()
def up(
    robots: Annotated[str, typer.Option(help="number of robots, or ids like 1-4,7")] = "4",
    for_: Annotated[float | None, typer.Option("--for", help="run for SECONDS, then stop (default: Ctrl-C)")] = None,
    scenario: Annotated[Path | None, typer.Option(help="scenario YAML given to every service")] = None,
    port: Annotated[int, typer.Option(help="router TCP port on 127.0.0.1 (0: pick a free one)")] = 7447,
    fleet: Annotated[str, typer.Option(help="fleet name (key prefix)")] = "lab",
    only: Annotated[list[str] | None, typer.Option(help="run only these services (router always runs)")] = None,
    without: Annotated[list[str] | None, typer.Option(help="do not run these services")] = None,
    time_scale: Annotated[float, typer.Option(help="lab time / wall time")] = 1.0,
    rerun: Annotated[str, typer.Option(help="save | connect | spawn | off")] = "save",
    quiet: Annotated[bool, typer.Option(help="do not echo service logs (kept in recordings/<run>/logs)")] = False,
) -> None:
    """Start the router and every service of compose.yaml as local processes."""
    if scenario is not None and not scenario.is_file():
        raise fail(f"--scenario {scenario}: no such file")
    n: int | str = int(robots) if robots.isdigit() else robots
    opts = LaunchOptions(robots=n, scenario=scenario, port=port, fleet=fleet, only=tuple(only or ()),
                         without=tuple(without or ()), time_scale=time_scale, rerun=rerun, echo_logs=not quiet)
    try:
        opts.robot_spec()
        code = run_fleet(opts, for_)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    raise typer.Exit(code)


# --- lab status -------------------------------------------------------------------------------
def status_table(rows: list[ServiceRow]) -> Table:
    table = Table(title="mechalab services", show_lines=False)
    for col in ("service", "instance", "pid", "RSS MB", "CPU %", "up s"):
        table.add_column(col, justify="left" if col in ("service", "instance") else "right")
    table.add_column("loops: achieved/nominal Hz (missed)")
    for r in rows:
        s = r.stats
        if s is None:
            table.add_row(r.service, r.instance, "-", "-", "-", "-", "[yellow]no heartbeat[/]")
            continue
        loops = ", ".join(f"{lp.name} {lp.achieved_hz:.1f}/{lp.nominal_hz:.0f} ({lp.missed})" for lp in s.loops)
        table.add_row(r.service, r.instance, str(s.pid), f"{s.rss_mb:.0f}", f"{s.cpu_percent:.0f}",
                      f"{s.uptime_s:.0f}", loops or "-")
    return table


def _client_settings(router: str | None, fleet: str | None) -> BusSettings:
    from dataclasses import replace

    s = BusSettings.from_env()
    s = replace(s, mode="client")
    if router:
        s = replace(s, connect=(router,))
    if fleet:
        s = replace(s, fleet=fleet)
    return s


@app.command()
def status(
    router: Annotated[str | None, typer.Option(help="router endpoint (default: $LAB_ZENOH_CONNECT)")] = None,
    fleet: Annotated[str | None, typer.Option(help="fleet name")] = None,
    watch: Annotated[bool, typer.Option(help="refresh until Ctrl-C")] = False,
) -> None:
    """Live services with their rates, memory and CPU (from liveliness and heartbeats)."""
    try:
        settings = _client_settings(router, fleet)
        if not watch:
            rows = collect_status(settings)
            if not rows:
                raise fail(f"no live services on fleet {settings.fleet!r} via {', '.join(settings.connect)}", 1)
            console.print(status_table(rows))
            return
        from rich.live import Live

        with Live(status_table([]), console=console, refresh_per_second=1) as live:
            while True:
                live.update(status_table(collect_status(settings, window=1.2)))
    except ConfigError as exc:
        raise fail(str(exc)) from None
    except KeyboardInterrupt:
        return


# --- lab sim ----------------------------------------------------------------------------------
def sim_tables(metrics: dict) -> list[Table]:
    robots = Table(title=f"scenario {metrics['scenario']} (seed {metrics['seed']}, camera {metrics.get('camera')})")
    for col in ("robot", "RMS pos. error [mm]", "final pos. error [mm]", "final heading error [deg]",
                "converged at [s]", "max error [mm]"):
        robots.add_column(col, justify="right")
    for rid, m in metrics["robots"].items():
        head = m["final_heading_error_rad"]
        conv = m["converge_time_s"]
        robots.add_row(rid, f"{m['rms_position_error_m'] * 1e3:.1f}", f"{m['final_position_error_m'] * 1e3:.1f}",
                       "-" if head is None else f"{head * 57.29578:.2f}", "no" if conv is None else f"{conv:.1f}",
                       f"{m['max_position_error_m'] * 1e3:.0f}")
    fleet = Table(show_header=False, title="fleet")
    d, c = metrics["min_robot_distance_m"], metrics["min_obstacle_clearance_m"]
    fleet.add_row("min distance between robots (centres)", "-" if d is None else f"{d:.3f} m")
    fleet.add_row("min clearance to obstacles (edges)", "-" if c is None else f"{c:.3f} m")
    fleet.add_row("collisions", str(metrics["collisions"]))
    rtf = metrics["real_time_factor"]
    fleet.add_row("wall time / real-time factor", f"{metrics['wall_time_s']:.2f} s / {rtf:.1f}x")
    return [robots, fleet]


@app.command()
def sim(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML")],
    seed: Annotated[int | None, typer.Option(help="seed (default: the scenario's)")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the metrics JSON here")] = None,
    rrd: Annotated[Path | None, typer.Option(help="write a Rerun recording here")] = None,
    duration: Annotated[float | None, typer.Option(help="simulated seconds (default: the scenario's)")] = None,
    camera: Annotated[str | None, typer.Option(help="ideal | noisy | rendered (default: the scenario's)")] = None,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Run a scenario offline on a virtual clock: same plant, firmware and controllers as live."""
    from rich.progress import Progress

    from protocol.errors import ScenarioError
    from protocol.scenario import load_scenario
    from services.console.sim import run_scenario, write_json, write_rrd

    if camera is not None and camera not in ("ideal", "noisy", "rendered"):
        raise fail(f"--camera {camera!r}: must be ideal, noisy or rendered")
    if duration is not None and not 0 < duration <= 3600:
        raise fail(f"--duration {duration}: must be in (0, 3600] s")
    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise fail(str(exc)) from None
    total = duration or sc.duration
    with Progress(console=err_console, disable=quiet, transient=True) as prog:
        task = prog.add_task(f"simulating {sc.name}", total=total)
        result = run_scenario(sc, seed, duration, camera, progress=lambda t: prog.update(task, completed=t))
    for table in sim_tables(result.metrics):
        console.print(table)
    if json_out:
        write_json(result, json_out)
        console.print(f"metrics: {json_out}")
    if rrd:
        write_rrd(result, sc, rrd)
        console.print(f"recording: {rrd}  (open with: rerun {rrd})")


# --- lab demo ---------------------------------------------------------------------------------
@app.command()
def demo(
    for_: Annotated[float, typer.Option("--for", help="seconds to run")] = 15.0,
    robots: Annotated[int, typer.Option(help="number of robots")] = 4,
    port: Annotated[int, typer.Option(help="router port (0: free)")] = 0,
) -> None:
    """The main job: bring up the fleet, show its status, stop it."""
    opts = LaunchOptions(robots=robots, port=port, echo_logs=False)
    fleet = Fleet(opts, out=lambda s: console.print(s, highlight=False, markup=False, soft_wrap=True))
    stop = threading.Event()
    try:
        fleet.start()
        settings = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",), fleet=opts.fleet)
        console.print(status_table(collect_status(settings)))
        fleet.run(for_, stop)
        console.print(status_table(collect_status(settings)))
    except (LaunchError, ConfigError) as exc:
        raise fail(str(exc), 1) from None
    except KeyboardInterrupt:
        pass
    finally:
        fleet.stop()
    raise typer.Exit(1 if fleet.crashed else 0)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
