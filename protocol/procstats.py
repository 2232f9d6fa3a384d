"""Resident memory and CPU use of this process (and of one thread), for the service heartbeat."""

from __future__ import annotations

import os
import time

import psutil

_PROC = psutil.Process(os.getpid())
_PROC.cpu_percent(None)  # prime: the first call always returns 0


def rss_mb() -> float:
    return _PROC.memory_info().rss / 2**20


def cpu_percent() -> float:
    """CPU use since the previous call, in percent of one core."""
    return float(_PROC.cpu_percent(None))


def thread_cpu_seconds() -> float:
    """CPU seconds used by the calling thread (for per-agent accounting in a shared process)."""
    return time.thread_time()
