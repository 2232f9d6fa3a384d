"""The runtime a service stands on: session, presence token, heartbeat, counters, shutdown.

A :class:`ServiceNode` owns one Zenoh session (one identity on the bus).  It declares the
liveliness token ``lab/<fleet>/alive/<service>/<instance>`` so ``lab status`` and the launcher see it,
publishes a :class:`~mechalab.protocol.messages.ServiceStats` heartbeat every second (RSS, CPU, the rates
of its loops, its counters) and stops on SIGTERM/SIGINT with a bounded close.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import logging
import operator
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from mechalab.protocol import keys
from mechalab.protocol.bus import (
    BusSettings,
    Counters,
    Publisher,
    Subscriber,
    close_session,
    declare_token,
    open_session,
)
from mechalab.protocol.clock import CatchUp, LabClock, RateLoop, RateMeter, clock_from_env
from mechalab.protocol.faults import FaultSpec, faults_from_env
from mechalab.protocol.messages import Event, LoopStats, Message, ServiceStats
from mechalab.protocol.priority import apply_priority, scheduling, started
from mechalab.protocol.procstats import cpu_percent, memory_counters, release_freed_heap, rss_mb

__all__ = ["ServiceNode", "setup_logging", "stop_on_signals", "sync_clock"]

M = TypeVar("M", bound=Message)
log = logging.getLogger("mechalab.node")
STACKS_SIGNAL = signal.SIGUSR1  # a service prints its threads' stacks on it (setup_logging)
STACKS_HEADER = ("Thread 0x", "Current thread 0x")  # how faulthandler starts each stack
EVENT_CACHE = 256  # events a node keeps for a subscriber that recovers what the transport lost (the recorder)


def setup_logging(service: str, level: str | None = None) -> None:
    """One line per record on stderr; the launcher prefixes it with the service name."""
    logging.basicConfig(
        level=(level or os.environ.get("LAB_LOG", "INFO")).upper(),
        format="%(asctime)s.%(msecs)03d %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
        force=True,
    )
    # SIGUSR1 prints every thread's stack on stderr (the service's log), from the C signal handler:
    # it works even when a thread is stuck in native code holding the GIL. The launcher asks for it
    # before it SIGKILLs a service that did not stop on SIGTERM, so the log says where it hung.
    faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True)


class StopEvent(threading.Event):
    """A ``threading.Event`` a signal handler may set.

    A Python signal handler runs in the main thread between two of its bytecodes -- possibly
    inside that thread's own ``Event.wait()``, with the event's lock held. ``Event.set()`` takes
    the same lock, which is not re-entrant: the handler waits for itself forever (seen: the robots
    service stuck in its SIGTERM handler, called from its stop wait, until the launcher's
    SIGKILL). Here the condition's lock is re-entrant, so the handler's ``set`` goes through;
    a ``wait`` it interrupted may still return False once, which :func:`wait_for_stop`'s next
    round sees."""

    def __init__(self) -> None:
        super().__init__()
        self._cond = threading.Condition(threading.RLock())


def stop_on_signals(stop: StopEvent, who: str = "service") -> StopEvent:
    """SIGTERM and SIGINT set ``stop`` (call from the main thread, before declaring liveliness)."""
    if not isinstance(stop, StopEvent):
        raise TypeError("stop_on_signals needs a StopEvent: a plain Event set from a handler can deadlock")

    def _stop(signum: int, _frame: Any) -> None:
        stop.set()  # first: the log line below could fail (a write the handler interrupted)
        with contextlib.suppress(Exception):
            log.info("%s: %s received, stopping", who, signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return stop


SIGNAL_POLL_S = 0.1  # [s wall] how often a main thread blocked on its stop event wakes (wait_for_stop)


def wait_for_stop(stop: threading.Event, timeout: float | None = None) -> bool:
    """The main thread's wait for ``stop`` (or ``timeout``); True if stopped.

    The kernel may deliver a SIGTERM to any thread of the process (Zenoh's, the loops', BLAS's);
    CPython's C handler then only flags it, and the Python handler (``stop_on_signals``) runs when
    the *main* thread next executes bytecode -- never, while it is blocked in an untimed
    ``Event.wait()``. Seen: 1 stop in ~25 of ``lab up``'s, the robots service went on running
    until the launcher's SIGKILL, its log without "SIGTERM received". Waking every
    ``SIGNAL_POLL_S`` lets the handler run; a stop set by another thread ends the wait at once."""
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        left = SIGNAL_POLL_S if deadline is None else min(SIGNAL_POLL_S, deadline - time.monotonic())
        if stop.wait(max(0.0, left)):
            return True
        if deadline is not None and time.monotonic() >= deadline:
            return False


class ServiceNode:
    """Session + presence + heartbeat for one service instance.

    >>> with ServiceNode("localizer") as node:                       # doctest: +SKIP
    ...     pub = node.publisher(keys.poses(node.fleet), PoseFrame)
    """

    HEARTBEAT_S = 1.0  # [s wall]

    def __init__(
        self,
        service: str,
        instance: str = "0",
        *,
        settings: BusSettings | None = None,
        clock: LabClock | None = None,
        faults: FaultSpec | None = None,
        heartbeat: bool = True,
        handle_signals: bool = False,
        stop_event: threading.Event | None = None,
        announce: bool = True,
    ) -> None:
        apply_priority()
        self.stop_event = stop_event or StopEvent()
        if handle_signals:  # before the liveliness token: once live, a SIGTERM must stop us cleanly
            self.install_signal_handlers()
        self.service = keys.chunk(service, "service")
        self.instance = keys.chunk(instance, "instance")
        self.settings = settings or BusSettings.from_env()
        self.fleet = self.settings.fleet
        self.clock = clock or clock_from_env()
        self.faults = faults if faults is not None else faults_from_env()
        self.sender = f"{self.service}.{self.instance}"
        self.counters = Counters()
        self.info: dict[str, str] = {}
        self.started = time.monotonic()
        self.last_cpu_percent = 0.0
        self.last_rss_mb = 0.0
        self._loops: list[RateLoop | RateMeter] = []
        self._subs: list[Subscriber[Any]] = []
        self._pubs: list[Publisher[Any]] = []
        self._stats_hooks: list[Callable[[], dict[str, int]]] = []
        self._bad_counters: set[str] = set()
        self.session = open_session(self.settings)
        self._token: Any = None
        if announce:
            self.announce()
        self._stats_pub = self.publisher(keys.stats(self.fleet, self.service, self.instance), ServiceStats)
        # events (state transitions, faults) are what a run must keep: block while the link is
        # congested rather than drop (Zenoh drops after 1 ms of a full queue: a stalled router lost
        # a robot's RUN -> STALE; they are rare, so the wait is short and seldom), and keep the last
        # ones for a recorder that recovers what it missed (a restarted router: the robots under
        # SCHED_RR were back and out of STALE before the recorder had subscribed again)
        self._event_pub = self.publisher(keys.events(self.fleet, self.service, self.instance), Event, block=True,
                                         cache=EVENT_CACHE)
        self._hb: threading.Thread | None = None
        if heartbeat:
            self._hb = threading.Thread(target=self._heartbeat, name=f"hb-{self.sender}", daemon=True)
            self._hb.start()

    def _clock_info(self) -> dict[str, str]:
        describe = getattr(self.clock, "describe", None)
        return {"clock": describe()} if describe is not None else {}

    def announce(self) -> None:
        """Declare the liveliness token.  A service whose peers act on its presence (a console
        sends commands to a robot once it is live) creates its subscribers first and announces
        after (``announce=False``), so being live means being subscribed."""
        if self._token is None:
            freeze_heap()
            started()  # built: the service's own priority back (it started behind the running fleet)
            self.info["sched"] = scheduling()  # rr:<priority>, or why it runs at its niceness only
            self._token = declare_token(self.session, keys.alive(self.fleet, self.service, self.instance))

    # --- bus helpers -------------------------------------------------------------------------
    def publisher(self, key: str, msg_type: type[M], **kw: Any) -> Publisher[M]:
        pub = Publisher(self.session, key, msg_type, sender=self.sender, clock=self.clock, **kw)
        self._pubs.append(pub)
        return pub

    def subscriber(self, key: str, msg_type: type[M] | tuple[type[M], ...], **kw: Any) -> Subscriber[M]:
        kw.setdefault("faults", self.faults)
        sub = Subscriber(self.session, key, msg_type, receiver=self.sender, clock=self.clock,
                         counters=self.counters, **kw)
        self._subs.append(sub)
        return sub

    def rate_loop(self, name: str, rate_hz: float) -> RateLoop:
        loop = RateLoop(name, rate_hz, self.clock, self.stop_event)
        self._loops.append(loop)
        return loop

    def run_on_lab_time(self, name: str, rate_hz: float, step: Callable[[int], object],
                        catch_up: CatchUp | None = None) -> None:
        """Call ``step(periods)`` on every tick of a loop at ``rate_hz`` until stopped, ``periods``
        being what :class:`CatchUp` pays of the slots owed: a simulated rig keeps lab time through
        a stall. What is written off is counted in the heartbeat (``clock.lost_periods``) and
        reported in a warning event."""
        owed = catch_up or CatchUp()
        self.add_stats_hook(lambda: {"clock.lost_periods": owed.lost})
        loop = self.rate_loop(name, rate_hz)
        for _k, _t in loop:
            lost = owed.lost
            step(owed.owe(loop.slots))
            if owed.lost > lost:
                self.event("warning", f"{self.service}: the rig's clock lost {(owed.lost - lost) / rate_hz:.2f} s "
                                      f"of lab time (stalled past {owed.give_up / rate_hz:.0f} s)",
                           lost_s=owed.lost / rate_hz)

    def meter(self, name: str, nominal_hz: float) -> RateMeter:
        m = RateMeter(name, nominal_hz)
        self._loops.append(m)
        return m

    def add_stats_hook(self, hook: Callable[[], dict[str, int]]) -> None:
        """Extra counters merged into every heartbeat (e.g. link statistics)."""
        self._stats_hooks.append(hook)

    def event(self, level: str, text: str, **fields: Any) -> None:
        getattr(log, level if level != "warning" else "warning")("%s: %s", self.sender, text)
        try:
            self._event_pub.put(Event(level=level, text=text[:500], fields=fields))  # type: ignore[arg-type]
        except Exception as exc:  # an event must never take a service down
            log.debug("event publish failed: %s", exc)

    # --- heartbeat -----------------------------------------------------------------------------
    def stats(self) -> ServiceStats:
        loops = []
        for lp in self._loops:
            r = lp.report()
            loops.append(LoopStats(name=r.name, nominal_hz=r.nominal_hz, achieved_hz=r.achieved_hz,
                                   jitter_ms=r.jitter_ms, missed=r.missed, ticks=r.ticks,
                                   late_max_ms=min(r.late_max_ms, 1.0e7)))
        # measured once per heartbeat (cpu_percent is "since the previous call"): hooks read these
        self.last_cpu_percent = min(cpu_percent(), 1.0e4)
        self.last_rss_mb = rss_mb()
        counters = self.counters.snapshot()
        counters.update(memory_counters())
        for sub in self._subs:
            counters.update(sub.fault_counts())
        for hook in self._stats_hooks:
            for name, value in hook().items():
                try:
                    counters[name] = operator.index(value)  # int, bool or a NumPy integer
                except TypeError:  # a service's bug must not cost it its heartbeat: leave it out, say so once
                    if name not in self._bad_counters:
                        self._bad_counters.add(name)
                        log.warning("%s: counter %r = %r is not an integer: left out of the heartbeat",
                                    self.sender, name, value)
        return ServiceStats(
            service=self.service,
            instance=self.instance,
            pid=os.getpid(),
            host=socket.gethostname()[:128],
            rss_mb=self.last_rss_mb,
            cpu_percent=self.last_cpu_percent,
            uptime_s=time.monotonic() - self.started,
            loops=loops[:32],
            counters=dict(list(counters.items())[:256]),
            info=dict(list({**self.info, **self._clock_info()}.items())[:64]),
        )

    def _heartbeat(self) -> None:
        while not self.stop_event.is_set():
            try:
                self._stats_pub.put(self.stats())
            except Exception:
                log.exception("%s: heartbeat failed", self.sender)
            self.stop_event.wait(self.HEARTBEAT_S)

    # --- lifecycle ------------------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        """SIGTERM and SIGINT set the stop event (main thread only)."""
        stop_on_signals(self.stop_event, getattr(self, "sender", self.__class__.__name__))

    def wait(self, timeout: float | None = None) -> bool:
        """Block until stopped (or ``timeout``); True if stopped. From the main thread: see
        :func:`wait_for_stop`."""
        return wait_for_stop(self.stop_event, timeout)

    def close(self, timeout: float = 3.0) -> bool:
        self.stop_event.set()
        if self._hb is not None and self._hb is not threading.current_thread():
            self._hb.join(timeout=2.0)
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs:
            pub.undeclare()
        try:
            if self._token is not None:
                self._token.undeclare()
        except Exception as exc:
            log.debug("token undeclare: %s", exc)
        return close_session(self.session, timeout)

    def __enter__(self) -> ServiceNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def freeze_heap() -> None:
    """Move every object alive now (imports, numba's compiled kernels, the service as built) into
    the collector's permanent generation, once the service is built and before its loops keep time.
    A full collection of a robot agent's heap after warm-up walks ~125 000 objects: 80 ms with the
    GIL held on a loaded 2-core VM, every board (10 ms) and control (20 ms) tick of the process
    stalled behind it; after the freeze it walks what the loops allocate since (0.0 ms measured).
    The frozen objects are never freed — they are the service's for its lifetime anyway. What the
    build freed goes back to the system (:func:`mechalab.protocol.procstats.release_freed_heap`)."""
    gc.collect()
    gc.freeze()
    release_freed_heap()


def sync_clock(session: Any, fleet: str, clock: LabClock, timeout: float = 1.5) -> bool:
    """Adopt the lab clock (epoch, time scale) a service reports in its heartbeat; False if none
    was heard within ``timeout`` (the clock is left as it was)."""
    sub: Subscriber[ServiceStats] = Subscriber(session, keys.stats(fleet), ServiceStats, receiver="console",
                                               clock=clock, mode="latest")
    try:
        env = sub.wait_latest(lambda e: bool(e.body.info.get("clock")), timeout)
        if env is None:
            return False
        epoch, scale = (float(v) for v in env.body.info["clock"].split())
        clock.adopt(scale, epoch)
        return True
    finally:
        sub.undeclare()
