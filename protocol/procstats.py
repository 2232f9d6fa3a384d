"""Resident memory and CPU use of this process, for the service heartbeat.

CPU use is measured over windows of at least a second and shared: several nodes in one process
(the robots an agent process hosts) all read the same figure instead of resetting each other's.
"""

from __future__ import annotations

import os
import threading
import time

import psutil

_PROC = psutil.Process(os.getpid())
_LOCK = threading.Lock()
_WINDOW = 0.9  # [s]
_state = {"t": time.monotonic(), "cpu": sum(_PROC.cpu_times()[:2]), "percent": 0.0}


def rss_mb() -> float:
    return _PROC.memory_info().rss / 2**20


def cpu_percent() -> float:
    """CPU use of the whole process over the last window, in percent of one core."""
    with _LOCK:
        now = time.monotonic()
        if now - _state["t"] >= _WINDOW:
            cpu = sum(_PROC.cpu_times()[:2])
            _state["percent"] = 100.0 * (cpu - _state["cpu"]) / (now - _state["t"])
            _state["t"], _state["cpu"] = now, cpu
        return float(_state["percent"])


def thread_cpu_seconds() -> float:
    """CPU seconds used by the calling thread."""
    return time.thread_time()
