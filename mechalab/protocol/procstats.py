"""Resident memory and CPU use of this process, for the service heartbeat.

CPU use is measured over windows of at least a second and shared: several nodes in one process
(the robots an agent process hosts) all read the same figure instead of resetting each other's.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import threading
import time

import psutil

_PROC = psutil.Process(os.getpid())
_LOCK = threading.Lock()
_WINDOW = 0.9  # [s]
_state = {"t": time.monotonic(), "cpu": sum(_PROC.cpu_times()[:2]), "percent": 0.0}


@functools.cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None  # glibc only (not musl, macOS)


def release_freed_heap() -> bool:
    """Give the heap pages freed so far back to the system (glibc ``malloc_trim(0)``).

    Building a service frees far more than it keeps: the localizer's renderer makes its 1280×1024
    tables from float temporaries (~70 MB at the peak, ~36 MB kept). glibc raises its mmap threshold
    after the first large free, so the later temporaries came from the heap and stayed resident:
    34 MB of the localizer's RSS was freed memory. Called once, when a service is built
    (:func:`mechalab.protocol.node.freeze_heap`); False where the C library has no such call."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True


def rss_mb() -> float:
    return _PROC.memory_info().rss / 2**20


def memory_counters() -> dict[str, int]:
    """The heartbeat's memory counters: ``mem.anon_mb`` — the resident pages of this process's own
    (heap, stacks, arenas: RSS less the mapped files), which a file's page-cache state cannot move,
    unlike RSS (a fresh venv's libraries, every page of them cached since pip wrote them, are
    mapped around each page touched: the same services read 10–50 MB more RSS there, the same
    anonymous memory) — and ``import.<module>`` 1 for each heavy library loaded (numba, llvmlite,
    rerun, scipy.spatial), 0 if not: what a service imports is what it uses."""
    import sys

    mem = _PROC.memory_info()
    anon = getattr(mem, "rss", 0) - getattr(mem, "shared", 0)
    out = {"mem.anon_mb": max(0, round(anon / 2**20))}
    out.update({f"import.{m}": int(m in sys.modules) for m in HEAVY_IMPORTS})
    return out


HEAVY_IMPORTS = ("numba", "llvmlite", "rerun", "scipy.spatial")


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
