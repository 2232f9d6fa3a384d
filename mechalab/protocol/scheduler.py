"""One thread per process that runs callbacks at given wall times (monotonic clock).

Used by the fault layer (delayed deliveries) and by the serial and radio links (a frame arrives
when its last byte would).  Callbacks must be short and must not block.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections.abc import Callable

__all__ = ["SCHEDULER", "Scheduler"]

log = logging.getLogger("mechalab.scheduler")


class Scheduler:
    def __init__(self, name: str = "scheduler") -> None:
        self.name = name
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._cv = threading.Condition()
        self._n = 0
        self._thread: threading.Thread | None = None

    def at(self, when_wall: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at monotonic time ``when_wall`` (at once if that has passed)."""
        with self._cv:
            self._n += 1
            heapq.heappush(self._heap, (when_wall, self._n, fn))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()
            self._cv.notify()

    def after(self, delay_wall: float, fn: Callable[[], None]) -> None:
        self.at(time.monotonic() + delay_wall, fn)

    def pending(self) -> int:
        with self._cv:
            return len(self._heap)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._heap or self._heap[0][0] > time.monotonic():
                    wait = self._heap[0][0] - time.monotonic() if self._heap else None
                    self._cv.wait(wait)
                _, _, fn = heapq.heappop(self._heap)
            try:
                fn()
            except Exception:  # one failing callback must never stop the others
                log.exception("%s: scheduled callback failed", self.name)


SCHEDULER = Scheduler("lab-scheduler")
