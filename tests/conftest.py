"""Shared fixtures: a router on a free port, and child processes that tests always stop."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

REPO = Path(__file__).resolve().parents[1]

# Property tests, two ways (LAB_HYPOTHESIS): ``explore`` (default, `make test`) draws fresh examples
# each run and replays earlier failures from .hypothesis/; ``gate`` (CI, .ci/run) is derandomized —
# the same examples every run, so a CI verdict is about the change and not about the draw. A
# failure found while exploring is pinned with @example in the test. No deadline and no too-slow
# health check in either: both time an example on the wall clock, and the offline tests run at
# SCHED_IDLE beside the live ones (tests/suite.py), getting only the CPU the fleets leave.
_UNTIMED = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow], "print_blob": True}
settings.register_profile("explore", **_UNTIMED)
settings.register_profile("gate", derandomize=True, database=None, **_UNTIMED)
settings.load_profile(os.environ.get("LAB_HYPOTHESIS", "explore"))


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def pytest_configure(config: pytest.Config) -> None:
    # SIGTERM (a CI's timeout, ``kill``) stops the run as Ctrl-C does: the fixtures' teardowns run
    # and stop the fleets, whose services (sessions of their own) would otherwise outlive it
    signal.signal(signal.SIGTERM, _interrupt)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The live tests that run no compiled kernel first (marked ``kernel_free``): ``tests/suite.py``
    compiles the kernels beside them."""
    items.sort(key=lambda item: item.get_closest_marker("kernel_free") is None)  # stable: file order kept


_kernels_warm: set[str] = set()
# the live tests that run the pkm's or the swarm's kernels outside a launcher (which waits for the
# kernels a fleet needs by itself: their locks): in-process, the benchmarks' and the examples'
_EVERY_KERNEL = ("tests/pkm/", "tests/manipulator/", "tests/test_benches.py", "tests/test_examples.py",
                 "tests/faults/test_swarm_faults.py")


@pytest.hookimpl(hookwrapper=True, tryfirst=True)  # outside pytest-timeout's: waiting is not the test's time
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """A live test that may run compiled kernels starts once they are warm: it waits for the warm-up
    beside it (the kernels' locks: the robots', and every package's for the tests above), or warms
    them itself (``pytest -m live`` on a fresh checkout)."""
    if item.get_closest_marker("live") and not item.get_closest_marker("kernel_free"):
        from mechalab.services.console.kernels import KERNEL_WARMERS, warm_packages

        path = item.path.resolve().relative_to(REPO).as_posix()
        need = set(KERNEL_WARMERS.values()) if path.startswith(_EVERY_KERNEL) else {"robot_agent"}
        if need - _kernels_warm:
            t0 = time.monotonic()
            failed, _ = warm_packages(sorted(need - _kernels_warm))
            if not failed:  # a failure is the launcher's to report, in the test that meets it
                _kernels_warm.update(need)
            if (waited := time.monotonic() - t0) > 1.0:  # in the log: what the warm-up beside still cost
                reporter = item.config.pluginmanager.get_plugin("terminalreporter")
                if reporter is not None:
                    reporter.write_line(f"[kernels] {item.nodeid} waited {waited:.0f} s for {', '.join(sorted(need))}")
    yield


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, proc: subprocess.Popen[bytes] | None = None, timeout: float = 15.0) -> None:
    """Readiness probe: returns once 127.0.0.1:port accepts a TCP connection."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"process exited with {proc.returncode} before listening on {port}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.02)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


class Procs:
    """Child processes of one test; all are stopped (their process groups killed) at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, args: list[str], env: dict[str, str] | None = None, **kw) -> subprocess.Popen[bytes]:  # noqa: ANN003
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env.setdefault("LAB_RERUN", "off")
        p = subprocess.Popen(args, env=full_env, start_new_session=True, cwd=kw.pop("cwd", REPO), **kw)
        self.procs.append(p)
        return p

    def python(self, *args: str, env: dict[str, str] | None = None, **kw) -> subprocess.Popen[bytes]:  # noqa: ANN003
        return self.start([sys.executable, *args], env=env, **kw)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 5
        for p in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.fixture(scope="session", autouse=True)
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One camera-calibration cache per test session, for the tests and every localizer they start
    (the first to need it computes it from rendered checkerboards, ~7 s)."""
    d = tmp_path_factory.mktemp("calibration")
    old = os.environ.get("LAB_CALIBRATION_DIR")
    os.environ["LAB_CALIBRATION_DIR"] = str(d)
    try:
        yield d
    finally:
        if old is None:
            os.environ.pop("LAB_CALIBRATION_DIR", None)
        else:
            os.environ["LAB_CALIBRATION_DIR"] = old


@pytest.fixture
def procs() -> Iterator[Procs]:
    ps = Procs()
    try:
        yield ps
    finally:
        ps.stop_all()


@dataclass
class Router:
    port: int
    proc: subprocess.Popen[bytes]
    fleet: str

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def env(self, **extra: str) -> dict[str, str]:
        env = {"LAB_ZENOH_CONNECT": self.endpoint, "LAB_ZENOH_LISTEN": "tcp/127.0.0.1:0",
               "LAB_FLEET": self.fleet, "LAB_RERUN": "off"}
        env.update(extra)
        return env


def start_router(procs: Procs, port: int | None = None, fleet: str | None = None, **env: str) -> Router:
    port = port or free_port()
    fleet = fleet or f"t{uuid.uuid4().hex[:8]}"
    p = procs.python("-m", "mechalab.protocol.router",
                     env={"LAB_ROUTER_LISTEN": f"tcp/127.0.0.1:{port}", "LAB_FLEET": fleet, **env},
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_port(port, p)
    return Router(port, p, fleet)


@pytest.fixture
def router(procs: Procs) -> Router:
    return start_router(procs)


# --- no orphans: a process a test started outlives it only as a child of its fixture ------------
SESSION_MARK = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
os.environ["LAB_TEST_SESSION"] = SESSION_MARK  # inherited by every process this session starts


def _orphans(grace: float = 5.0) -> list[str]:
    """Processes of this test session that are no longer this pytest's descendants: started by a
    test and left behind when their parent went (reparented to init). One still exiting gets
    ``grace`` seconds (the launcher's stop timeout) to go."""
    import psutil

    me = psutil.Process()
    mine = {p.pid for p in me.children(recursive=True)} | {me.pid}
    found = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        if p.pid in mine:
            continue
        try:
            if p.environ().get("LAB_TEST_SESSION") == SESSION_MARK:
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    _gone, alive = psutil.wait_procs(found, timeout=grace) if found else ([], [])
    return [f"{p.pid}: {' '.join(p.info['cmdline'] or [])[:160]}" for p in alive]


@pytest.fixture(autouse=True)
def no_orphans(request: pytest.FixtureRequest) -> Iterator[None]:
    """Live tests start processes; any of them still running after its test's fixtures stopped it
    is a defect (it takes CPU from every later test's fleet): the next live test fails naming it."""
    if request.node.get_closest_marker("live") is None:
        yield
        return
    left = _orphans()
    assert not left, f"processes left running by an earlier test: {left}"
    yield
