"""`make test`: the offline suite runs beside the live one, in the CPU the live one leaves idle.

The live tests are bound by real time (a fleet runs its scenario for its seconds) and use about
one of two cores; the offline tests are bound by CPU. Run one after the other, the suite took
~25 min on CI. Here the live suite runs as before (one test at a time, normal priority) and the
offline suite runs at the same time on both cores under ``SCHED_IDLE``, in a session whose
scheduling group is at niceness 19 (:func:`_idle`): the kernel gives its processes only CPU no
other task wants, and a waking fleet process preempts them at once, so the
live tests see the machine they would see alone (``sched(7)``). The offline output is written to
a log and printed when the live suite has finished; the exit code is the worse of the two. The
services' compiled kernels are built beside the first live tests, the ones that run none
(:func:`warm_kernels_beside`).

Usage: ``python -m tests.suite [--offline-log FILE]`` (extra arguments go to both pytest runs).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO

REPO = Path(__file__).resolve().parents[1]
# the tests that assert on the wall clock (``realtime``: a rate loop's period, a pty's baud rate)
# need the CPU when they ask for it, as the live ones do: they run with them
OFFLINE = ["-m", "not live and not realtime and not soak", "-n", "2", "--dist", "worksteal"]
LIVE = ["-m", "(live or realtime) and not soak"]


def _idle() -> None:
    """In the offline pytest before exec (after its ``setsid``): its workers and their threads
    inherit the policy. Where the policy is refused (a sandbox's seccomp), the lowest niceness is
    the next best thing.

    The policy alone is not enough where the kernel groups tasks by session (``autogroup``,
    ``sched(7)``; on here and on CI): a new session is a new group, and groups share the CPU at
    their own niceness, whatever their tasks' policies. The offline run's group at niceness 0 took
    half the machine from the live suite and the kernels' warm-up (each python at ~50 % of a core
    beside three compilers at ~31 %; the warm-up 161 s, not 85 s alone). Its group at niceness 19
    (weight 15 against 1024) leaves the live side the CPU it asks for."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except OSError:
        os.nice(19)
    with contextlib.suppress(OSError):  # no autogroups in this kernel: the policy is the whole story
        Path("/proc/self/autogroup").write_text("19")


# the robots' kernels first (most live tests wait for them only), the pkm's and the swarm's five
# nicenesses behind, and the camera's calibration beside them (10-14 s of a core, once per $HOME:
# the first rendered-camera fleet's launcher computed it in its test, a fresh CI machine's every time)
_PY = shlex.quote(sys.executable)
WARM_UP = (f"{_PY} -m mechalab.services.console.kernels robot_agent & a=$!; "
           f"nice -n 5 {_PY} -m mechalab.services.console.kernels pkm manipulator & b=$!; "
           f"{_PY} -c 'from mechalab.services.localizer.calibration import load_or_calibrate as c; c()'; c=$?; "
           "wait $a; a=$?; wait $b; b=$?; exit $((a | b | c))")


def _behind() -> None:
    """In the kernels' warm-up before exec (after its ``setsid``): its session's group at niceness 10
    (weight 110: behind every service of a fleet, 1024 each, and the live pytest's group; well
    ahead of the offline run's, 15), so that it compiles in the CPU the first live tests leave."""
    os.nice(10)
    with contextlib.suppress(OSError):
        Path("/proc/self/autogroup").write_text("10")


def warm_kernels_beside(log: IO[bytes]) -> tuple[subprocess.Popen[bytes], threading.Thread, list[float]]:
    """The services' numba kernels compiled (``mechalab.services.console.kernels``: 70–80 s of a
    fresh clone's 2 cores, ~124 s of CPU) and the camera calibrated while the live tests that run
    none go first (marked ``kernel_free``; ``tests/conftest.py`` orders them first and holds every
    other live test until the kernels are warm). Waiting for the warm-up before the first live test
    put those 70–80 s on the suite's critical path. Returns the process, a thread that notes when it ended, and that
    note (monotonic seconds since its start)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(["/bin/sh", "-c", WARM_UP], cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, preexec_fn=_behind, start_new_session=True)
    took: list[float] = []
    watcher = threading.Thread(target=lambda: (proc.wait(), took.append(time.monotonic() - t0)), daemon=True)
    watcher.start()
    return proc, watcher, took


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:  # interrupted: stop it and its children
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offline-log", type=Path, default=REPO / ".pytest-offline.log")
    args, extra = ap.parse_known_args(argv)
    pytest = [sys.executable, "-m", "pytest"]
    print(f"[suite] offline tests beside the live ones at SCHED_IDLE; their output: {args.offline_log}", flush=True)
    with args.offline_log.open("w") as log, tempfile.TemporaryFile() as klog:
        offline = subprocess.Popen([*pytest, *OFFLINE, *extra], cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, preexec_fn=_idle, start_new_session=True)
        kernels, watcher, took = warm_kernels_beside(klog)
        try:
            live = subprocess.run([*pytest, *LIVE, *extra], cwd=REPO).returncode
            off = offline.wait()
            watcher.join()  # it waits for the warm-up
        finally:
            _stop_group(offline)
            _stop_group(kernels)
        klog.seek(0)
        out = klog.read().decode(errors="replace").strip()
    # a failed warm-up is the launcher's to report, in the test that meets it: here, its output
    print(f"[suite] kernels warmed beside the first live tests in {took[0]:.0f} s (exit {kernels.returncode})"
          + (f": {out[-2000:]}" if kernels.returncode else ""), flush=True)
    print(f"\n[suite] offline tests (exit {off}):", flush=True)
    sys.stdout.write(args.offline_log.read_text())
    print(f"[suite] live tests exit {live}, offline tests exit {off}", flush=True)
    return max(live, off)


if __name__ == "__main__":
    sys.exit(main())
