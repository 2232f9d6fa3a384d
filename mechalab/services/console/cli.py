"""``lab``: the operator console of mechalab.

Each command is a thin wrapper over a plain function of this package, so tests call the function
directly or run the command through typer's ``CliRunner``.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import typer
from rich.console import Console as RichConsole
from rich.console import Group
from rich.markup import escape

from mechalab.protocol import keys
from mechalab.protocol.bus import credentials
from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.gains import LIMITS, validate_limits
from mechalab.protocol.references import validate_reference_params
from mechalab.services.console.client import Lab, LabError, RigAck, check_task, heli_command, pkm_command, settings_for
from mechalab.services.console.commands import SendResult
from mechalab.services.console.launcher import Fleet, LaunchError, LaunchOptions
from mechalab.services.console.status import collect_status
from mechalab.services.console.views import (
    ack_table,
    compare_table,
    fit,
    params_tables,
    show,
    sim_tables,
    status_view,
    summary_tables,
    swarm_table,
)

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
console = RichConsole()
err_console = RichConsole(stderr=True)

# option choices: typer checks them (exit 2, naming the choices) and --help lists them
RerunMode = Literal["save", "connect", "spawn", "off"]
SimCamera = Literal["ideal", "noisy", "rendered"]  # lab sim's camera models
LiveCamera = Literal["rendered", "ideal"]  # the live localizer has no noisy model: it renders or passes the truth
Link = Literal["rs232", "cc2500"]
Law = Literal["gradient", "printed"]
ControllerName = Literal["vfo", "vfo_apf", "vfo_dyn", "do"]  # protocol.gains.CONTROLLER_GAINS
Shape = Literal["square", "line", "column", "wedge"]


def fail(msg: str, code: int = 2) -> typer.Exit:
    err_console.print(f"[bold red]error:[/] {escape(msg)}", highlight=False)
    return typer.Exit(code)


def check_or_fail(sc: Any, where: str) -> None:
    """The scenario checks (``mechalab/services/robot_agent/scenario_checks.py``): warnings printed, errors
    refuse the scenario (exit 2) before anything starts."""
    from mechalab.services.robot_agent.scenario_checks import check_scenario

    findings = check_scenario(sc)
    for f in findings:
        if f.level == "warning":
            err_console.print(f"[yellow]warning:[/] {where}: {escape(f.message)}", highlight=False)
    errors = [f.message for f in findings if f.level == "error"]
    if errors:
        raise fail(f"{where}: " + f"\n{where}: ".join(errors))


# --- lab up -----------------------------------------------------------------------------------
def run_fleet(opts: LaunchOptions, duration: float | None, out=console.print) -> int:  # noqa: ANN001
    """Start the fleet, watch it, stop it; 0 if nothing crashed."""
    from mechalab.protocol.node import StopEvent

    fleet = Fleet(opts, out=lambda s: out(s, highlight=False, markup=False, soft_wrap=True))
    stop = StopEvent()  # set from a signal handler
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
        if fleet.run_dir.is_dir():
            db_file = fleet.run_dir / "lab.db"
            out(f"[lab] recording: {fleet.run_dir}/ (rerun {fleet.run_dir}/)"
                + (f"; database: {db_file} (lab report {fleet.run_id})" if db_file.is_file() else ""),
                highlight=False, markup=False)
    return 1 if fleet.crashed else 0


@app.command()
def up(
    robots: Annotated[str | None, typer.Option(help="number of robots, or ids like 1-4,7 (default 4; with "
                                                     "--scenario: the scenario's)")] = None,
    for_: Annotated[float | None, typer.Option("--for", help="run for SECONDS, then stop (default: Ctrl-C)")] = None,
    scenario: Annotated[Path | None, typer.Option(help="scenario YAML given to every service")] = None,
    port: Annotated[int, typer.Option(help="router TCP port on 127.0.0.1 (0: pick a free one)")] = 7447,
    fleet: Annotated[str, typer.Option(help="fleet name (key prefix)")] = "lab",
    only: Annotated[list[str] | None, typer.Option(help="run only these services (router always runs)")] = None,
    without: Annotated[list[str] | None, typer.Option(help="do not run these services")] = None,
    profile: Annotated[list[str] | None, typer.Option(help="compose profiles to run too (rigs: the heli and the "
                                                           "pkm), as docker compose --profile")] = None,
    time_scale: Annotated[float, typer.Option(help="lab time / wall time")] = 1.0,
    rerun: Annotated[RerunMode, typer.Option(help="where the services' Rerun streams go")] = "save",
    quiet: Annotated[bool, typer.Option(help="do not echo service logs (kept in recordings/<run>/logs)")] = False,
    recordings: Annotated[Path, typer.Option(help="directory of runs")] = Path("recordings"),
    secure: Annotated[bool, typer.Option(help="router access control (mechalab/protocol/secure/router.json5): every "
                                              "service authenticates; only the console commands robots")] = False,
) -> None:
    """Start the router and the services of compose.yaml as local processes (the rigs with --profile rigs)."""
    if not 0.01 <= time_scale <= 100:
        raise fail(f"--time-scale {time_scale}: must be in [0.01, 100]")
    if for_ is not None and not 0 < for_ <= 86400:
        raise fail(f"--for {for_}: must be in (0, 86400] s")
    if not 0 <= port <= 65535:
        raise fail(f"--port {port}: must be in [0, 65535]")
    if scenario is not None:
        ids = scenario_robot_ids(scenario)  # validated (and checked) before anything starts
        if robots is not None:
            raise fail(f"--robots: does not apply with --scenario {scenario} (its robots are {ids}; edit the "
                       "scenario to change them)")
        robots = keys.format_id_ranges(ids)
    robots = robots or "4"
    n: int | str = int(robots) if robots.isdigit() else robots
    opts = LaunchOptions(robots=n, scenario=scenario, port=port, fleet=fleet, only=tuple(only or ()),
                         without=tuple(without or ()), profiles=tuple(profile or ()), time_scale=time_scale,
                         rerun=rerun, echo_logs=not quiet, recordings=recordings, secure=secure)
    if secure:
        user, password = credentials("console")
        typer.echo(f"[lab] secure: commands need the console identity: export LAB_ZENOH_USER={user} "
                   f"LAB_ZENOH_PASSWORD={password}")
    try:
        opts.robot_spec()
        code = run_fleet(opts, for_)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    raise typer.Exit(code)


def scenario_robot_ids(path: Path) -> list[int]:
    """A scenario file of either kind validated (a fleet's also checked) — exit 2 naming the
    problem — and its robot ids."""
    from mechalab.protocol.scenario import scenario_kind

    kind = scenario_kind(path)
    try:
        sc = kind.load(path)
        if kind.name == "mobile":
            check_or_fail(sc, str(path))
    except ScenarioError as exc:
        raise fail(str(exc)) from None
    return [r.id for r in sc.robots]


def fleet_scenario(path: Path, command: str) -> Any:
    """A fleet scenario, validated and checked, for ``command`` (exit 2 otherwise)."""
    from mechalab.protocol.scenario import load_scenario, scenario_kind

    if scenario_kind(path).name != "mobile":
        raise fail(f"{path}: lab {command} runs fleet scenarios; a manipulator swarm runs with "
                   f"lab up --scenario {path} or lab sim {path}")
    try:
        sc = load_scenario(path)
        check_or_fail(sc, str(path))
    except ScenarioError as exc:
        raise fail(str(exc)) from None
    return sc


# --- bus options and parsing helpers ------------------------------------------------------------
RouterOpt = Annotated[str | None, typer.Option(help="router endpoint (default: $LAB_ZENOH_CONNECT or "
                                                    "tcp/127.0.0.1:7447)")]
FleetOpt = Annotated[str | None, typer.Option(help="fleet name (default: $LAB_FLEET or lab)")]
RobotsOpt = Annotated[str | None, typer.Option("--robots", "-r", help="robot ids like 1-4,7 (default: all, "
                                                                       "broadcast)")]


def parse_assignments(items: list[str] | None, what: str) -> dict[str, float]:
    """``["kp=1.5", "v_max=0.4"]`` -> ``{"kp": 1.5, "v_max": 0.4}``."""
    out: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"{what} {item!r}: expected NAME=VALUE")
        try:
            v = float(value)
        except ValueError:
            raise ConfigError(f"{what} {item!r}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ConfigError(f"{what} {item!r}: value must be finite")
        out[name.strip()] = v
    return out


def parse_xy(text: str, what: str) -> tuple[float, float]:
    parts = text.replace(" ", "").split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"{what} {text!r}: expected X,Y in metres") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(f"{what} {text!r}: must be finite")
    return x, y


def parse_per_robot(items: list[str] | None, what: str) -> tuple[tuple[float, float] | None,
                                                                 dict[int, tuple[float, float]]]:
    """``["0.3,0.1"]`` (one for all) or ``["1=0.3,0.1", "2=-0.3,0.1"]`` (per robot)."""
    common: tuple[float, float] | None = None
    per: dict[int, tuple[float, float]] = {}
    for item in items or []:
        rid, sep, xy = item.partition("=")
        if sep:
            if not rid.strip().isdigit() or not 1 <= int(rid) <= 254:
                raise ConfigError(f"{what} {item!r}: {rid!r} is not a robot id in [1, 254]")
            per[int(rid)] = parse_xy(xy, what)
        else:
            if common is not None:
                raise ConfigError(f"{what}: give one X,Y for all robots or ID=X,Y per robot")
            common = parse_xy(item, what)
    if common is not None and per:
        raise ConfigError(f"{what}: give one X,Y for all robots or ID=X,Y per robot, not both")
    return common, per


@contextmanager
def open_lab(router: str | None, fleet: str | None) -> Iterator[Lab]:
    """The client of the fleet (``mechalab.services.console.client``), closed on every path; its refusals
    of bad input exit 2, a command refused or not acked exits 1 (after its acks are shown)."""
    try:
        lab = Lab(settings_for(router, fleet), sender="console")
    except ConfigError as exc:
        raise fail(str(exc)) from None
    try:
        yield lab
    except ConfigError as exc:
        raise fail(str(exc)) from None
    except LabError as exc:
        if isinstance(exc.result, SendResult):
            show(console, ack_table(exc.result, str(exc).split(":")[0]))
        raise fail(str(exc), 1) from None
    finally:
        lab.close()


def robot_ids(robots: str | None) -> list[int] | None:
    """``--robots 1-4,7`` as ids (None: every live robot)."""
    try:
        return keys.parse_id_ranges(robots) if robots else None
    except ConfigError as exc:
        raise fail(str(exc)) from None


# --- lab status -------------------------------------------------------------------------------
@app.command()
def status(
    router: RouterOpt = None,
    fleet: FleetOpt = None,
    watch: Annotated[bool, typer.Option(help="refresh every second until Ctrl-C")] = False,
) -> None:
    """Live table of services and robots: liveliness, rates, pose age, mode, link statistics."""
    try:
        settings = settings_for(router, fleet)
        if not watch:
            st = collect_status(settings)
            if not st.services:
                raise fail(f"no live services on fleet {settings.fleet!r} via {', '.join(settings.connect)}", 1)
            show(console, status_view(st))
            return
        from rich.live import Live

        from mechalab.protocol.bus import close_session, open_session
        from mechalab.protocol.clock import clock_from_env
        from mechalab.services.console.status import StatusMonitor

        session = open_session(settings)
        mon = StatusMonitor(session, settings.fleet, clock_from_env())
        try:
            with Live(Group(*fit([status_view(mon.snapshot())], console.width)), console=console,
                      refresh_per_second=2) as live:
                while True:
                    time.sleep(1.0)  # the refresh period of a human-read table
                    live.update(Group(*fit([status_view(mon.snapshot())], console.width)))
        finally:
            mon.close()
            close_session(session, timeout=1.0)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    except KeyboardInterrupt:
        return


# --- lab task -----------------------------------------------------------------------------------
task_app = typer.Typer(help="Send a motion-control task: formation, trajectory, setpoint, joystick, idle.",
                       no_args_is_help=True)
app.add_typer(task_app, name="task")
KindOpt = Annotated[str, typer.Option(help="reference kind: circle | lemniscate | sinusoid | line")]
ParamOpt = Annotated[list[str] | None, typer.Option("--param", "-p", help="reference parameter NAME=VALUE "
                                                                          "(repeat); see 'lab params list'")]
ControllerOpt = Annotated[ControllerName | None, typer.Option(help="the law (default: the robot's)")]
StartOpt = Annotated[float, typer.Option(help="the reference starts (s = 0) this many seconds from now")]
RetriesOpt = Annotated[int, typer.Option(help="re-sends to robots that did not ack")]
# check_task's arguments as these commands take them (its messages name the option)
TASK_OPTIONS = {"offsets": "--offset", "shape": "--shape", "spacing": "--spacing", "controller": "--controller",
                "targets": "--target", "params": "--param", "kind": "--kind", "start_in": "--start-in",
                "retries": "--retries"}


def _send_task(router: str | None, fleet: str | None, what: str, send: Callable[[Lab], SendResult]) -> None:
    with open_lab(router, fleet) as lab:
        show(console, ack_table(send(lab), what))


@task_app.command("formation")
def task_formation(
    kind: KindOpt = "lemniscate",
    param: ParamOpt = None,
    shape: Annotated[Shape | None, typer.Option(help="formation shape (default square)")] = None,
    spacing: Annotated[float | None, typer.Option(help="distance between neighbours [m] (default 0.7)")] = None,
    offset: Annotated[list[str] | None, typer.Option(help="explicit offsets ID=X,Y per robot (instead of "
                                                          "--shape)")] = None,
    controller: ControllerOpt = None,
    start_in: StartOpt = 1.0,
    robots: RobotsOpt = None,
    retries: RetriesOpt = 3,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Formation tracking: every robot follows the common reference plus its own offset (seed 000)."""
    try:
        params = parse_assignments(param, "--param")
        common, per = parse_per_robot(offset, "--offset")
        check_task("formation", kind=kind, params=params, shape=shape, spacing=spacing,
                   offsets=common if common is not None else per or None, controller=controller, start_in=start_in,
                   retries=retries, names=TASK_OPTIONS)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    _send_task(router, fleet, f"formation ({kind})", lambda lab: lab.task(
        "formation", kind=kind, params=params, shape=shape, spacing=spacing, offsets=per or None,
        controller=controller, start_in=start_in, robots=robot_ids(robots), retries=retries))


@task_app.command("trajectory")
def task_trajectory(
    kind: KindOpt = "circle",
    param: ParamOpt = None,
    offset: Annotated[list[str] | None, typer.Option(help="offset X,Y for all, or ID=X,Y per robot [m]")] = None,
    controller: ControllerOpt = None,
    start_in: StartOpt = 1.0,
    robots: RobotsOpt = None,
    retries: RetriesOpt = 3,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Trajectory tracking (the original's Automatic / Trajectory)."""
    try:
        params = parse_assignments(param, "--param")
        common, per = parse_per_robot(offset, "--offset")
        check_task("trajectory", kind=kind, params=params, controller=controller, start_in=start_in,
                   retries=retries, names=TASK_OPTIONS)
    except ConfigError as exc:
        raise fail(str(exc)) from None

    def send(lab: Lab) -> SendResult:
        if per:  # the robots named get theirs, every other one the common offset (or none)
            ids = robot_ids(robots) or lab.wait_for()
            offsets: Any = {r: per.get(r, common or (0.0, 0.0)) for r in ids}
        else:
            offsets = common
        return lab.task("trajectory", kind=kind, params=params, offsets=offsets, controller=controller,
                        start_in=start_in, robots=robot_ids(robots), retries=retries)

    _send_task(router, fleet, f"trajectory ({kind})", send)


@task_app.command("setpoint")
def task_setpoint(
    target: Annotated[list[str], typer.Option(help="X,Y (one robot) or ID=X,Y per robot [m]")],
    controller: ControllerOpt = None,
    robots: RobotsOpt = None,
    retries: RetriesOpt = 3,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Go to a point and stop (the original's Automatic / SetPoint)."""
    try:
        common, per = parse_per_robot(target, "--target")
        targets: Any = common if common is not None else per
        check_task("setpoint", targets=targets, controller=controller, retries=retries, names=TASK_OPTIONS)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    _send_task(router, fleet, "setpoint", lambda lab: lab.task(
        "setpoint", targets=targets, controller=controller, robots=robot_ids(robots), retries=retries))


@task_app.command("joystick")
def task_joystick(robots: RobotsOpt = None, retries: RetriesOpt = 3, router: RouterOpt = None,
                  fleet: FleetOpt = None) -> None:
    """Joystick mode: the robot follows velocity commands (lab joystick), stopping without them."""
    _send_task(router, fleet, "joystick", lambda lab: lab.task("joystick", robots=robot_ids(robots), retries=retries))


@task_app.command("idle")
def task_idle(robots: RobotsOpt = None, retries: RetriesOpt = 3, router: RouterOpt = None,
              fleet: FleetOpt = None) -> None:
    """Stop the task: the robot brakes and waits."""
    _send_task(router, fleet, "idle", lambda lab: lab.task("idle", robots=robot_ids(robots), retries=retries))


# --- lab params ---------------------------------------------------------------------------------
params_app = typer.Typer(help="Set vehicle (gains, limits) or reference-signal parameters.", no_args_is_help=True)
app.add_typer(params_app, name="params")
SetOpt = Annotated[list[str], typer.Option("--set", "-s", help="NAME=VALUE (repeat)")]


@params_app.command("vehicle")
def params_vehicle(set_: SetOpt, robots: RobotsOpt = None, retries: RetriesOpt = 3, router: RouterOpt = None,
                   fleet: FleetOpt = None) -> None:
    """Controller gains (the built-ins': k1, k2, k3, ka, kp, sigma, r, R, ro, Ro; a user's law: the
    params it declares) and limits (v_max, w_max, joint)."""
    try:
        values = parse_assignments(set_, "--set")
        if not values:
            raise ConfigError("--set: nothing to set")
        # names other than the limits are the robots' controllers' to judge (lab params list: the built-ins')
        validate_limits({k: v for k, v in values.items() if k in LIMITS}, "--set")
    except ConfigError as exc:
        raise fail(str(exc)) from None
    _send_task(router, fleet, "vehicle parameters", lambda lab: lab.params(values, robots=robot_ids(robots),
                                                                           retries=retries))


@params_app.command("reference")
def params_reference(kind: KindOpt, param: ParamOpt = None, start_in: StartOpt = 1.0, robots: RobotsOpt = None,
                     retries: RetriesOpt = 3, router: RouterOpt = None, fleet: FleetOpt = None) -> None:
    """A new reference signal for the running trajectory/formation; each robot keeps its offset."""
    if kind == "setpoint":
        raise fail("--kind setpoint: a set-point is a task of its own (lab task setpoint), not a reference signal")
    try:
        params = parse_assignments(param, "--param")
        validate_reference_params(kind, params, "--param")
    except ConfigError as exc:
        raise fail(str(exc)) from None
    _send_task(router, fleet, f"reference ({kind})", lambda lab: lab.reference(
        kind, params, start_in=start_in, robots=robot_ids(robots), retries=retries))


@params_app.command("list")
def params_list() -> None:
    """Every parameter: name, range, default, unit, meaning."""
    show(console, *params_tables())


# --- lab heli ------------------------------------------------------------------------------------
HeliAction = Literal["reference", "start", "stop", "adapt", "gust", "reset"]
HeliKind = Literal["setpoint", "step", "ramp", "sine"]
HeliAdapt = Literal["off", "de", "integral", "integral_dist"]


def options_apply(action: str, given: dict[str, tuple[Any, tuple[str, ...]]]) -> None:
    """Exit 2 for an option given with an action it does not apply to: ``given`` maps the option
    to (its value, None if not given; the actions it is for)."""
    for opt, (value, actions) in given.items():
        if value is not None and action not in actions:
            raise fail(f"{opt}: does not apply to '{action}' (it is for: {', '.join(actions)})")


@app.command()
def heli(
    action: Annotated[HeliAction, typer.Argument(help="what the rig is to do")],
    kind: Annotated[HeliKind | None, typer.Option(help="reference: its kind (default step)")] = None,
    elevation: Annotated[float | None, typer.Option(help="reference: [rad] elevation set point (sine: its centre)")
                         ] = None,
    travel: Annotated[float | None, typer.Option(help="reference: [rad] travel set point (sine: its centre)")] = None,
    amplitude: Annotated[tuple[float, float] | None, typer.Option(
        help="reference sine: [rad] amplitudes, elevation travel")] = None,
    period: Annotated[float | None, typer.Option(help="reference sine: [s] period (default 20)")] = None,
    rate: Annotated[tuple[float, float] | None, typer.Option(help="reference ramp: [rad/s] rates, elevation travel")
                    ] = None,
    method: Annotated[HeliAdapt | None, typer.Option(help="adapt: the identification (default integral)")] = None,
    torque: Annotated[float | None, typer.Option(help="gust: [N m] torque on the travel axis")] = None,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Command the helicopter rig and print its acknowledgement and state."""
    options_apply(action, {"--kind": (kind, ("reference",)), "--elevation": (elevation, ("reference",)),
                           "--travel": (travel, ("reference",)), "--amplitude": (amplitude, ("reference",)),
                           "--period": (period, ("reference",)), "--rate": (rate, ("reference",)),
                           "--method": (method, ("adapt",)), "--torque": (torque, ("gust",))})
    kind = kind or "step"
    if action == "reference":
        for opt, value, kinds in (("--amplitude", amplitude, ("sine",)), ("--period", period, ("sine",)),
                                  ("--rate", rate, ("ramp",))):
            if value is not None and kind not in kinds:
                raise fail(f"{opt}: does not apply to --kind {kind} (it is for: {', '.join(kinds)})")

    try:
        cmd = heli_command(action, kind=kind, elevation=elevation or 0.0, travel=travel or 0.0, amplitude=amplitude,
                           period=period, rate=rate, method=method or "integral", torque=torque or 0.0)
    except ConfigError as exc:
        raise fail(str(exc)) from None

    got = _rig_command(router, fleet, "heli", action, lambda lab: lab.heli.send(cmd))
    if got.latest is not None:
        b = got.latest
        typer.echo(f"  t {b.t:.2f} s  elevation {b.angles[0]:+.4f}  pitch {b.angles[1]:+.4f}  travel "
                   f"{b.angles[2]:+.4f} rad  errors {b.error[0]:+.4f} {b.error[1]:+.4f} rad  voltages "
                   f"{b.voltages[0]:+.2f} {b.voltages[1]:+.2f} V  adapt {b.adapt}")
    if not got.ok:
        raise typer.Exit(1)


def _rig_command(router: str | None, fleet: str | None, rig: str, action: str,
                 command: Callable[[Lab], RigAck[Any]]) -> RigAck[Any]:
    """``command`` on a client, its ack printed and returned, a refusal too (the caller shows the
    state, then exits 1); bad input exits 2, no ack 1 (``open_lab``)."""
    with open_lab(router, fleet) as lab:
        try:
            got = command(lab)
        except LabError as exc:
            if not isinstance(exc.result, RigAck):
                raise
            got = exc.result
    typer.echo(f"{rig}: {action} {'ok' if got.ok else 'refused: ' + got.reason} (state {got.state})")
    return got


PkmAction = Literal["serve", "track", "hit", "stop", "home"]
PkmAxis = Literal["circle", "x", "y"]
PkmEstimator = Literal["kalman", "linear"]  # services.pkm.estimator.ESTIMATORS


@app.command()
def pkm(
    action: Annotated[PkmAction, typer.Argument(help="what the rig is to do")],
    count: Annotated[int | None, typer.Option(help="serve: balls to launch (default 1)")] = None,
    interval: Annotated[float | None, typer.Option(help="serve: [s] time between balls (default 2.2)")] = None,
    spread: Annotated[float | None, typer.Option(help="serve: [m] random spread of the apex (default 0.08)")] = None,
    path: Annotated[bool, typer.Option(help="serve: carry the ball on a path instead (tracking tests)")] = False,
    speed: Annotated[float | None, typer.Option(help="serve --path: [m/s] ball speed (default 0.5)")] = None,
    radius: Annotated[float | None, typer.Option(help="serve --path: [m] circle radius / line amplitude "
                                                      "(default 0.15)")] = None,
    axis: Annotated[PkmAxis | None, typer.Option(help="serve --path: the path (default circle)")] = None,
    target: Annotated[tuple[float, float, float] | None, typer.Option(
        help="track: [m] ball position wanted in the camera frame")] = None,
    n: Annotated[float | None, typer.Option(help="track: periods for the error to vanish (λ = 1/(nT), default 4)")
                 ] = None,
    velocity: Annotated[tuple[float, float, float] | None, typer.Option(
        help="hit: [m/s] relative ball velocity wanted at impact, camera frame")] = None,
    estimator: Annotated[PkmEstimator | None, typer.Option(
        help="track, hit: ball estimator (default kalman; linear: the seed's eq. 74 prediction)")] = None,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Command the parallel robot rig (Robotenis) and print its acknowledgement and state."""
    options_apply(action, {"--count": (count, ("serve",)), "--interval": (interval, ("serve",)),
                           "--spread": (spread, ("serve",)), "--path": (path or None, ("serve",)),
                           "--speed": (speed, ("serve",)), "--radius": (radius, ("serve",)),
                           "--axis": (axis, ("serve",)), "--target": (target, ("track",)), "--n": (n, ("track",)),
                           "--velocity": (velocity, ("hit",)), "--estimator": (estimator, ("track", "hit"))})
    if action == "serve":
        launcher = {"--count": count, "--interval": interval, "--spread": spread}
        carried = {"--speed": speed, "--radius": radius, "--axis": axis}
        wrong = [o for o, v in (carried if not path else launcher).items() if v is not None]
        if wrong:
            raise fail(f"{wrong[0]}: does not apply to 'serve{' --path' if path else ''}' (it is for: serve"
                       f"{'' if path else ' --path'})")

    try:
        cmd = pkm_command(action, count=1 if count is None else count, interval=2.2 if interval is None else interval,
                          spread=0.08 if spread is None else spread, path=path, speed=0.5 if speed is None else speed,
                          radius=0.15 if radius is None else radius, axis=axis or "circle", target=target,
                          n=4.0 if n is None else n, velocity=velocity, estimator=estimator)
    except ConfigError as exc:
        raise fail(str(exc)) from None

    got = _rig_command(router, fleet, "pkm", action, lambda lab: lab.pkm.send(cmd))
    if got.latest is not None:
        b = got.latest
        e = [1e3 * x for x in b.error]
        ball = "none" if b.ball is None else " ".join(f"{x:+.3f}" for x in b.ball)
        typer.echo(f"  t {b.t:.2f} s  mode {b.mode}  ee {b.ee[0]:+.3f} {b.ee[1]:+.3f} {b.ee[2]:+.3f} m  ball (camera) "
                   f"{ball}  error {e[0]:+.1f} {e[1]:+.1f} {e[2]:+.1f} mm  condition {b.condition:.2f}")
        typer.echo(f"  served {b.served}  hits {b.hits}  misses {b.misses}  guard {b.guard}  loops "
                   f"{b.joint_hz:.0f} Hz joint, {b.visual_hz:.1f} Hz visual")
    if not got.ok:
        raise typer.Exit(1)


# --- lab stop / joystick ------------------------------------------------------------------------
@app.command()
def stop(
    release: Annotated[bool, typer.Option(help="release the e-stop instead")] = False,
    timeout: Annotated[float, typer.Option(help="give up after this many seconds")] = 2.0,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """E-stop every robot: broadcast until every live robot has acked (or --release it)."""
    if not 0 < timeout <= 60:
        raise fail(f"--timeout {timeout}: must be in (0, 60] s")
    what = "release" if release else "e-stop"
    with open_lab(router, fleet) as lab:
        res = lab.estop(release=release, timeout=timeout)
        console.print(f"{what}: all {len(res.acks)} robots acked within {max(res.latency.values()) * 1e3:.1f} ms")
        show(console, ack_table(res, what))


@app.command()
def joystick(
    robot: Annotated[int, typer.Option("--robot", help="the robot to drive")],
    option: Annotated[int, typer.Option(help="1: arrows set v and ω; 2: arrows set speed and a heading the "
                                             "robot holds (the original's Joystick Option 1 / 2)")] = 1,
    for_: Annotated[float | None, typer.Option("--for", help="stop after SECONDS")] = None,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Keyboard teleop of one robot: arrows drive, space stops, q quits."""
    from mechalab.services.console.joystick import MODES, run_joystick

    if not 1 <= robot <= 254:
        raise fail(f"--robot {robot}: must be in [1, 254]")
    if option not in MODES:
        raise fail(f"--option {option}: 1 (v, ω) or 2 (speed, heading)")
    if for_ is not None and not 0 < for_ <= 3600:
        raise fail(f"--for {for_}: must be in (0, 3600] s")
    with open_lab(router, fleet) as lab:
        lab.wait_for([robot], timeout=3.0)
        code = run_joystick(lab, robot, duration=for_, mode=MODES[option])
    raise typer.Exit(code)


# --- lab record / export / report / replay ------------------------------------------------------
DbOpt = Annotated[str | None, typer.Option("--db", help="SQLAlchemy URL or SQLite file (default: $LAB_DB, else "
                                                "recordings/<run>/lab.db)")]
RunArg = Annotated[str | None, typer.Argument(help="run id (default: the latest in --recordings)")]
RecOpt = Annotated[Path, typer.Option(help="directory of runs")]


def _db_url(text: str) -> str:
    """A SQLAlchemy URL, or a file path taken as SQLite."""
    return text if "://" in text else f"sqlite:///{Path(text).resolve()}"


def resolve_db(db_opt: str | None, run: str | None, recordings: Path) -> tuple[str, str | None]:
    """(URL, run) for an offline command."""
    url = db_opt or os.environ.get("LAB_DB")
    if url:
        return _db_url(url), run
    if run is not None:
        path = recordings / run / "lab.db"
        if not path.is_file():
            raise ConfigError(f"no database for run {run!r} at {path} (give --db)")
        return f"sqlite:///{path.resolve()}", run
    found = sorted(recordings.glob("*/lab.db"), key=lambda p: p.stat().st_mtime)
    if not found:
        raise ConfigError(f"no recorded runs under {recordings}/ (give RUN or --db)")
    return f"sqlite:///{found[-1].resolve()}", found[-1].parent.name


def _load(db_opt: str | None, run: str | None, recordings: Path):  # noqa: ANN202
    from mechalab.services.console import db
    from mechalab.services.console.analysis import load_run

    url, run = resolve_db(db_opt, run, recordings)
    engine = db.connect(url, create=False)
    return engine, load_run(engine, run)


@app.command()
def record(
    db_url: Annotated[str | None, typer.Option("--db", help="SQLAlchemy URL or SQLite file (default: $LAB_DB, "
                                                            "else recordings/<run>/lab.db)")] = None,
    run: Annotated[str | None, typer.Option(help="run id (default: $LAB_RUN_ID or a new one)")] = None,
    for_: Annotated[float | None, typer.Option("--for", help="stop after SECONDS (default: Ctrl-C)")] = None,
    recordings: RecOpt = Path("recordings"),
    text: Annotated[Path | None, typer.Option(help="Write To File: also append the text files (as lab export "
                                                   "writes them) into this directory while recording")] = None,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """Store every pose frame, command, ack, telemetry sample and event in the database."""
    from mechalab.protocol.node import ServiceNode, StopEvent, stop_on_signals
    from mechalab.protocol.recording import RecordingSettings
    from mechalab.services.console import db
    from mechalab.services.console.recorder import Recorder, resolve_url

    try:
        env = dict(os.environ)
        if run:
            env["LAB_RUN_ID"] = run
        env["LAB_RECORDINGS"] = str(recordings)
        rs = RecordingSettings.from_env(env)
        url = resolve_url(_db_url(db_url) if db_url else None, rs, env)
        engine = db.connect(url)
        stop_ev = StopEvent()
        node = ServiceNode("recorder", f"cli-{os.getpid()}", settings=settings_for(router, fleet),
                           stop_event=stop_ev, announce=False)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    if threading.current_thread() is threading.main_thread():
        stop_on_signals(stop_ev, "recorder")
    with node:  # closed on every path out, a refusal's and an exception's too
        rec = Recorder(node, engine, rs.run_id)
        if text is not None:
            from mechalab.protocol.messages import RecorderCommand

            ok, why = rec.command(RecorderCommand(cmd_id=1, action="text_on", directory=str(text)))
            if not ok:
                raise fail(f"--text: {why}")
            console.print(why, highlight=False)
        node.announce()
        console.print(f"recording run {rs.run_id} into {url} (Ctrl-C stops)")
        if for_ is not None:
            timer = threading.Timer(for_, stop_ev.set)
            timer.daemon = True
            timer.start()
        rec.run_forever()
    console.print(", ".join(f"{k} {v}" for k, v in sorted(rec.rows.items())) or "nothing recorded")


@app.command("write-to-file")
def write_to_file(
    directory: Annotated[Path | None, typer.Argument(help="where the running recorder writes the text files")] = None,
    off: Annotated[bool, typer.Option("--off", help="stop writing them")] = False,
    router: RouterOpt = None,
    fleet: FleetOpt = None,
) -> None:
    """The original's "Write To File" switch, live: the running recorder appends every row it
    records to the text files of lab export (robot_<id>.csv, truth_<id>.csv, poses.csv, …) from now
    on, until --off."""
    if off == (directory is not None):
        raise fail("give a DIRECTORY to switch it on, or --off (not both)")
    with open_lab(router, fleet) as lab:
        got = lab.write_to_file(None if directory is None else str(directory.resolve()))
    typer.echo(got.reason)


@app.command()
def export(
    run: RunArg = None,
    csv: Annotated[Path, typer.Option("--csv", help="directory for the text files")] = Path("export"),
    db_url: DbOpt = None,
    recordings: RecOpt = Path("recordings"),
) -> None:
    """The original's "Write To File": one CSV per robot (and poses, commands, acks) from the database."""
    from mechalab.services.console.export import export_csv

    try:
        engine, data = _load(db_url, run, recordings)
        files = export_csv(engine, data.run, csv)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    for f in files:
        console.print(str(f), highlight=False)


@app.command()
def report(
    run: RunArg = None,
    out: Annotated[Path | None, typer.Option(help="directory for the PNGs (default: recordings/<run>/report)")] = None,
    db_url: DbOpt = None,
    recordings: RecOpt = Path("recordings"),
) -> None:
    """The seed's figures of a recorded run (PNG): the fleet's set (as ``lab sim --report`` draws
    them), or a swarm's panels."""
    from mechalab.services.console.fleet_figures import write_fleet_figures
    from mechalab.services.console.fleet_run import fleet_record
    from mechalab.services.console.summary import summarize

    try:
        engine, data = _load(db_url, run, recordings)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    if (data.scenario or {}).get("kind") == "manipulator":  # a live swarm: the seed 001 panels
        from mechalab.services.console.swarm_figures import write_figures
        from mechalab.services.console.swarm_run import recorded_swarm

        try:
            t, X, U, L, dist, p = recorded_swarm(engine, data.run, data.scenario or {})
        except (ValueError, ScenarioError) as exc:
            raise fail(str(exc), 1) from None
        console.print(f"swarm run {data.run}: {len(t)} steps every member reported, t = {t[0]:.2f}…{t[-1]:.2f} s, "
                      f"L {L[0]:.1f} → {L[-1]:.2f}")
        for f in write_figures(t, X, U, L, dist, p, out or recordings / data.run / "report", data.run):
            console.print(str(f), highlight=False)
        return
    if not data.robots:
        raise fail(f"run {data.run} has no robot data to plot", 1)
    try:
        rec = fleet_record(engine, data)
    except ConfigError as exc:
        raise fail(str(exc), 1) from None
    files = write_fleet_figures(rec, out or recordings / data.run / "report")
    show(console, *summary_tables(summarize(engine, data)))
    for f in files:
        console.print(str(f), highlight=False)


@app.command()
def replay(
    run: RunArg = None,
    out: Annotated[Path | None, typer.Option(help="the .rrd to write (default: recordings/<run>/replay.rrd)")] = None,
    db_url: DbOpt = None,
    recordings: RecOpt = Path("recordings"),
) -> None:
    """A recorded run from the database back into a Rerun recording."""
    from mechalab.services.console.replay import write_replay

    try:
        _engine, data = _load(db_url, run, recordings)
        path = write_replay(data, out or recordings / data.run / "replay.rrd")
    except (ConfigError, ValueError) as exc:
        raise fail(str(exc)) from None
    console.print(f"{path}  (open with: rerun {path})", highlight=False)


# --- lab sim ----------------------------------------------------------------------------------
@app.command()
def sim(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML")],
    seed: Annotated[int | None, typer.Option(help="fleet: seed (default: the scenario's)")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the metrics JSON here")] = None,
    rrd: Annotated[Path | None, typer.Option(help="write a Rerun recording here")] = None,
    duration: Annotated[float | None, typer.Option(help="simulated seconds (default: the scenario's)")] = None,
    camera: Annotated[SimCamera | None, typer.Option(help="fleet: the camera model (default: the scenario's)")
                      ] = None,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
    report_dir: Annotated[Path | None, typer.Option("--report", help="write the seed's figures (PNG) and "
                                                                  "metrics.json here")] = None,
    law: Annotated[Law | None, typer.Option(help="swarm: (15)'s f/g terms (default: the scenario's)")] = None,
) -> None:
    """Run a scenario offline on a virtual clock: same plant, firmware and controllers as live."""
    from rich.progress import Progress

    from mechalab.protocol.scenario import load_scenario, scenario_kind
    from mechalab.services.console.sim import run_scenario, write_json, write_rrd

    if duration is not None and not 0 < duration <= 3600:
        raise fail(f"--duration {duration}: must be in (0, 3600] s")
    if seed is not None and seed < 0:
        raise fail(f"--seed {seed}: must be >= 0")
    if scenario_kind(scenario).name == "manipulator":
        not_for_swarm = {"--seed": (seed, "the swarm's run has no random input: it is the same for every seed"),
                         "--camera": (camera, "a manipulator swarm has no camera: its members exchange states")}
        for opt, (value, why) in not_for_swarm.items():
            if value is not None:
                raise fail(f"{opt}: does not apply to the manipulator scenario {scenario} ({why})")
        return _sim_swarm(scenario, duration, json_out, rrd, report_dir, quiet, law)
    if law is not None:
        raise fail(f"--law: does not apply to the fleet scenario {scenario} (it chooses the manipulator swarm's "
                   "f/g terms)")
    try:
        sc = load_scenario(scenario)
        check_or_fail(sc, str(scenario))
    except ScenarioError as exc:
        raise fail(str(exc)) from None
    total = duration or sc.duration
    with Progress(console=err_console, disable=quiet, transient=True) as prog:
        task = prog.add_task(f"simulating {sc.name}", total=total)
        result = run_scenario(sc, seed, duration, camera, progress=lambda t: prog.update(task, completed=t))
    show(console, *sim_tables(result.metrics))
    if json_out:
        write_json(result, json_out)
        console.print(f"metrics: {json_out}")
    if rrd:
        write_rrd(result, sc, rrd)
        console.print(f"recording: {rrd}  (open with: rerun {rrd})")
    if report_dir:
        from mechalab.services.console.fleet_figures import write_fleet_figures

        assert result.record is not None
        files = write_fleet_figures(result.record, report_dir, result.metrics["evaluation"])
        console.print(f"figures: {report_dir}/ ({', '.join(f.name for f in files)})", highlight=False)


@app.command()
def gallery(
    out: Annotated[Path, typer.Option(help="directory of the figure sets")] = Path("docs/figures"),
    only: Annotated[list[str] | None, typer.Option(help="run only these experiments (scenario names)")] = None,
) -> None:
    """The seed 000 experiments offline: every figure set under OUT/<scenario>/ and a metrics table."""
    from mechalab.services.console.gallery import EXPERIMENTS, GALLERY_COLUMNS, gallery_rows, gallery_table, run_gallery
    from mechalab.services.console.views import gallery_view

    known = [e.scenario for e in EXPERIMENTS]
    unknown = [n for n in only or [] if n not in known]
    if unknown:
        raise fail(f"--only {', '.join(unknown)}: not an experiment; one of {', '.join(known)}")
    results = run_gallery(out, only or None, progress=lambda name: err_console.print(f"done: {name}"))
    show(console, gallery_view(GALLERY_COLUMNS, gallery_rows(results)))
    md = out / "gallery.md"
    md.write_text(gallery_table(results) + "\n")  # the README's table, to paste
    console.print(f"as Markdown: {md}", highlight=False)


def _sim_swarm(path: Path, duration: float | None, json_out: Path | None, rrd: Path | None, report_dir: Path | None,
               quiet: bool, law: str | None = None) -> None:
    from rich.progress import Progress

    from mechalab.services.console.swarm_figures import write_figures
    from mechalab.services.manipulator.scenario import load_manipulator_scenario
    from mechalab.services.manipulator.sim import run_swarm, write_json, write_rrd

    try:
        sc = load_manipulator_scenario(path)
    except ScenarioError as exc:
        raise fail(str(exc)) from None
    if law is not None:
        sc = sc.model_copy(update={"law": law})
    total = duration or sc.duration
    with Progress(console=err_console, disable=quiet, transient=True) as prog:
        task = prog.add_task(f"simulating {sc.name}", total=total)
        run = run_swarm(sc, duration, progress=lambda t: prog.update(task, completed=t))
    show(console, *swarm_table(run.metrics()))
    if json_out:
        write_json(run, json_out)
        console.print(f"metrics: {json_out}")
    if rrd:
        write_rrd(run, rrd)
        console.print(f"recording: {rrd}  (open with: rerun {rrd})")
    if report_dir:
        for f in write_figures(run.t, run.X, run.U, run.L, run.distortion, run.params, report_dir, sc.name):
            console.print(str(f), highlight=False)


# --- lab demo ---------------------------------------------------------------------------------
@app.command()
def demo(
    for_: Annotated[float, typer.Option("--for", help="seconds of formation tracking")] = 40.0,
    scenario: Annotated[Path | None, typer.Option(help="scenario YAML (default: formation_4_obstacle)")] = None,
    port: Annotated[int, typer.Option(help="router port (0: a free one)")] = 0,
    rerun: Annotated[RerunMode, typer.Option(help="where the services' Rerun streams go")] = "save",
    recordings: RecOpt = Path("recordings"),
    live: Annotated[bool, typer.Option(help="show the live table")] = True,
) -> None:
    """The main job: the fleet in formation round an obstacle through the real localizer, recorded,
    e-stopped, summarised."""
    from mechalab.services.console.demo import DEMO_SCENARIO, DemoOptions, run_demo

    if not 1 <= for_ <= 3600:
        raise fail(f"--for {for_}: must be in [1, 3600] s")
    path = scenario or DEMO_SCENARIO
    fleet_scenario(path, "demo")
    try:
        res = run_demo(DemoOptions(duration=for_, scenario=path, port=port, rerun=rerun, recordings=recordings,
                                   live=live), console)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    raise typer.Exit(res.code)


# --- lab chaos ----------------------------------------------------------------------------------
@app.command()
def chaos(
    scenario: Annotated[Path, typer.Argument(help="scenario YAML (its robots, obstacles, reference)")],
    faults: Annotated[str, typer.Option(help="fault spec: a YAML file or the YAML text (see README, Faults)")],
    for_: Annotated[float, typer.Option("--for", help="seconds of the task under faults")] = 30.0,
    camera: Annotated[LiveCamera, typer.Option(help="the localizer's camera")] = "rendered",
    link: Annotated[Link, typer.Option(help="the robots' link")] = "rs232",
    port: Annotated[int, typer.Option(help="router port (0: a free one)")] = 0,
    rerun: Annotated[RerunMode, typer.Option(help="where the services' Rerun streams go")] = "off",
    recordings: RecOpt = Path("recordings"),
    live: Annotated[bool, typer.Option(help="show the live table")] = True,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the summary JSON here too")] = None,
    secure: Annotated[bool, typer.Option(help="with the router's access control on")] = False,
) -> None:
    """Run a scenario on the live robot fleet (router, localizer, robots, recorder: no rigs) under a
    fault spec; print converged or not, least distances, stops, and what was lost or rejected where."""
    import json

    from mechalab.services.console.demo import ROBOT_FLEET, DemoOptions, run_demo

    fleet_scenario(scenario, "chaos")
    if not 1 <= for_ <= 3600:
        raise fail(f"--for {for_}: must be in [1, 3600] s")
    from mechalab.protocol.faults import faults_from_env

    try:
        faults_from_env({"LAB_FAULTS": faults})
    except ConfigError as exc:
        raise fail(f"--faults: {str(exc).removeprefix('LAB_FAULTS: ')}") from None
    try:
        res = run_demo(DemoOptions(duration=for_, scenario=scenario, port=port, rerun=rerun, recordings=recordings,
                                   live=live, faults=faults, camera=camera, link=link, secure=secure,
                                   only=ROBOT_FLEET), console)
    except ConfigError as exc:
        raise fail(str(exc)) from None
    if json_out is not None and res.summary is not None:
        json_out.write_text(json.dumps(res.summary, indent=1, default=str))
    raise typer.Exit(res.code)


# --- lab sweep ----------------------------------------------------------------------------------
SweepMode = Literal["sim", "live"]


@app.command()
def sweep(
    scenario: Annotated[Path, typer.Argument(help="fleet scenario YAML")],
    grid: Annotated[list[str] | None, typer.Option(help="KEY=V1,V2,... (repeat): a gain (kp), a limit, controller, "
                                                        "params.NAME, or a path (faults.rules[0].loss)")] = None,
    seeds: Annotated[str, typer.Option(help="seeds: N, A-B, or a list of them (0-99, 0,5,7)")] = "0",
    mode: Annotated[SweepMode, typer.Option(help="sim: lab sim's code; live: lab chaos on a fleet of its own")
                    ] = "sim",
    workers: Annotated[int | None, typer.Option(help="local Dask workers (default: one per core; live: 1)")
                       ] = None,
    scheduler: Annotated[str | None, typer.Option(help="a Dask scheduler, tcp://HOST:PORT (instead of a local "
                                                       "cluster)")] = None,
    out: Annotated[Path | None, typer.Option(help="results directory (default: sweeps/<scenario>)")] = None,
    db_url: Annotated[str | None, typer.Option("--db", help="SQLAlchemy URL of the database (default: "
                                                            "$LAB_DB or OUT/lab.db)")] = None,
    duration: Annotated[float | None, typer.Option(help="seconds of each run (default: the scenario's)")] = None,
    timeout: Annotated[float, typer.Option(help="wall seconds a run may take; then it is a 'timeout' row")
                       ] = 600.0,
    report: Annotated[bool, typer.Option(help="write the figures to OUT/report")] = False,
    retry_failed: Annotated[bool, typer.Option(help="run again the rows that failed or timed out")] = False,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Every combination of the grid x every seed, each run one row (Parquet and the database's
    sweep_runs); a rerun skips the rows it has."""
    from mechalab.services.console.sweep.command import run_command

    try:
        run_command(scenario, grid or [], seeds, mode, workers, scheduler, out, db_url or os.environ.get("LAB_DB"),
                    duration, timeout, report, retry_failed, quiet, console)
    except ConfigError as exc:
        raise fail(str(exc)) from None


@app.command("sweep-report")
def sweep_report(
    results: Annotated[list[Path], typer.Argument(help="results files (Parquet) of one or more sweeps")],
    out: Annotated[Path | None, typer.Option(help="figures directory (default: next to the first file, "
                                                  "report/)")] = None,
) -> None:
    """The figures of sweep results: each figure against each numeric grid key (median, quartiles,
    worst over the seeds) and the robustness curve for each controller."""
    from mechalab.services.console.sweep.command import report_command

    try:
        report_command(results, out, console)
    except ConfigError as exc:
        raise fail(str(exc)) from None


# --- lab compare --------------------------------------------------------------------------------
@app.command()
def compare(
    scenario: Annotated[Path, typer.Argument(help="fleet scenario YAML")],
    camera: Annotated[LiveCamera | None, typer.Option(help="the localizer's camera (default: the scenario's)")
                      ] = None,
    link: Annotated[Link | None, typer.Option(help="the robots' link (default: the scenario's)")] = None,
    for_: Annotated[float | None, typer.Option("--for", help="seconds of the reference (default: the "
                                                             "scenario's duration)")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the comparison JSON here too")] = None,
    port: Annotated[int, typer.Option(help="router port (0: a free one)")] = 0,
    recordings: RecOpt = Path("recordings"),
) -> None:
    """The scenario offline and on the live fleet: per robot the tracking RMS of both, their ratio
    and the least distances; the last line is JSON."""
    import json

    from mechalab.services.console.compare import compare as run_compare

    sc = fleet_scenario(scenario, "compare")
    cam = camera or sc.camera
    if cam not in get_args(LiveCamera):
        raise fail(f"--camera {cam!r}: must be ideal or rendered (the live localizer has no 'noisy' camera)"
                   + ("" if camera else f"; the scenario says {sc.camera!r}, give --camera"))
    lk = link or sc.link
    if lk not in get_args(Link):
        raise fail(f"--link {lk!r}: must be rs232 or cc2500" + ("" if link else f" (the scenario says {sc.link!r})"))
    duration = sc.duration if for_ is None else for_
    if not 2.0 <= duration <= 3600:
        raise fail(f"--for {duration}: must be in [2, 3600] s")
    console.print(f"{sc.name}: offline, then live ({duration:.0f} s of the reference, camera {cam}, link {lk})")
    try:
        cmp = run_compare(sc, cam, lk, duration, recordings, port)
    except ConfigError as exc:
        raise fail(str(exc), 1) from None
    summary = cmp.summary()
    show(console, compare_table(summary))
    if json_out is not None:
        json_out.write_text(json.dumps(summary, indent=1) + "\n")
    typer.echo(json.dumps(summary))


# commands that only talk to a running fleet: they start below the fleet's own priority (a
# Python process importing the CLI costs ~1.3 s of a core on a 2-core VM, taken from the camera and
# the robots' loops at equal priority; measured, bench/estop.py: the e-stop tail under a command
# every 2 s). Not `stop`: an e-stop goes out at once; not the commands that start services.
BELOW_THE_FLEET = frozenset({"status", "task", "params", "heli", "pkm", "record", "write-to-file", "joystick"})
CLI_NICE = 5


def main() -> None:
    import sys

    if len(sys.argv) > 1 and sys.argv[1] in BELOW_THE_FLEET:
        os.nice(CLI_NICE)
    app()


if __name__ == "__main__":
    main()
