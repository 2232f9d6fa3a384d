"""CPU priority of a service process: its own (``$LAB_NICE``), and a lower one while it starts.

On a full 2-core machine the camera and the robots' loops go before the rigs and the recorder:
compose.yaml sets ``LAB_NICE`` per service and each service lowers its own priority once
(:func:`apply_priority`; raising niceness needs no privilege, so it works in a container too).

A process that starts beside a running fleet (a restarted robot agent, localizer, recorder)
spends seconds of a core on imports and kernel loads.  At the fleet's priority that time came out
of the running loops: a restarted robot agent's start-up pushed a neighbour's poses past the
180 ms stale limit.  So the launcher starts a service at niceness ``STARTUP_NICE``
(:func:`hold_startup`, on the new process before it has a thread of its own) and the service
takes its own priority back once it is built (:func:`started`, called when it goes live) — only
where a process may lower its niceness again (``CAP_SYS_NICE``, or an ``RLIMIT_NICE`` that
allows it); elsewhere a service starts at its own priority, as before.
"""

from __future__ import annotations

import contextlib
import os
import resource
from collections.abc import Mapping
from pathlib import Path

from mechalab.protocol.errors import ConfigError

__all__ = ["STARTUP_NICE", "apply_priority", "can_renice_to", "hold_startup", "niceness_of_threads", "started",
           "startup_env"]

STARTUP_NICE = 10  # niceness of a starting service: ~1/10 of a running loop's share when contended
_CAP_SYS_NICE = 23
_state = {"niced": False}


def _target(env: Mapping[str, str]) -> int:
    raw = env.get("LAB_NICE", "").strip()
    if not raw:
        return 0
    try:
        n = int(raw)
    except ValueError:
        raise ConfigError(f"LAB_NICE={raw!r}: an integer 0-19") from None
    if not 0 <= n <= 19:
        raise ConfigError(f"LAB_NICE={n}: must be in [0, 19]")
    return n


def can_renice_to(nice: int) -> bool:
    """Whether this process may lower its niceness to ``nice`` (Linux: CAP_SYS_NICE, or
    RLIMIT_NICE ≥ 20 − nice)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:") and int(line.split()[1], 16) >> _CAP_SYS_NICE & 1:
                return True
    except OSError:
        pass
    soft, _hard = resource.getrlimit(resource.RLIMIT_NICE)
    return soft == resource.RLIM_INFINITY or soft >= 20 - nice


def _threads(pid: int | str = "self") -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [0] if pid == "self" else []


def _renice_all(nice: int) -> None:
    """Linux niceness is per thread: set it on every thread of the process (threads made later
    inherit it from the one that makes them)."""
    for tid in _threads():
        with contextlib.suppress(ProcessLookupError):  # a thread that ended since the listing
            os.setpriority(os.PRIO_PROCESS, tid, nice)


def niceness_of_threads(pid: int | None = None) -> dict[int, int]:
    """Each thread's niceness, of this process or of ``pid`` (tests, diagnostics)."""
    out = {}
    for tid in _threads("self" if pid is None else pid):
        with contextlib.suppress(ProcessLookupError):
            out[tid] = os.getpriority(os.PRIO_PROCESS, tid)
    return out


def startup_env(env: Mapping[str, str]) -> dict[str, str]:
    """What a launcher adds to a service's environment so it can start behind the running fleet:
    nothing where it could not take its priority back."""
    base = os.nice(0)
    if env.get("LAB_STARTUP_NICE", "1") == "0" or not can_renice_to(base + _target(env)):
        return {}
    return {"LAB_STARTING": str(base)}  # the niceness to return to, before $LAB_NICE


def hold_startup(pid: int, env: Mapping[str, str]) -> None:
    """Lower a just-started service's priority for its start-up (the launcher calls this right
    after spawning it with :func:`startup_env`: the interpreter has not started a thread yet)."""
    if "LAB_STARTING" in env:
        with contextlib.suppress(ProcessLookupError):  # it failed already: its exit says why
            os.setpriority(os.PRIO_PROCESS, pid, max(int(env["LAB_STARTING"]) + _target(env), STARTUP_NICE))


def started(env: Mapping[str, str] | None = None) -> int:
    """The service is built: every thread to the service's own niceness (``$LAB_NICE`` above
    the launcher's).  Returns the niceness now."""
    env = os.environ if env is None else env
    if "LAB_STARTING" in env and not _state["niced"]:
        _renice_all(min(int(env["LAB_STARTING"]) + _target(env), 19))
        _state["niced"] = True
    return os.nice(0)


def apply_priority(env: Mapping[str, str] | None = None) -> int:
    """Lower this process's priority by ``$LAB_NICE`` (0-19), once; returns the niceness now.
    A service the launcher started behind the fleet (``$LAB_STARTING``) gets it from :func:`started`."""
    env = os.environ if env is None else env
    n = _target(env)
    if n and not _state["niced"] and "LAB_STARTING" not in env:
        os.nice(n)
        _state["niced"] = True
    return os.nice(0)
