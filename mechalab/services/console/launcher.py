"""``lab up``: the fleet of ``compose.yaml`` as local processes.

Starts the router, waits until it accepts connections, starts every other service with the
command and environment of ``compose.yaml`` (interpolated with loopback endpoints, a shared run id
and epoch), waits until each one's liveliness token appears, prefixes and keeps its log lines, and
stops them all within a bounded time (SIGTERM, then SIGKILL of each process group), leaving no
process behind.  A service that exits on its own is reported with its exit status and last lines.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import socket
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, all_credentials, close_session, open_session
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.keys import format_id_ranges, parse_id_ranges
from mechalab.protocol.node import STACKS_HEADER, STACKS_SIGNAL
from mechalab.protocol.priority import hold_startup, startup_env
from mechalab.protocol.recording import new_run_id
from mechalab.services.console.compose import COMPOSE_FILE, ServiceSpec, load_compose, local_command
from mechalab.services.console.kernels import KERNEL_WARMERS, warm_packages

if TYPE_CHECKING:
    from mechalab.protocol.scenario import ScenarioKind

__all__ = ["Fleet", "LaunchError", "LaunchOptions", "free_port"]

ROUTER = "router"
RERUN_WRITER = "rerun"  # the service that writes the recordings (none with --rerun off)
ROBOTS = "robots"  # the compose service of a fleet's robots: run as one process or several (Fleet._robot_processes)


class LaunchError(RuntimeError):
    """A service failed to start or become live."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _describe_status(code: int | None) -> str:
    if code is None:
        return "running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


@dataclass
class LaunchOptions:
    robots: int | str = 4  # a count (1..N) or a range spec "1-4,7"
    scenario: Path | None = None
    port: int = 7447  # router port; 0 picks a free one
    fleet: str = "lab"
    run_id: str | None = None
    only: tuple[str, ...] = ()  # services to run (router always); empty = all of the active profiles
    without: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ()  # compose's profiles to activate (e.g. "rigs"); a service named in only runs anyway
    time_scale: float = 1.0
    rerun: str = "save"
    recordings: Path = Path("recordings")
    ready_timeout: float = 30.0  # [s] per fleet start
    stop_timeout: float = 5.0  # [s] everything gone within this
    extra_env: dict[str, str] = field(default_factory=dict)
    echo_logs: bool = True
    compose_file: Path = COMPOSE_FILE
    secure: bool = False  # router with usrpwd + access control; every service its identity, a client

    def robot_spec(self) -> str:
        if isinstance(self.robots, int):
            if not 1 <= self.robots <= 254:
                raise ConfigError(f"--robots {self.robots} must be in [1, 254]")
            return f"1-{self.robots}"
        parse_id_ranges(self.robots)  # validates
        return self.robots


@dataclass
class Child:
    spec: ServiceSpec
    proc: subprocess.Popen[str]
    log_path: Path
    lines: deque[str] = field(default_factory=lambda: deque(maxlen=40))
    pump: threading.Thread | None = None
    reported: bool = False
    stacks: threading.Event = field(default_factory=threading.Event)  # its log shows a stack dump
    line_arrived: threading.Condition = field(default_factory=threading.Condition)  # notified per log line

    @property
    def name(self) -> str:
        return self.spec.name


class Fleet:
    """Start, watch and stop the services of one run."""

    def __init__(self, opts: LaunchOptions, out: Callable[[str], None] = print) -> None:
        self.opts = opts
        self.out = out
        self.run_id = opts.run_id or new_run_id()
        self.port = opts.port or free_port()
        self.children: dict[str, Child] = {}
        self.robot_processes: dict[str, tuple[str, tuple[int, ...]]] = {}  # process -> (agents' service, robot ids)
        self.crashed: dict[str, int] = {}
        self.run_dir = opts.recordings / self.run_id
        self.log_dir = self.run_dir / "logs"
        self._session = None
        self.presence: Presence | None = None
        self._lock = threading.Lock()
        self._stopping = False
        self._depends: dict[str, tuple[str, ...]] = {}

    # --- configuration ------------------------------------------------------------------------
    def variables(self) -> dict[str, str]:
        """What ``${...}`` in compose.yaml resolves to for a local run."""
        v = dict(os.environ)
        v.update(
            {
                "LAB_FLEET": self.opts.fleet,
                "LAB_ZENOH_MODE": "peer",
                "LAB_ZENOH_CONNECT": f"tcp/127.0.0.1:{self.port}",
                "LAB_ZENOH_LISTEN": "tcp/127.0.0.1:0",
                "LAB_ROUTER_LISTEN": f"tcp/127.0.0.1:{self.port}",
                "LAB_TIME_SCALE": repr(float(self.opts.time_scale)),
                "LAB_EPOCH": repr(time.time()),
                "LAB_RUN_ID": self.run_id,
                "LAB_RERUN": self.opts.rerun,
                "LAB_RECORDINGS": str(self.opts.recordings.resolve()),
                "LAB_ROBOTS": self.opts.robot_spec(),
                "LAB_SCENARIO": str(self.opts.scenario.resolve()) if self.opts.scenario else "",
                "LAB_DB": os.environ.get("LAB_DB", ""),
                "LAB_FAULTS": os.environ.get("LAB_FAULTS", ""),
                "LAB_CAMERA": os.environ.get("LAB_CAMERA", "rendered"),
                "LAB_LINK": os.environ.get("LAB_LINK", "rs232"),
                "LAB_KERNELS": os.environ.get("LAB_KERNELS", "aot"),
                "LAB_RERUN_VIA": os.environ.get("LAB_RERUN_VIA", "bus"),
                "LAB_ROBOTS_PER_PROCESS": os.environ.get("LAB_ROBOTS_PER_PROCESS", "32"),
                "PYTHONUNBUFFERED": "1",
            }
        )
        # secure: the router applies mechalab/protocol/secure/router.json5 and every session is its client
        # (peers meshing directly would bypass the router's rules); otherwise no router config
        v["LAB_SECURE"] = "1" if self.opts.secure else "0"
        for user, password in all_credentials().items():  # compose.yaml's ${LAB_PW_<USER>}
            v[f"LAB_PW_{user.upper()}"] = password
        if self.opts.secure:
            v["LAB_ZENOH_MODE"] = "client"
        v.update(self.opts.extra_env)
        return v

    def specs(self) -> list[ServiceSpec]:
        """Services to run, router first, dependencies before dependents."""
        all_specs = load_compose(self.opts.compose_file, self._vars)
        if ROUTER not in all_specs:
            raise ConfigError(f"{self.opts.compose_file}: no '{ROUTER}' service")
        unknown = [s for s in (*self.opts.only, *self.opts.without) if s not in all_specs]
        if unknown:
            raise ConfigError(f"unknown service(s) {unknown}; compose.yaml has {sorted(all_specs)}")
        agent_services = self._agent_services()
        foreign = [n for n, s in all_specs.items() if not s.launch]
        asked = [n for n in self.opts.only if n in foreign] + [
            p for p in self.opts.profiles if any(p in all_specs[n].profiles for n in foreign)]
        if asked:
            raise ConfigError(f"{asked[0]}: the Dask cluster of sweeps on a cluster, not a lab service: lab sweep "
                              "starts a local one (--workers N); docker compose --profile sweep up runs it in "
                              "containers (lab sweep --scheduler tcp://127.0.0.1:8786)")
        agents = agent_services | set(foreign)  # never started as they are by lab up
        named = [s for s in self.opts.only if s in agent_services]
        if named:
            raise ConfigError(f"{named[0]} runs the robots of a {named[0]} scenario, one process each: "
                              "pass --scenario (it replaces 'robots')")
        known = {p for s in all_specs.values() for p in s.profiles}
        bad = [p for p in self.opts.profiles if p not in known]
        if bad:
            raise ConfigError(f"unknown profile(s) {bad}; compose.yaml has {sorted(known) or 'none'}")

        def active(s: ServiceSpec) -> bool:  # compose's rule: no profiles, or one of them asked for
            return not s.profiles or any(p in self.opts.profiles for p in s.profiles)

        def wanted(n: str) -> bool:  # a dependency: not left out, and the writer only if there is a recording
            return n not in agents and n not in self.opts.without and not (
                n == RERUN_WRITER and self._vars.get("LAB_RERUN") == "off")

        chosen = [n for n, s in all_specs.items() if n == ROUTER or (wanted(n) and (
            n in self.opts.only if self.opts.only else active(s)))]
        ordered: list[str] = []

        def visit(n: str, path: tuple[str, ...]) -> None:
            if n in ordered:
                return
            if n in path:
                raise ConfigError(f"compose.yaml: dependency cycle {' -> '.join((*path, n))}")
            for d in all_specs[n].depends_on:  # compose's rule: a service's dependencies start with it
                if d in all_specs and (d in chosen or wanted(d)):
                    visit(d, (*path, n))
            ordered.append(n)

        for n in chosen:
            visit(n, ())
        self.robot_processes = {}
        out: list[ServiceSpec] = []
        for n in ordered:
            out.extend(self._robot_processes(all_specs) if n == ROBOTS else [all_specs[n]])
        return out

    def _agent_services(self) -> set[str]:
        from mechalab.protocol.scenario import SCENARIO_KINDS

        return {k.agent_service for k in SCENARIO_KINDS.values() if k.agent_service}

    def _robot_processes(self, all_specs: dict[str, ServiceSpec]) -> list[ServiceSpec]:
        """The ``robots`` service as the processes that run it — this launcher is the fleet's one
        supervisor: a fleet's robots LAB_ROBOTS_PER_PROCESS a process (``robots``, or ``robots-1``,
        ``robots-2``, ... each the compose service with its own LAB_ROBOTS: one GIL per group); a
        manipulator swarm's, the kind's agent service once per member (``manipulator-<id>``, its
        LAB_ROBOT).  Records what each hosts in :attr:`robot_processes`."""
        kind = self._kind()
        if kind is not None and kind.agent_service is not None:
            assert self.opts.scenario is not None
            svc = kind.agent_service
            ids = [r.id for r in kind.load(self.opts.scenario).robots]
            out = [dataclasses.replace(load_compose(self.opts.compose_file, {**self._vars, "LAB_ROBOT": str(r)})[svc],
                                       name=f"{svc}-{r}") for r in ids]
            self.robot_processes = {s.name: (svc, (r,)) for s, r in zip(out, ids, strict=True)}
            return out
        ids = parse_id_ranges(self.opts.robot_spec())
        per = self.per_process()
        chunks = [ids[k:k + per] for k in range(0, len(ids), per)]
        if len(chunks) == 1:
            out = [all_specs[ROBOTS]]
        else:
            out = [dataclasses.replace(load_compose(self.opts.compose_file,
                                                    {**self._vars, "LAB_ROBOTS": format_id_ranges(c)})[ROBOTS],
                                       name=f"{ROBOTS}-{k + 1}") for k, c in enumerate(chunks)]
        self.robot_processes = {s.name: ("robot_agent", tuple(c)) for s, c in zip(out, chunks, strict=True)}
        return out

    def per_process(self) -> int:
        """Robots one process hosts (LAB_ROBOTS_PER_PROCESS, default 32)."""
        raw = self._vars.get("LAB_ROBOTS_PER_PROCESS", "") or "32"
        try:
            per = int(raw)
        except ValueError:
            per = 0
        if per < 1:
            raise ConfigError(f"LAB_ROBOTS_PER_PROCESS={raw!r} must be an integer >= 1")
        return per

    def process_of(self, robot: int) -> Child:
        """The process that runs robot ``robot``."""
        (name,) = [n for n, (_, ids) in self.robot_processes.items() if robot in ids]
        return self.children[name]

    # --- start ----------------------------------------------------------------------------------
    def start(self) -> None:
        self._vars = self.variables()
        specs = self.specs()
        self._depends = {s.name: s.depends_on for s in specs}
        self.log_dir.mkdir(parents=True, exist_ok=True)
        prepared = self._ensure_calibration(specs)
        prepared = self._ensure_kernels(specs) or prepared
        if prepared:  # the lab clock starts with the services, not before
            self._vars = self.variables()
            specs = self.specs()
        try:
            self._spawn(specs[0])
            self._wait_port(specs[0])
            for spec in specs[1:]:
                self._spawn(spec)
            settings = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{self.port}",), fleet=self.opts.fleet)
            if self.opts.secure:  # the launcher only watches liveliness: a guest
                settings = settings.with_identity("guest")
            self._session = open_session(settings)
            self.presence = Presence(self._session, keys.alive(self.opts.fleet, "*", "*"),
                                     on_change=self._on_presence)
            self._wait_live([s.name for s in specs])
        except BaseException:
            self.stop()
            raise

    def _spawn(self, spec: ServiceSpec) -> None:
        env = dict(self._vars)
        env.update(spec.environment)
        env.update(startup_env(env))  # it starts behind the running fleet, then takes its own priority
        cmd = local_command(spec)
        log_path = self.log_dir / f"{spec.name}.log"
        proc = subprocess.Popen(
            cmd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,  # its own process group: we stop the whole group
        )
        hold_startup(proc.pid, env)
        child = Child(spec, proc, log_path)
        child.pump = threading.Thread(target=self._pump, args=(child,), name=f"log-{spec.name}", daemon=True)
        child.pump.start()
        self.children[spec.name] = child
        self.out(f"[lab] started {spec.name} (pid {proc.pid}): {' '.join(spec.command)}")

    def _pump(self, child: Child) -> None:
        stream: IO[str] | None = child.proc.stdout
        assert stream is not None
        with child.log_path.open("a") as f:
            for line in stream:
                line = line.rstrip("\n")
                child.lines.append(line)
                f.write(line + "\n")
                f.flush()
                if line.startswith(STACKS_HEADER):
                    child.stacks.set()
                with child.line_arrived:
                    child.line_arrived.notify_all()
                if self.opts.echo_logs:
                    self.out(f"[{child.name}] {line}")

    def _wait_port(self, spec: ServiceSpec) -> None:
        """Readiness probe of the router: its TCP port accepts a connection."""
        child = self.children[spec.name]
        deadline = time.monotonic() + self.opts.ready_timeout
        delay = 0.01
        while time.monotonic() < deadline:
            if child.proc.poll() is not None:
                raise LaunchError(self._crash_text(child))
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(delay)  # probe back-off, not synchronisation: the port is the signal
                delay = min(delay * 2, 0.2)
        raise LaunchError(f"router did not listen on 127.0.0.1:{self.port} within {self.opts.ready_timeout} s")

    def _ensure_calibration(self, specs: list[ServiceSpec]) -> bool:
        """Calibrate the camera here, once per machine, before a rendered-camera localizer starts:
        calibrating inside it (15-30 s on a loaded 2-core machine) would outlast the wait for it."""
        if self._vars.get("LAB_CAMERA", "rendered") != "rendered" or not any(s.name == "localizer" for s in specs):
            return False
        from mechalab.services.localizer.calibration import calibration_path, load_or_calibrate

        path = calibration_path(self._vars)
        if path.is_file():
            return False
        self.out(f"[lab] calibrating the camera from rendered checkerboards (once, cached in {path}) ...")
        load_or_calibrate(path)
        return True

    def _ensure_kernels(self, specs: list[ServiceSpec]) -> bool:
        """Compile the robots', the swarm's and the pkm's numba kernels here and build their ahead-of-time
        extensions (what the services run), one process a package and at once, when they may be
        stale (a fresh checkout, changed sources: see :func:`kernel_stamp`) — compiled inside the
        services (~12 s and ~21 s of CPU on a 2-core VM, beside the rest of the fleet starting)
        they outlasted the wait for the services to go live."""
        names = {s.name for s in specs if s.name not in self.robot_processes}
        names |= {"manipulator" if pkg == "manipulator" else ROBOTS for pkg, _ in self.robot_processes.values()}
        todo = [(svc, pkg) for svc, pkg in KERNEL_WARMERS.items() if svc in names]
        failed, took = warm_packages([pkg for _, pkg in todo])
        if failed:
            raise LaunchError("; ".join(failed))
        if took > 3.0:
            self.out(f"[lab] compiled the kernels of {', '.join(s for s, _ in todo)} in {took:.0f} s "
                     "(once: numba's cache and the services' ahead-of-time extensions)")
        return took > 3.0

    def _live_services(self) -> set[str]:
        assert self.presence is not None
        return {keys.parse_alive(k)[0] for k in self.presence.alive()}

    def _wait_live(self, names: list[str]) -> None:
        """Until every process of ``names`` is live: a service's liveliness token, and for the
        processes that run robots every robot's own (a robot is live when its agent is)."""
        assert self.presence is not None
        deadline = time.monotonic() + self.opts.ready_timeout
        services = {n for n in names if n not in self.robot_processes}
        robots = {keys.alive(self.opts.fleet, svc, str(i)) for n in names if n in self.robot_processes
                  for svc, ids in [self.robot_processes[n]] for i in ids}
        # and a fleet's host process itself (its token, instance its ids, comes after its robots')
        robots |= {keys.alive(self.opts.fleet, ROBOTS, format_id_ranges(list(ids), "_")) for n in names
                   if n in self.robot_processes for svc, ids in [self.robot_processes[n]] if svc == "robot_agent"}

        def missing(alive: set[str]) -> tuple[set[str], set[str]]:
            return services - {keys.parse_alive(k)[0] for k in alive}, robots - alive

        while True:
            ms, mr = missing(self.presence.alive())
            if not ms and not mr:
                break
            for n in names:
                if self.children[n].proc.poll() is not None:
                    raise LaunchError(self._crash_text(self.children[n]))
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                detail = "; ".join(f"{n}: {_describe_status(self.children[n].proc.poll())}" for n in sorted(ms))
                if mr:
                    detail += ("; " if detail else "") + ", ".join(
                        sorted(f"{svc} {inst}" for svc, inst in map(keys.parse_alive, mr))) + " not live"
                raise LaunchError(f"not live after {self.opts.ready_timeout:.0f} s: {detail}")
            # until all are live, or a quarter second to look for a process that died
            self.presence.wait_until(lambda alive: not any(missing(alive)), min(remaining, 0.25))
        self.out(f"[lab] all {len(names)} services live (run {self.run_id}, router tcp/127.0.0.1:{self.port})")

    def _kind(self) -> ScenarioKind | None:
        if self.opts.scenario is None:
            return None
        from mechalab.protocol.scenario import scenario_kind

        return scenario_kind(self.opts.scenario)

    def _manipulator_ids(self) -> list[int] | None:
        """The swarm's ids when the scenario's robots are agents of their own (None otherwise)."""
        kind = self._kind()
        if kind is None or kind.agent_service is None:
            return None
        assert self.opts.scenario is not None
        return [r.id for r in kind.load(self.opts.scenario).robots]

    def _on_presence(self, key: str, up: bool) -> None:
        if not up and not self._stopping:
            self.out(f"[lab] liveliness lost: {key}")

    # --- watch ----------------------------------------------------------------------------------
    def _crash_text(self, child: Child) -> str:
        last = "\n    ".join(list(child.lines)[-10:]) or "(no output)"
        return (f"service {child.name} (pid {child.proc.pid}) {_describe_status(child.proc.poll())}; "
                f"last lines:\n    {last}")

    def check(self) -> list[str]:
        """Report services that exited on their own since the last call."""
        out = []
        for child in self.children.values():
            code = child.proc.poll()
            if code is not None and not child.reported and not self._stopping:
                child.reported = True
                self.crashed[child.name] = code
                if child.pump is not None:
                    child.pump.join(timeout=1.0)  # let its last lines arrive
                text = self._crash_text(child)
                self.out(f"[lab] {text}")
                out.append(text)
        return out

    def run(self, duration: float | None, stop: threading.Event) -> None:
        """Watch the fleet until ``duration`` wall seconds passed or ``stop`` is set."""
        deadline = None if duration is None else time.monotonic() + duration
        while not stop.is_set():
            self.check()
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return
            stop.wait(0.2 if remaining is None else min(0.2, remaining))

    # --- process control (fault injection) ---------------------------------------------------------
    def kill(self, name: str, sig: signal.Signals = signal.SIGKILL) -> int | None:
        """Signal service ``name``'s process group and wait for it; its exit is expected, not a crash."""
        child = self.children[name]
        child.reported = True
        _signal_group(child.proc, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.proc.wait(timeout=self.opts.stop_timeout)
        if child.pump is not None:
            child.pump.join(timeout=1.0)
        if child.proc.stdout is not None:
            child.proc.stdout.close()
        return child.proc.returncode

    def restart(self, name: str, wait_live: bool = True) -> None:
        """Start service ``name`` again (after :meth:`kill` or a crash), with its own command and env."""
        child = self.children[name]
        if child.proc.poll() is None:
            self.kill(name, signal.SIGTERM)
        self.crashed.pop(name, None)
        if wait_live:  # the old process's token outlives a kill -9 by up to a lease: not the new one's
            self._wait_gone(name)
        self._spawn(child.spec)
        if wait_live:
            self._wait_live([name])

    def _wait_gone(self, name: str) -> None:
        """Until no liveliness token of service ``name`` is seen (a killed process's lingers until
        the router notices the lost session: the 1 s lease and its notice)."""
        assert self.presence is not None
        if not self.presence.wait_until(lambda alive: name not in {keys.parse_alive(k)[0] for k in alive},
                                        self.opts.ready_timeout):
            raise LaunchError(f"{name}: the old process's liveliness token still seen after "
                              f"{self.opts.ready_timeout:.0f} s")

    def spawn_extra(self, name: str, like: str, command: list[str], env: dict[str, str] | None = None) -> None:
        """Start one more process under ``name`` with the environment of service ``like`` (e.g. one
        robot agent restarted on its own after its process was killed), updated with ``env``."""
        base = self.children[like].spec
        self._spawn(ServiceSpec(name, tuple(command), {**base.environment, **(env or {})}, ()))

    def pids(self) -> dict[str, int]:
        return {n: c.proc.pid for n, c in self.children.items()}

    # --- stop -----------------------------------------------------------------------------------
    def stop(self) -> dict[str, int | None]:
        """SIGTERM everything (services first, router last), SIGKILL what is left at the deadline."""
        with self._lock:
            if self._stopping:
                return {n: c.proc.returncode for n, c in self.children.items()}
            self._stopping = True
        t_end = time.monotonic() + self.opts.stop_timeout
        if self.presence is not None:
            self.presence.undeclare()
        if self._session is not None:
            close_session(self._session, timeout=1.0)
        waves = self._stop_waves()
        router = self.children.get(ROUTER)
        services = [w for w in waves if router is None or router not in w]
        budget = t_end - 1.5 - time.monotonic()
        for k, wave in enumerate(services):  # dependents first: the Rerun writer gets their last batches
            for c in wave:
                _signal_group(c.proc, signal.SIGTERM)
            _wait_all(wave, t_end - 1.5 - budget * (len(services) - 1 - k) / len(services))
        if router is not None:
            _signal_group(router.proc, signal.SIGTERM)
            _wait_all([router], t_end - 0.5)
        leftovers = [c for c in self.children.values() if c.proc.poll() is None]
        self._ask_for_stacks(leftovers)
        for c in self.children.values():  # the whole group: helpers a service may have started
            _signal_group(c.proc, signal.SIGKILL)
        _wait_all(leftovers, t_end + 1.0)
        for c in leftovers:
            where = f"its threads' stacks are in {c.log_path}" if c.stacks.is_set() else "it printed no stacks"
            self.out(f"[lab] {c.name} did not stop on SIGTERM ({where}); killed")
        for c in self.children.values():
            if c.pump is not None:
                c.pump.join(timeout=1.0)
            if c.proc.stdout is not None:
                c.proc.stdout.close()
        return {n: c.proc.returncode for n, c in self.children.items()}

    def _stop_waves(self) -> list[list[Child]]:
        """The children in the order compose stops them: each wave the ones nothing left running
        depends on (``depends_on``), the router last; a cycle stops all that is left at once."""
        left = set(self.children)
        waves: list[list[Child]] = []
        while left:
            needed = {d for n in left for d in self._depends.get(n, ()) if d in left and d != n}
            wave = sorted(n for n in left if n not in needed) or sorted(left)
            waves.append([self.children[n] for n in wave])
            left -= set(wave)
        return waves

    def _ask_for_stacks(self, children: list[Child], timeout: float = 1.5, quiet: float = 0.2) -> None:
        """Before a hung service is killed: have it print where every thread is (STACKS_SIGNAL, see
        ``setup_logging``). faulthandler writes the dump line by line from its signal handler, and
        has no end marker: wait until the log shows the dump and then has been ``quiet`` for a
        while, all within ``timeout`` (a diagnosis on the way to a SIGKILL: it may come cut short
        on a stalled machine, it cannot hold the stop up)."""
        for c in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(c.proc.pid, STACKS_SIGNAL)
        deadline = time.monotonic() + timeout
        for c in children:
            if c.pump is None or not c.stacks.wait(max(0.0, deadline - time.monotonic())):
                continue
            with c.line_arrived:  # until no line came for ``quiet``: nothing marks a dump's end
                while (left := deadline - time.monotonic()) > 0 and c.line_arrived.wait(min(quiet, left)):
                    pass


def _signal_group(proc: subprocess.Popen[str], sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


def _wait_all(children: list[Child], until: float) -> None:
    for c in children:
        remaining = until - time.monotonic()
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, remaining))

