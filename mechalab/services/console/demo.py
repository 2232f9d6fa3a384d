"""``lab demo``: the main job of the lab, end to end.

The fleet of ``compose.yaml`` comes up (router, localizer with the rendered overhead camera,
robots over RS232, recorder, rigs) with the demo scenario's robots and obstacle; the console waits
until the camera sees every robot, broadcasts the formation task and shows a live table while the
formation tracks the lemniscate round the obstacle; then it e-stops the fleet, stops it, and
prints the summary it reads back from the run's database, with where the recording and the
database are.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console as RichConsole
from rich.console import Group
from rich.live import Live

from mechalab.protocol.bus import BusSettings
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults import faults_from_env
from mechalab.protocol.keys import format_id_ranges
from mechalab.protocol.recording import RecordingSettings
from mechalab.protocol.scenario import load_scenario
from mechalab.services.console import db
from mechalab.services.console.analysis import load_run
from mechalab.services.console.client import Lab, LabError
from mechalab.services.console.commands import Console, SendResult
from mechalab.services.console.launcher import Fleet, LaunchError, LaunchOptions
from mechalab.services.console.recorder import resolve_url
from mechalab.services.console.status import StatusMonitor
from mechalab.services.console.summary import summarize
from mechalab.services.console.views import ack_table, fit, robots_table, services_table, show, summary_tables

__all__ = ["DEMO_SCENARIO", "Action", "DemoOptions", "DemoResult", "LiveContext", "LiveRun", "Schedule", "fleet_for",
           "run_demo", "run_live", "say_to", "summarize_run"]

DEMO_SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "formation_4_obstacle.yaml"


# the services a robot-fleet run under faults needs (the router always runs): the rigs are no part of
# what it measures, and on two cores their ~25 % of a core delayed the robots' loops (a restarted
# robot's neighbours lagged 34-44 mm instead of 2-11 mm)
ROBOT_FLEET = ("localizer", "robots", "recorder")
TASK_RETRIES = 10


@dataclass
class DemoOptions:
    duration: float = 40.0  # [s] of formation tracking
    scenario: Path = DEMO_SCENARIO
    port: int = 0
    rerun: str = "save"
    recordings: Path = Path("recordings")
    settle: float = 10.0  # [s] after the task starts before tracking errors count
    start_in: float = 1.0  # [s] the reference starts this long after the task is sent
    live: bool = True  # the live table
    extra_env: dict[str, str] = field(default_factory=dict)
    secure: bool = False  # the router's access control on; the console uses its identity
    faults: str = ""  # a fault spec (YAML text or file) for every service: LAB_FAULTS
    camera: str | None = None  # LAB_CAMERA: rendered (default) | ideal
    link: str | None = None  # LAB_LINK: rs232 (default) | cc2500
    per_process: int | None = None  # LAB_ROBOTS_PER_PROCESS
    robots: str | None = None  # robot ids the robots service hosts (default: the scenario's)
    port_listen: tuple[str, ...] = ()  # more router endpoints (another host's side of a link)
    only: tuple[str, ...] = ()  # run only these services (router always); empty: all of compose.yaml
    profiles: tuple[str, ...] = ("rigs",)  # the demo is the whole lab: the rigs' profile too


@dataclass
class LiveContext:
    """What an :class:`Action` may use: the fleet's processes, a console, the status monitor."""

    fleet: Fleet
    console: Console
    monitor: StatusMonitor
    t_task: float  # [s lab] when the task was sent
    log: list[tuple[float, str]] = field(default_factory=list)  # (lab time, what was done)
    scenario: Any = None
    t0: float = 0.0  # [s lab] the reference's start (s = 0): a robot rejoining gets the same

    def note(self, text: str) -> None:
        self.log.append((self.console.clock.now(), text))


@dataclass
class Action:
    at: float  # [s] after the task was sent
    name: str
    do: Callable[[LiveContext], None]


class Schedule:
    """Timed actions done to the fleet while :meth:`LiveRun.watch` runs (a fault run's kills and
    restarts, a test's commands): each is noted in the run's log when it is done."""

    def __init__(self, actions: list[Action], ctx: LiveContext, say: Callable[[str], None]) -> None:
        self.pending = sorted(actions, key=lambda a: a.at)
        self.ctx, self.say = ctx, say

    def __call__(self, elapsed: float) -> float | None:
        """Do what is due at ``elapsed`` s of the watch; the seconds until the next (None: none left)."""
        while self.pending and elapsed >= self.pending[0].at:
            action = self.pending.pop(0)
            self.ctx.note(action.name)
            self.say(f"[chaos] t+{action.at:.1f} s: {action.name}")
            action.do(self.ctx)
        return self.pending[0].at - elapsed if self.pending else None


@dataclass
class DemoResult:
    code: int
    run_id: str = ""
    db_url: str = ""
    task: SendResult | None = None
    estop: SendResult | None = None
    summary: dict[str, Any] | None = None
    crashed: dict[str, int] = field(default_factory=dict)
    log: list[tuple[float, str]] = field(default_factory=list)  # (lab time, action) of the run
    t_task: float = 0.0


def run_demo(opts: DemoOptions, out: RichConsole) -> DemoResult:
    """``lab demo`` and ``lab chaos``: the fleet the run needs (:func:`fleet_for`), the run
    observed (:class:`LiveRun`: start, task, live table, e-stop, stop) and summarized from the
    recorder's database with its figures (:func:`summarize_run`)."""
    return run_live(opts, load_scenario(opts.scenario), out, figures=True)


def run_live(opts: DemoOptions, sc: Any, out: RichConsole, actions: list[Action] | None = None,
             figures: bool = False) -> DemoResult:
    """Scenario ``sc``'s formation task on a fleet of its own, from start to summary, ``actions``
    done on their schedule (``lab compare``'s commands, a live sweep's run; the fault harness,
    which also acts between start and task, composes :class:`LiveRun` itself)."""
    fleet = fleet_for(opts, sc, say_to(out))
    result = DemoResult(code=1, run_id=fleet.run_id)
    with LiveRun(opts, sc, fleet, out, result) as run:
        run.start()
        ctx = run.send_task()
        run.watch(opts.duration, Schedule(list(actions or []), ctx, run.say))
        run.estop()
    return summarize_run(opts, fleet, out, result, figures=figures)


def say_to(out: RichConsole) -> Callable[[str], None]:
    """A line printed to ``out`` as given (no markup, no highlighting)."""
    return lambda s: out.print(s, highlight=False, markup=False, soft_wrap=True)


def fleet_for(opts: DemoOptions, sc: Any, say: Callable[[str], None]) -> Fleet:
    """The fleet of the run, configured (not started): every option checked first."""
    ids = [r.id for r in sc.robots]
    env = dict(opts.extra_env)
    if opts.faults:
        faults_from_env({"LAB_FAULTS": opts.faults})  # a bad spec is refused before anything starts
        env["LAB_FAULTS"] = opts.faults
    for name, value in (("LAB_CAMERA", opts.camera), ("LAB_LINK", opts.link),
                        ("LAB_ROBOTS_PER_PROCESS", None if opts.per_process is None else str(opts.per_process))):
        if value is not None:
            env[name] = value
    if opts.port_listen:
        if not opts.port:
            raise ConfigError("extra router endpoints need a fixed --port")
        env["LAB_ROUTER_LISTEN"] = ",".join((f"tcp/127.0.0.1:{opts.port}", *opts.port_listen))
    lopts = LaunchOptions(robots=opts.robots or format_id_ranges(ids), scenario=opts.scenario, port=opts.port,
                          rerun=opts.rerun, recordings=opts.recordings, echo_logs=False, extra_env=env,
                          secure=opts.secure, only=opts.only, profiles=opts.profiles)
    return Fleet(lopts, out=say)


class LiveRun:
    """One run of a scenario's formation task on a live fleet, step by step — :meth:`start`,
    :meth:`send_task`, :meth:`watch`, :meth:`estop` — what happened in ``result``. Leaving the
    ``with`` block closes the console and stops the fleet on every path; a launch or
    configuration error is said and ends the run there (``result`` tells how far it came)."""

    def __init__(self, opts: DemoOptions, sc: Any, fleet: Fleet, out: RichConsole, result: DemoResult) -> None:
        self.opts, self.sc, self.fleet, self.out, self.result = opts, sc, fleet, out, result
        self.say = say_to(out)
        self.lab: Lab | None = None
        self.monitor: StatusMonitor | None = None
        self.ctx: LiveContext | None = None

    def __enter__(self) -> LiveRun:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: object) -> bool:
        try:
            if isinstance(exc, (LaunchError, ConfigError)):
                self.say(f"[demo] {exc}")
            if self.monitor is not None:
                self.monitor.close()
            if self.lab is not None:
                self.lab.close()
        finally:
            self.fleet.stop()
            self.result.crashed = dict(self.fleet.crashed)
        return isinstance(exc, (LaunchError, ConfigError))

    def start(self) -> None:
        """The fleet up and live, and a console on its bus."""
        self.fleet.start()
        settings = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{self.fleet.port}",),
                               fleet=self.fleet.opts.fleet)
        if self.opts.secure:
            settings = settings.with_identity("console")
        faults = faults_from_env({"LAB_FAULTS": self.opts.faults})  # the console's own receive side (ack loss)
        self.lab = Lab(settings, console=Console(settings, sender="demo", faults=faults))
        self.monitor = StatusMonitor(self.lab.console.session, self.fleet.opts.fleet, self.lab.console.clock)

    def send_task(self) -> LiveContext:
        """Once the camera sees every robot: the scenario's task, acked by every robot."""
        assert self.lab is not None and self.monitor is not None, "start() first"
        lab, sc, result = self.lab, self.sc, self.result
        ids = [r.id for r in sc.robots]
        try:
            frame = lab.poses(timeout=15.0, robots=ids)
        except LabError:
            raise LaunchError(f"the camera did not see every robot {ids} within 15 s") from None
        self.say(f"[demo] camera sees robots {sorted(p.id for p in frame.poses)} (frame {frame.frame}); "
                 f"sending the formation task of {sc.name}")
        lab.console.wait_for_robots(ids, timeout=5.0)
        result.t_task = lab.console.clock.now()
        t0 = result.t_task + self.opts.start_in  # the formation's reference starts here (s = 0), for everyone
        # the task must get through: under the fault runs' 30 % command + 30 % ack loss one attempt
        # fails 51 % of the time, so 4 attempts (the console's default) leave a robot unacked in
        # 0.51^4 = 7 % of runs per robot; 11 attempts (6.6 s at most) in 0.06 %
        try:
            result.task = lab.scenario_task(sc, t0, retries=TASK_RETRIES)
        except LabError as exc:
            result.task = exc.result if isinstance(exc.result, SendResult) else None
            raise LaunchError(f"task not acked by every robot: {exc}") from None
        finally:
            if result.task is not None:
                show(self.out, ack_table(result.task, f"formation ({sc.reference.kind})"))
        self.ctx = LiveContext(self.fleet, lab.console, self.monitor, result.t_task, result.log, sc, t0)
        return self.ctx

    def watch(self, duration: float, on_tick: Callable[[float], float | None] | None = None) -> None:
        """``duration`` s of the run: the live table (twice a second), a service that exits is the
        end of the run; ``on_tick(elapsed)`` (a :class:`Schedule`) is called every turn and says how
        soon it wants the next. The run lasts until every action of the schedule was done, past
        ``duration`` where one came late (a restart that waits for its process to go live takes
        seconds of a loaded machine): an action never done would be a fault never injected."""
        assert self.monitor is not None, "start() first"
        t_start = time.monotonic()
        t_end = t_start + duration
        with Live(console=self.out, refresh_per_second=2, transient=False, auto_refresh=False,
                  redirect_stdout=False) as live:
            while True:
                due = on_tick(time.monotonic() - t_start) if on_tick is not None else None
                remaining = t_end - time.monotonic()
                if remaining <= 0 and due is None:
                    break
                if self.fleet.check():  # a service exited that no action stopped
                    raise LaunchError("a service exited during the run")
                st = self.monitor.snapshot()
                if self.opts.live:
                    rate = "-" if st.pose_rate is None else f"{st.pose_rate:.1f}"
                    live.update(Group(f"run {self.fleet.run_id} — {max(0.0, remaining):4.0f} s left — camera {rate} Hz",
                                      *fit([robots_table(st), services_table(st.services)], self.out.width)),
                                refresh=True)
                step = min(0.5, max(0.0, t_end - time.monotonic()) if due is None else max(0.0, due))
                time.sleep(step)  # the table's refresh period, or until the next action is due

    def estop(self) -> None:
        """E-stop every robot (the run's end), the acks shown."""
        assert self.lab is not None, "start() first"
        try:
            self.result.estop = self.lab.estop()
        except LabError as exc:
            self.result.estop = exc.result if isinstance(exc.result, SendResult) else None
            self.say(f"[demo] {exc}")
        if self.result.estop is not None:
            show(self.out, ack_table(self.result.estop, "e-stop"))


def summarize_run(opts: DemoOptions, fleet: Fleet, out: RichConsole, result: DemoResult,
                  figures: bool = True) -> DemoResult:
    """The run from the recorder's database: the summary tables, ``summary.json``, the figures
    (``figures``: a fault run reads the database only), and the exit code (task and e-stop acked,
    nothing crashed, no pose frame lost)."""
    lopts = fleet.opts
    rs = RecordingSettings(lopts.rerun if lopts.rerun in ("save", "connect", "spawn", "off") else "off",  # type: ignore[arg-type]
                           fleet.run_id, opts.recordings)
    result.db_url = resolve_url(None, rs, {**os.environ, **opts.extra_env})
    if result.task is None:
        return result
    engine = db.connect(result.db_url, create=False)
    run = load_run(engine, fleet.run_id)
    summary = summarize(engine, run, min(opts.settle, opts.duration / 2))
    if result.estop is not None and result.estop.latency and not result.estop.missing:
        summary["estop_ms"] = max(result.estop.latency.values()) * 1e3
    summary["task_ack_ms"] = {str(r): v * 1e3 for r, v in result.task.latency.items()}
    result.summary = summary
    show(out, *summary_tables(summary))
    run_dir = opts.recordings / fleet.run_id
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    out.print(f"recording: {run_dir}/  (open with: rerun {run_dir}/)", highlight=False)
    out.print(f"database:  {result.db_url}  (lab report {fleet.run_id}; lab export {fleet.run_id} --csv DIR)",
              highlight=False)
    out.print(f"summary:   {run_dir / 'summary.json'}", highlight=False)
    if run.robots and figures:
        from mechalab.services.console.fleet_figures import write_fleet_figures
        from mechalab.services.console.fleet_run import fleet_record

        try:
            files = write_fleet_figures(fleet_record(engine, run), run_dir / "report")
            out.print(f"figures:   {run_dir / 'report'}/ ({', '.join(f.name for f in files)})", highlight=False)
        except ConfigError as exc:
            out.print(f"figures:   none ({exc})", highlight=False)
    summary["actions"] = [[round(t - result.t_task, 3), what] for t, what in result.log]
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    ok = (result.task.ok and result.estop is not None and result.estop.ok
          and not result.crashed and summary["frames_lost"] == 0)
    result.code = 0 if ok else 1
    engine.dispose()
    return result
