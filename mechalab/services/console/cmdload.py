"""A user at the keyboard, for benchmarks and soak runs: one ``lab`` command every few seconds,
each a fresh process joining the bus (status, parameters, a heli reference, a pkm home, a task —
refused while the fleet is e-stopped, acked otherwise), what typing costs a running fleet."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

LAB = str(Path(sys.executable).with_name("lab"))


def commands(endpoint: str, fleet: str) -> list[list[str]]:
    at = ["--router", endpoint, "--fleet", fleet]
    return [["status", *at], ["params", "vehicle", "-s", "kp=1.0", *at],
            ["heli", "reference", "--elevation", "0.1", *at], ["pkm", "home", *at],
            ["task", "formation", "--kind", "circle", "-p", "radius=0.6", *at], ["heli", "stop", *at]]


class CommandLoad:
    """Runs :func:`commands` in turn, one every ``every`` s, on a thread, until :meth:`stop`."""

    def __init__(self, endpoint: str, fleet: str, every: float = 2.0) -> None:
        self.cmds = commands(endpoint, fleet)
        self.every = every
        self.ran = 0
        self.failed: list[tuple[list[str], int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cmdload", daemon=True)

    def start(self) -> CommandLoad:
        self._thread.start()
        return self

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(self.every):
            cmd = self.cmds[k % len(self.cmds)]
            res = subprocess.run([LAB, *cmd], capture_output=True, env=os.environ | {"COLUMNS": "160"})
            self.ran += 1
            if res.returncode not in (0, 1):  # 1: a refusal (e.g. a task while e-stopped) is an answer
                self.failed.append((cmd, res.returncode))
            k += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
