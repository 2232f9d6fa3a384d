"""A service starts behind the running fleet and takes its own priority once it is built."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mechalab.protocol.priority import STARTUP_NICE, can_renice_to, hold_startup, startup_env

REPO = Path(__file__).resolve().parents[2]
CHILD = """
import json, sys, threading
from mechalab.protocol.priority import niceness_of_threads, started
sys.stdin.readline()  # the launcher has held the start-up
stop = threading.Event()
worker = threading.Thread(target=stop.wait)  # a thread made during the start-up (Zenoh's, a loop's)
worker.start()
before = sorted(set(niceness_of_threads().values()))
after_nice = started()
after = sorted(set(niceness_of_threads().values()))
late = threading.Thread(target=lambda: print(json.dumps({"late": sorted(set(niceness_of_threads().values()))})))
print(json.dumps({"before": before, "after": after, "now": after_nice}), flush=True)
late.start(); late.join(); stop.set(); worker.join()
"""


@pytest.mark.parametrize("lab_nice", ["0", "5"])
def test_a_service_starts_behind_the_fleet_and_takes_its_own_priority_when_built(lab_nice: str) -> None:
    base = os.nice(0)
    env = dict(os.environ, LAB_NICE=lab_nice)
    if not can_renice_to(base + int(lab_nice)):  # no privilege: it starts at its own priority
        assert startup_env(env) == {}
        pytest.skip("this process may not lower its niceness again (no CAP_SYS_NICE, RLIMIT_NICE)")
    env.update(startup_env(env))
    proc = subprocess.Popen([sys.executable, "-c", CHILD], env=env, cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        hold_startup(proc.pid, env)
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) == max(STARTUP_NICE, base + int(lab_nice))
        out, _ = proc.communicate("go\n", timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    lines = [json.loads(x) for x in out.splitlines()]
    first = lines[0]
    want = base + int(lab_nice)
    assert first["before"] == [max(STARTUP_NICE, want)]  # every thread of the start-up behind the fleet
    assert first["after"] == [want] and first["now"] == want  # every thread back, the one made early too
    assert lines[1]["late"] == [want]  # threads made later inherit it


def test_without_the_launcher_a_service_keeps_its_priority() -> None:
    """No ``LAB_STARTING``: ``started`` changes nothing (a service run by hand, or in a container)."""
    code = "import os; from mechalab.protocol.priority import started; b = os.nice(0); print(started({}) - b)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.split() == ["0"]
    assert startup_env({"LAB_STARTUP_NICE": "0"}) == {}  # and it can be switched off


RT_CHILD = """
import json, os, sys, threading
from mechalab.protocol.priority import policy_of_threads, scheduling, started
stop = threading.Event()
worker = threading.Thread(target=stop.wait)  # a thread of the start-up (Zenoh's, a loop's)
worker.start()
before = sorted(set(policy_of_threads().values()))
started()
after = sorted(set(policy_of_threads().values()))
late = []
t = threading.Thread(target=lambda: late.extend(set(policy_of_threads().values())))
t.start(); t.join(); stop.set(); worker.join()
print(json.dumps({"before": before, "after": after, "late": sorted(late), "sched": scheduling()}))
"""


def test_a_realtime_service_goes_under_sched_rr_on_every_thread_once_built() -> None:
    """``LAB_RT_PRIORITY``: not while starting, every thread once built, later threads inherit it;
    where the process may not, it stays under the normal scheduler and says why."""
    from mechalab.protocol.priority import can_run_realtime

    env = dict(os.environ, LAB_RT_PRIORITY="7")
    out = subprocess.run([sys.executable, "-c", RT_CHILD], env=env, cwd=REPO, capture_output=True, text=True,
                         timeout=60, check=True).stdout
    got = json.loads(out)
    ours = [[os.sched_getscheduler(0), 0]]  # SCHED_OTHER, or SCHED_IDLE in the suite's offline part
    assert got["before"] == ours
    if not can_run_realtime(7):
        assert got["after"] == ours and got["sched"].startswith("other (")
        pytest.skip("this process may not use SCHED_RR (no CAP_SYS_NICE, RLIMIT_RTPRIO)")
    assert got["after"] == [[os.SCHED_RR, 7]] and got["late"] == [[os.SCHED_RR, 7]]
    assert got["sched"] == "rr:7"


@pytest.mark.parametrize("bad", ["x", "-1", "100"])
def test_a_bad_realtime_priority_is_refused_at_start(bad: str) -> None:
    from mechalab.protocol.errors import ConfigError
    from mechalab.protocol.priority import apply_priority

    with pytest.raises(ConfigError, match="LAB_RT_PRIORITY"):
        apply_priority({"LAB_RT_PRIORITY": bad})
