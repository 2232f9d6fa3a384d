"""Every benchmark under ``bench/`` runs at a tiny size, so a broken benchmark fails the suite.

Each is run as a user runs it — ``python bench/NAME.py`` from the repository, which puts
``bench/`` and not the repository on ``sys.path``: the benchmark imports the installed package.
What is checked is the benchmark's contract, not its figures (a tiny size measures nothing):
exit 0, and a last line of output that is one JSON object naming its figures.  The figures
themselves are quoted from full-size runs in the README and the issues' notes.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench"

# name -> the smallest arguments that still run every code path of the benchmark
OFFLINE = {
    "fleet_step": ["--sizes", "1,4", "--repeats", "1"],
    "fleet_peers": ["--robots", "2", "--duration", "1", "--large", "0", "--peer", "none", "--repeat", "1",
                    "--inner", "1"],
    "heli_ident": ["--guesses", "2", "--seconds", "1", "--workers", "1"],
    "heli_loop": ["--seconds", "0.2", "--repeats", "1"],
    "localizer_frame": ["--frames", "3"],
    "manipulator_step": ["--sizes", "2", "4", "--repeats", "1"],
    "pkm_loops": ["--seconds", "0.2", "--repeats", "1"],
    "pkm_study": ["--balls", "1", "--geometries", "1", "--workers", "1", "--seconds", "1.5", "--scales", "1"],
    "recorder_rate": ["--seconds", "0.5", "--repeats", "1"],
    "sweep_scale": ["--runs", "2", "--duration", "1"],
}
LIVE = {  # these start processes of their own (router, fleet, swarm agents)
    "bus_latency": ["--n", "20"],
    "estop": ["--robots", "1", "--pairs", "3", "--every", "0.5"],
    "fleet_live": ["--for", "3", "--robots", "1", "--scenario", "none", "--camera", "ideal",
                   "--without", "heli,pkm", "--every", "1"],
    "swarm_live": ["--for", "0.5"],
}


def test_every_benchmark_is_run_here() -> None:
    assert sorted(p.stem for p in BENCH.glob("*.py")) == sorted({**OFFLINE, **LIVE})


def _not_json(name: str) -> None:
    raise AssertionError(f"the last line holds {name}, which is not JSON")


def _numbers(x: object) -> Iterator[float]:
    """The figures in a JSON value, however nested."""
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, int | float) and not isinstance(x, bool):
        yield float(x)


def _run(name: str, args: list[str], timeout: float) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["LAB_RERUN"] = "off"
    proc = subprocess.Popen([sys.executable, str(BENCH / f"{name}.py"), *args], cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:  # a benchmark that hangs: its whole process group goes
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, out[-3000:]
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert lines, "no output"
    figures = json.loads(lines[-1], parse_constant=_not_json)  # NaN/Infinity are not JSON: tools choke on them
    assert isinstance(figures, dict) and figures, lines[-1]
    numbers = list(_numbers(figures))
    assert numbers and all(math.isfinite(v) for v in numbers), figures
    return figures


@pytest.mark.parametrize("name", sorted(OFFLINE))
def test_offline_benchmark_runs_tiny(name: str) -> None:
    _run(name, OFFLINE[name], timeout=240.0)


@pytest.mark.live
@pytest.mark.parametrize("name", sorted(LIVE))
def test_live_benchmark_runs_tiny(name: str) -> None:
    _run(name, LIVE[name], timeout=240.0)
