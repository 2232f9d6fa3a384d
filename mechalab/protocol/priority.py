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

Niceness is a share, not a precedence: on a loaded 2-core machine (kernel 6.18, EEVDF) the rigs,
the recorder and a `lab` command's import still delayed the camera's frames past their next slot
(0.07–1.1 % of them in 5-minute runs, one run entering STALE 17 times). So the services whose
loops keep the lab's time (``$LAB_RT_PRIORITY`` 1–99: the router, the localizer, the robots)
go under ``SCHED_RR`` once built (:func:`started`; never while starting, when their imports
would come out of the running fleet's time). They sleep between ticks, and the kernel's RT
throttling (``/proc/sys/kernel/sched_rt_runtime_us``) bounds what a runaway loop could take.
Where the process may not (no ``CAP_SYS_NICE``, an ``RLIMIT_RTPRIO`` below the priority) it stays
under the normal scheduler at its niceness and says so (:func:`scheduling`).
"""

from __future__ import annotations

import contextlib
import os
import resource
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TypeVar

from mechalab.protocol.errors import ConfigError

__all__ = ["STARTUP_NICE", "apply_priority", "can_renice_to", "can_run_realtime", "hold_startup",
           "niceness_of_threads", "policy_of_threads", "scheduling", "started", "startup_env"]

STARTUP_NICE = 10  # niceness of a starting service: ~1/10 of a running loop's share when contended
_CAP_SYS_NICE = 23
_state: dict[str, bool | str] = {"niced": False, "sched": "other"}  # "other": SCHED_RR not tried yet


T = TypeVar("T")


def _env_int(env: Mapping[str, str], name: str, hi: int, note: str = "") -> int:
    """``$name`` as an integer in [0, hi]; unset or empty is 0."""
    raw = env.get(name, "").strip()
    if not raw:
        return 0
    try:
        n = int(raw)
    except ValueError:
        raise ConfigError(f"{name}={raw!r}: an integer 0-{hi}{note}") from None
    if not 0 <= n <= hi:
        raise ConfigError(f"{name}={n}: must be in [0, {hi}]{note}")
    return n


def _target(env: Mapping[str, str]) -> int:
    return _env_int(env, "LAB_NICE", 19)


def _rt_target(env: Mapping[str, str]) -> int:
    return _env_int(env, "LAB_RT_PRIORITY", 99, " (0: the normal scheduler)")


def _has_cap_sys_nice() -> bool:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:"):
                return bool(int(line.split()[1], 16) >> _CAP_SYS_NICE & 1)
    except OSError:
        pass
    return False


def can_run_realtime(priority: int) -> bool:
    """Whether this process may put its threads under ``SCHED_RR`` at ``priority`` (Linux:
    CAP_SYS_NICE, or RLIMIT_RTPRIO ≥ priority)."""
    if not hasattr(os, "SCHED_RR"):
        return False
    if _has_cap_sys_nice():
        return True
    soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return soft == resource.RLIM_INFINITY or soft >= priority


def can_renice_to(nice: int) -> bool:
    """Whether this process may lower its niceness to ``nice`` (Linux: CAP_SYS_NICE, or
    RLIMIT_NICE ≥ 20 − nice)."""
    if _has_cap_sys_nice():
        return True
    soft, _hard = resource.getrlimit(resource.RLIMIT_NICE)
    return soft == resource.RLIM_INFINITY or soft >= 20 - nice


def _threads(pid: int | str = "self") -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [0] if pid == "self" else []


def _per_thread(op: Callable[[int], T], pid: int | str = "self") -> dict[int, T]:
    """``op(tid)`` on every thread of the process, skipping one that ended since the listing."""
    out = {}
    for tid in _threads(pid):
        with contextlib.suppress(ProcessLookupError):
            out[tid] = op(tid)
    return out


def _renice_all(nice: int) -> None:
    """Linux niceness is per thread: set it on every thread of the process (threads made later
    inherit it from the one that makes them)."""
    _per_thread(lambda tid: os.setpriority(os.PRIO_PROCESS, tid, nice))


def _realtime_all(priority: int) -> None:
    """``SCHED_RR`` is per thread too: every thread now (threads made later inherit it)."""
    _per_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_RR, os.sched_param(priority)))


def policy_of_threads(pid: int | None = None) -> dict[int, tuple[int, int]]:
    """Each thread's (policy, real-time priority), of this process or of ``pid``."""
    return _per_thread(lambda tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority),
                       "self" if pid is None else pid)


def scheduling() -> str:
    """What this process runs under, for its heartbeat: ``rr:<priority>``, ``other`` or
    ``other (…why not real time)``."""
    return str(_state["sched"])


def niceness_of_threads(pid: int | None = None) -> dict[int, int]:
    """Each thread's niceness, of this process or of ``pid`` (tests, diagnostics)."""
    return _per_thread(lambda tid: os.getpriority(os.PRIO_PROCESS, tid), "self" if pid is None else pid)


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
    rt = _rt_target(env)
    if rt and _state["sched"] == "other":
        if can_run_realtime(rt):
            try:
                _realtime_all(rt)
                _state["sched"] = f"rr:{rt}"
            except OSError as e:  # e.g. a cgroup with no real-time budget (cpu.rt_runtime_us 0)
                _state["sched"] = f"other (SCHED_RR refused: {e.strerror})"
        else:
            _state["sched"] = "other (no CAP_SYS_NICE or RLIMIT_RTPRIO for SCHED_RR)"
    return os.nice(0)


def apply_priority(env: Mapping[str, str] | None = None) -> int:
    """Lower this process's priority by ``$LAB_NICE`` (0-19), once; returns the niceness now.
    A service the launcher started behind the fleet (``$LAB_STARTING``) gets it from :func:`started`."""
    env = os.environ if env is None else env
    _rt_target(env)  # a bad value refused at start, not when the service goes live
    n = _target(env)
    if n and not _state["niced"] and "LAB_STARTING" not in env:
        os.nice(n)
        _state["niced"] = True
    return os.nice(0)
