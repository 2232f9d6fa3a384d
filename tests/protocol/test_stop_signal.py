"""A SIGTERM stops a service whichever of its threads the kernel delivers it to, and wherever
its main thread is when the handler runs."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# The kernel may hand a process-directed SIGTERM to any thread; pthread_kill forces the rare case
# (a thread other than the main one) once the main thread is blocked in its wait for the stop.
_SERVICE = """
import linecache, os, signal, sys, threading, time
from mechalab.protocol.node import StopEvent, setup_logging, stop_on_signals, wait_for_stop
setup_logging("t")
stop = stop_on_signals(StopEvent(), "t")
main = threading.main_thread().ident

def main_blocked_in_its_lock_wait() -> bool:
    # in Condition.wait, on a blocking acquire: a later one than the first, which takes the fresh
    # waiter lock and never blocks (the timed wait's line is `gotit = waiter.acquire(True, timeout)`)
    f = sys._current_frames()[main]
    lines = [linecache.getline(f.f_code.co_filename, k) for k in range(f.f_code.co_firstlineno, f.f_lineno + 1)]
    if (f.f_code.co_name != "wait" or "waiter.acquire(" not in lines[-1]
            or sum("waiter.acquire(" in x for x in lines) < 2):
        return False
    stat = open(f"/proc/self/task/{threading.main_thread().native_id}/stat").read()
    return stat.rsplit(")", 1)[1].split()[0] == "S"  # asleep in that acquire, not between bytecodes

def sigterm_to_this_thread() -> None:
    give_up = time.monotonic() + 20.0  # it sleeps there 0.1 s at a time (or for ever): seen at once
    while not main_blocked_in_its_lock_wait():
        if time.monotonic() > give_up:
            print("main thread never seen asleep in its wait", flush=True)
            os._exit(3)
        time.sleep(0.001)
    signal.pthread_kill(threading.get_ident(), signal.SIGTERM)
    print("delivered", flush=True)

threading.Thread(target=sigterm_to_this_thread, daemon=True).start()
stop.wait() if sys.argv[1] == "untimed" else wait_for_stop(stop)
print("stopped", flush=True)
"""


def _start(mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", _SERVICE, mode], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _first_line(p: subprocess.Popen[str]) -> str:
    assert p.stdout is not None
    return p.stdout.readline().strip()


def _rest(p: subprocess.Popen[str], timeout: float = 30.0) -> str:
    """What ``p`` printed after the line already read (the text stream has buffered it: not
    ``communicate``, which reads the pipe beneath and would miss it), once it has exited."""
    assert p.stdout is not None
    p.wait(timeout=timeout)
    return p.stdout.read()


def test_a_sigterm_another_thread_received_stops_the_main_threads_wait() -> None:
    p = _start("wait_for_stop")
    try:
        assert _first_line(p) == "delivered"
        out = _rest(p)  # generous: it ends within SIGNAL_POLL_S of the delivery
        assert p.returncode == 0 and "SIGTERM received, stopping" in out and "stopped" in out, out
    finally:
        p.kill()
        p.wait()


def test_the_untimed_wait_it_replaces_never_sees_that_sigterm() -> None:
    """The control: with ``Event.wait()`` the handler never runs (the robots service's hung stop)."""
    p = _start("untimed")
    try:
        assert _first_line(p) == "delivered"
        with pytest.raises(subprocess.TimeoutExpired):  # it cannot end: nothing wakes the main thread
            p.wait(timeout=1.0)
    finally:
        p.kill()
        p.wait()


# The handler runs in the main thread between two bytecodes: here, inside the stop event's own
# wait, with the event's lock held (what a timed wait does after it wakes). os.kill to itself
# runs the handler right after the call, still inside the ``with``.
_IN_THE_LOCK = """
import os, signal, sys, threading
from mechalab.protocol.node import StopEvent
stop = StopEvent() if sys.argv[1] == "stop_event" else threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())  # what stop_on_signals' handler does
print("ready", flush=True)
with stop._cond:  # as inside stop.wait()
    os.kill(os.getpid(), signal.SIGTERM)
    print("handled", flush=True)
print("set" if stop.is_set() else "not set", flush=True)
"""


@pytest.mark.parametrize("event", ["stop_event", "threading_event"])
def test_a_handler_that_runs_inside_the_stop_wait_sets_the_stop_event(event: str) -> None:
    """With ``threading.Event`` (a plain lock) the handler's ``set`` waits for the lock its own
    thread holds, forever: the robots service once hung so, in its stop wait, until SIGKILL."""
    p = subprocess.Popen([sys.executable, "-c", _IN_THE_LOCK, event], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        assert _first_line(p) == "ready"
        if event == "stop_event":
            out = _rest(p)
            assert p.returncode == 0 and out.split() == ["handled", "set"], out
        else:  # the control: it never gets out of the handler (imports done: "ready" came)
            with pytest.raises(subprocess.TimeoutExpired):
                p.communicate(timeout=3.0)
    finally:
        p.kill()
        p.wait()


def test_stop_on_signals_refuses_a_plain_event() -> None:
    with pytest.raises(TypeError, match="StopEvent"):
        from mechalab.protocol.node import stop_on_signals

        stop_on_signals(threading.Event())  # type: ignore[arg-type]
