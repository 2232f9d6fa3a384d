"""The live tests' guard against processes left running (tests/conftest.py): an orphan of this
session is found and named; this pytest's own children are not orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from tests.conftest import SESSION_MARK, _orphans

ORPHAN = "import os, sys, time\nif os.fork() == 0:\n    print(os.getpid(), flush=True); time.sleep(60)\nos._exit(0)\n"


def test_an_orphan_of_this_session_is_found_and_named() -> None:
    assert os.environ["LAB_TEST_SESSION"] == SESSION_MARK  # inherited by what the tests start
    p = subprocess.Popen([sys.executable, "-c", ORPHAN], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    pid = int(p.stdout.readline())
    p.wait()  # its parent gone: the sleeper is init's now
    try:
        left = _orphans(grace=0.2)
        assert any(line.startswith(f"{pid}:") for line in left), left
    finally:
        os.kill(pid, signal.SIGKILL)
    assert not any(line.startswith(f"{pid}:") for line in _orphans(grace=2.0))


def test_a_child_of_this_pytest_is_not_an_orphan() -> None:
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert not any(line.startswith(f"{p.pid}:") for line in _orphans(grace=0.2))
    finally:
        p.kill()
        p.wait()
