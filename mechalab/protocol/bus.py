"""The lab bus: Zenoh sessions, typed publishers and subscribers, presence.

Default transport (loopback only): one router at ``tcp/127.0.0.1:7447`` (``python -m
protocol.router``), services as peers that connect to it and listen on ``tcp/127.0.0.1:0`` (so
that peers behind the router gossip and also reach each other directly), multicast scouting off,
shared memory off.  Multi-host needs nothing but endpoints: ``LAB_ZENOH_CONNECT`` and
``LAB_ZENOH_LISTEN`` (or a json5 file in ``LAB_ZENOH_CONFIG``); Zenoh does the distribution.

Why shared memory is off: our payloads are small (a 64-robot pose frame is ~3 kB), loopback TCP
delivers them in ~0.1 ms, and SHM is a second delivery path with its own failure modes (payloads
over its 3 kB threshold were seen dropped under load elsewhere).  ``LAB_ZENOH_SHM=1`` turns it on;
``tests/protocol/test_bus_live.py`` checks large payloads either way.

Zenoh pitfalls designed around here:
* callbacks run on Zenoh's threads: ours only decode and hand off (deque/condition), never block,
  never call Zenoh; user callbacks run on a dispatcher thread;
* a control loop wants the newest sample only: ``mode="latest"`` keeps one, and never replaces a
  newer message of a sender by an older (reordered or duplicated) one;
* start child processes with ``spawn`` or exec (``subprocess``), never ``fork`` after a session
  is open;
* closing a session can hang if the peer side is gone: :func:`close_session` bounds it.
"""

from __future__ import annotations

import functools
import itertools
import json
import logging
import os
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Generic, Literal, TypeVar

import zenoh
import zenoh.ext as zext

from mechalab.protocol.clock import Clock
from mechalab.protocol.codec import Envelope, decode, encode
from mechalab.protocol.errors import ConfigError, ProtocolError
from mechalab.protocol.faults import FaultChain, FaultSpec
from mechalab.protocol.messages import Message
from mechalab.protocol.scheduler import SCHEDULER

__all__ = [
    "INCARNATION",
    "BusSettings",
    "Counters",
    "Presence",
    "Publisher",
    "Subscriber",
    "close_session",
    "open_session",
]

log = logging.getLogger("mechalab.bus")

INCARNATION = secrets.randbits(32)  # this process's incarnation number (see protocol.codec)
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"

M = TypeVar("M", bound=Message)


# --- settings ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BusSettings:
    """How to open a Zenoh session.  Build with :meth:`from_env`; override with ``replace``."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    multicast_scouting: bool = False
    shared_memory: bool = False
    lease_ms: int = 1000  # Zenoh's default is 10 s; 1 s lets a partition show within ~1 s
    config_file: Path | None = None
    user: str | None = None  # usrpwd identity, for a router with access control (LAB_ZENOH_USER)
    password: str | None = None
    fleet: str = "lab"

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> BusSettings:
        """``LAB_ZENOH_{MODE,CONNECT,LISTEN,MULTICAST,SHM,LEASE_MS,CONFIG,USER,PASSWORD}``, ``LAB_SECURE``
        and ``LAB_FLEET``.  The identity (user, password) is used only when ``LAB_SECURE`` is on
        (the default): a router without authentication refuses sessions that offer one."""
        env = dict(os.environ) if env is None else env
        s = cls()
        if "LAB_ZENOH_MODE" in env:
            mode = env["LAB_ZENOH_MODE"]
            if mode not in ("peer", "client", "router"):
                raise ConfigError(f"LAB_ZENOH_MODE={mode!r} must be peer, client or router")
            s = replace(s, mode=mode)  # type: ignore[arg-type]
        if "LAB_ZENOH_CONNECT" in env:
            s = replace(s, connect=_endpoints(env["LAB_ZENOH_CONNECT"], "LAB_ZENOH_CONNECT"))
        if "LAB_ZENOH_LISTEN" in env:
            s = replace(s, listen=_endpoints(env["LAB_ZENOH_LISTEN"], "LAB_ZENOH_LISTEN"))
        if "LAB_ZENOH_MULTICAST" in env:
            s = replace(s, multicast_scouting=_flag(env["LAB_ZENOH_MULTICAST"], "LAB_ZENOH_MULTICAST"))
        if "LAB_ZENOH_SHM" in env:
            s = replace(s, shared_memory=_flag(env["LAB_ZENOH_SHM"], "LAB_ZENOH_SHM"))
        if "LAB_ZENOH_LEASE_MS" in env:
            try:
                lease = int(env["LAB_ZENOH_LEASE_MS"])
            except ValueError:
                raise ConfigError(f"LAB_ZENOH_LEASE_MS={env['LAB_ZENOH_LEASE_MS']!r} is not an int") from None
            if not 100 <= lease <= 600_000:
                raise ConfigError(f"LAB_ZENOH_LEASE_MS={lease} outside [100, 600000]")
            s = replace(s, lease_ms=lease)
        if env.get("LAB_ZENOH_CONFIG"):
            path = Path(env["LAB_ZENOH_CONFIG"])
            if not path.is_file():
                raise ConfigError(f"LAB_ZENOH_CONFIG={str(path)!r}: no such file")
            s = replace(s, config_file=path)
        if env.get("LAB_ZENOH_USER") and _flag(env.get("LAB_SECURE", "1"), "LAB_SECURE"):
            if not env.get("LAB_ZENOH_PASSWORD"):
                raise ConfigError("LAB_ZENOH_USER is set but LAB_ZENOH_PASSWORD is not")
            s = replace(s, user=env["LAB_ZENOH_USER"], password=env["LAB_ZENOH_PASSWORD"])
        if "LAB_FLEET" in env:
            from mechalab.protocol.keys import chunk

            s = replace(s, fleet=chunk(env["LAB_FLEET"], "LAB_FLEET"))
        return s

    def with_identity(self, user: str) -> BusSettings:
        """These settings as ``user`` of the shipped credentials (``lab up --secure``'s router)."""
        name, password = credentials(user)
        return replace(self, user=name, password=password)

    def to_config(self) -> zenoh.Config:
        """The Zenoh config: the json5 file (if any) as base, our settings on top."""
        conf = zenoh.Config.from_file(str(self.config_file)) if self.config_file else zenoh.Config()
        if self.config_file:  # a credentials dictionary named relative to the config file
            dict_file = json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file"))
            if dict_file and not Path(dict_file).is_absolute():
                conf.insert_json5("transport/auth/usrpwd/dictionary_file",
                                  json.dumps(str((self.config_file.parent / dict_file).resolve())))
        if self.user:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password))
        conf.insert_json5("mode", json.dumps(self.mode))
        if self.mode != "router" or self.connect != (DEFAULT_ROUTER,):
            conf.insert_json5("connect/endpoints", json.dumps([e for e in self.connect if e]))
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("transport/shared_memory/enabled", json.dumps(self.shared_memory))
        conf.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        # a droppable message waits this long for room in a full queue before it is dropped (Zenoh's
        # default 1 ms): a consumer stalled for a few ms on a loaded 2-core machine (the recorder's
        # Python behind the GIL) made the router drop pose frames the recorder must keep
        conf.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop",
                          json.dumps(DROP_WAIT_US))
        return conf


DROP_WAIT_US = 10_000  # [µs] see BusSettings.to_config: late by 10 ms is still a frame; dropped is not
# [s] a caching publisher's heartbeat: a recovering subscriber learns of a lost last message this late
MISS_HEARTBEAT_S = 0.5


def _endpoints(value: str, what: str) -> tuple[str, ...]:
    eps = tuple(e.strip() for e in value.split(",") if e.strip())
    for e in eps:
        if "/" not in e:
            raise ConfigError(f"{what}: endpoint {e!r} must look like tcp/127.0.0.1:7447")
    return eps


def _flag(value: str, what: str) -> bool:
    v = value.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off", ""):
        return False
    raise ConfigError(f"{what}={value!r} must be 0/1/true/false")


def open_session(settings: BusSettings) -> zenoh.Session:
    try:
        return zenoh.open(settings.to_config())
    except zenoh.ZError as exc:
        raise ConfigError(
            f"cannot open a Zenoh {settings.mode} session (connect={list(settings.connect)}, "
            f"listen={list(settings.listen)}): {exc}"
        ) from None


def close_session(session: zenoh.Session, timeout: float = 3.0) -> bool:
    """Close ``session`` within ``timeout`` wall seconds; returns False (and logs) if it hung."""
    done = threading.Event()

    def _close() -> None:
        try:
            session.close()
        except Exception as exc:  # closing twice or a transport error: nothing left to do
            log.debug("session close: %s", exc)
        finally:
            done.set()

    threading.Thread(target=_close, name="zenoh-close", daemon=True).start()
    if not done.wait(timeout):
        log.warning("Zenoh session did not close within %.1f s; leaving it to process exit", timeout)
        return False
    return True


# --- counters ------------------------------------------------------------------------------------
class Counters:
    """Thread-safe named counters, reported in the service heartbeat."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._c: dict[str, int] = {}

    def inc(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._c[name] = self._c.get(name, 0) + n

    def get(self, name: str) -> int:
        with self._lock:
            return self._c.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._c)


# --- shared decoding ---------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _decode_shared(payload: bytes, msg_type: type[Message] | tuple[type[Message], ...]) -> Envelope[Any]:
    """Decoding is a pure function of the bytes: subscribers of one process (e.g. the robots a
    process hosts, each with its own subscription to the pose broadcast) share one decode of the
    same payload.  Envelopes and bodies are immutable.  Bad bytes raise every time (not cached)."""
    return decode(payload, msg_type)


# The lab router's access-control config (``LAB_SECURE=1`` and no LAB_ZENOH_CONFIG of its own)
# and the usrpwd dictionary it names.
ROUTER_CONFIG = Path(__file__).resolve().parent / "secure" / "router.json5"
CREDENTIALS = ROUTER_CONFIG.parent / "credentials.txt"


def all_credentials() -> dict[str, str]:
    """user -> password, from the router's credentials dictionary (``user:password`` lines)."""
    out = {}
    for line in CREDENTIALS.read_text().splitlines():
        name, sep, pw = line.partition(":")
        if sep and name.strip():
            out[name.strip()] = pw.strip()
    return out


def credentials(user: str) -> tuple[str, str]:
    """(user, password) of one identity of the shipped credentials dictionary."""
    creds = all_credentials()
    if user not in creds:
        raise ConfigError(f"{CREDENTIALS}: no identity {user!r}")
    return user, creds[user]


# --- publisher -----------------------------------------------------------------------------------
# Sequence numbers continue per (sender, key) for the whole process: a second publisher with the
# same identity (one CLI call after another in one interpreter) must not restart at 0, or a
# subscriber's duplicate filter drops its first messages as repeats of the earlier publisher's.
_SEQ: dict[tuple[str, str], itertools.count[int]] = {}
_SEQ_LOCK = threading.Lock()


def _sequence(sender: str, key: str) -> itertools.count[int]:
    with _SEQ_LOCK:
        return _SEQ.setdefault((sender, key), itertools.count())


class Publisher(Generic[M]):
    """Typed publisher: stamps sender, incarnation, sequence number and lab time, then encodes."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        msg_type: type[M],
        *,
        sender: str,
        clock: Clock,
        express: bool = True,
        priority: zenoh.Priority | None = None,
        block: bool = False,
        cache: int = 0,
    ) -> None:
        """``cache`` > 0: keep the last ``cache`` messages for subscribers that recover what the
        transport dropped (``Subscriber(recover=True)``; Zenoh's advanced pub/sub: numbered samples,
        heartbeats, a queryable cache)."""
        self.key = key
        self.msg_type = msg_type
        self.sender = sender
        self.clock = clock
        self._seq = _sequence(sender, key)
        self._lock = threading.Lock()
        congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        if cache > 0:
            self._pub: zenoh.Publisher | zext.AdvancedPublisher = zext.declare_advanced_publisher(
                session, key, express=express, priority=priority, congestion_control=congestion,
                cache=zext.CacheConfig(max_samples=cache),
                sample_miss_detection=zext.MissDetectionConfig(heartbeat=MISS_HEARTBEAT_S),
                publisher_detection=True)
        else:
            self._pub = session.declare_publisher(key, express=express, priority=priority,
                                                  congestion_control=congestion)

    def put(self, msg: M, stamp: float | None = None) -> int:
        """Publish ``msg``; returns its sequence number."""
        if not isinstance(msg, self.msg_type):
            raise ProtocolError(f"{self.key}: publisher of {self.msg_type.__name__} got {type(msg).__name__}")
        with self._lock:
            seq = next(self._seq)
        raw = encode(msg, sender=self.sender, seq=seq, stamp=self.clock.now() if stamp is None else stamp,
                     incarnation=INCARNATION)
        self._pub.put(raw)
        return seq

    def undeclare(self) -> None:
        try:
            self._pub.undeclare()
        except Exception as exc:  # already closed with the session
            log.debug("publisher undeclare: %s", exc)


# --- subscriber ----------------------------------------------------------------------------------
Mode = Literal["latest", "latest_per_key", "queue"]
Order = Literal["newest", "dedupe", "all"]


@dataclass
class _SenderTrack:
    inc: int
    seq: int
    stamp: float
    seen: deque[int] = field(default_factory=lambda: deque(maxlen=256))


class Subscriber(Generic[M]):
    """Typed subscriber with a fault layer on receive and an ordering policy.

    ``mode``: ``latest`` keeps only the newest message, ``latest_per_key`` the newest per sample
    key (e.g. ``robot/*/truth``), ``queue`` a bounded FIFO (oldest dropped and counted when full).
    ``order``: ``newest`` drops anything not newer than what this sender already delivered
    (reordered, duplicated); ``dedupe`` drops exact duplicates only; ``all`` keeps everything.
    Counters (``rx.<name>.*``): received, accepted, rejected (bad bytes), stale, duplicate,
    overflow, and the fault chain's own counts.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        msg_type: type[M] | tuple[type[M], ...],
        *,
        receiver: str,
        clock: Clock,
        mode: Mode = "latest",
        order: Order = "newest",
        maxlen: int = 4096,
        faults: FaultSpec | None = None,
        counters: Counters | None = None,
        name: str | None = None,
        on_message: Callable[[Envelope[M]], None] | None = None,
        recover: bool = False,
    ) -> None:
        """``recover``: ask a caching publisher (``Publisher(cache=N)``) for the messages the
        transport dropped on the way here (a router's full queue to a stalled consumer), so a
        subscriber that must keep every message does; what its cache no longer holds is counted
        as ``rx.<name>.unrecovered``."""
        self.key = key
        self.msg_type = msg_type
        self.receiver = receiver
        self.clock = clock
        self.mode = mode
        self.order = order
        self.faults = faults or FaultSpec()
        self.counters = counters or Counters()
        self.name = name or key.rsplit("/", 1)[-1]
        self.last_error: str = ""
        self._cv = threading.Condition()
        self._latest: Envelope[M] | None = None
        self._per_key: dict[str, Envelope[M]] = {}
        self._queue: deque[tuple[str, Envelope[M]]] = deque()
        self._maxlen = maxlen
        self._version = 0  # bumps on every accepted message (wait_newer)
        self._senders: dict[str, _SenderTrack] = {}
        self._chains: dict[str, FaultChain | None] = {}
        self._closed = False
        self._dispatch: deque[Envelope[M]] = deque()
        self._on_message = on_message
        self._dispatcher: threading.Thread | None = None
        if on_message is not None:
            self._dispatcher = threading.Thread(target=self._dispatch_loop, name=f"sub-{self.name}", daemon=True)
            self._dispatcher.start()
        self._miss_listener: Any = None
        if recover:
            adv = zext.declare_advanced_subscriber(session, key, self._on_sample,
                                                   recovery=zext.RecoveryConfig(heartbeat=True),
                                                   subscriber_detection=True)
            self._miss_listener = adv.sample_miss_listener(self._on_miss)
            self._sub: zenoh.Subscriber[None] | zext.AdvancedSubscriber[None] = adv
        else:
            self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_miss(self, miss: zext.Miss) -> None:
        self.counters.inc(f"rx.{self.name}.unrecovered", int(miss.nb))
        log.warning("%s: %d message(s) from %s lost beyond the publisher's cache", self.key, miss.nb, miss.source)

    # Zenoh thread: no blocking, no Zenoh calls
    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            self.counters.inc(f"rx.{self.name}.received")
            if key not in self._chains:
                self._chains[key] = self.faults.chain_for(key, self.receiver)
            chain = self._chains[key]
            if chain is None:
                self._deliver(key, payload)
                return
            for d in chain.process(payload):
                if d.delay <= 0.0:
                    self._deliver(key, d.payload)
                else:
                    when = time.monotonic() + d.delay / self.clock.time_scale
                    SCHEDULER.at(when, lambda k=key, p=d.payload: self._deliver(k, p))
        except Exception:  # never let an exception escape into Zenoh's thread
            log.exception("%s: subscriber callback failed", self.key)

    def _deliver(self, key: str, payload: bytes) -> None:
        if self._closed:
            return
        try:
            env: Envelope[M] = _decode_shared(payload, self.msg_type)
        except ProtocolError as exc:
            self.counters.inc(f"rx.{self.name}.rejected")
            self.last_error = str(exc)
            log.debug("%s: rejected: %s", key, exc)
            return
        with self._cv:
            verdict = self._admit(env)
            if verdict != "ok":
                self.counters.inc(f"rx.{self.name}.{verdict}")
                return
            if self.mode == "latest":
                self._latest = env
            elif self.mode == "latest_per_key":
                self._per_key[key] = env
            else:
                if len(self._queue) >= self._maxlen:
                    self._queue.popleft()
                    self.counters.inc(f"rx.{self.name}.overflow")
                self._queue.append((key, env))
            self._version += 1
            self._cv.notify_all()
        self.counters.inc(f"rx.{self.name}.accepted")
        if self._on_message is not None:
            with self._cv:
                self._dispatch.append(env)
                self._cv.notify_all()

    def _admit(self, env: Envelope[M]) -> str:
        """Ordering policy: 'ok', 'stale' or 'duplicate' (called with the lock held)."""
        if self.order == "all":
            return "ok"
        tr = self._senders.get(env.sender)
        if tr is None or (env.incarnation != tr.inc and env.stamp >= tr.stamp):
            self._senders[env.sender] = _SenderTrack(env.incarnation, env.seq, env.stamp, deque([env.seq], maxlen=256))
            return "ok"
        if env.incarnation != tr.inc:
            return "stale"  # a late packet of the sender's previous life
        if self.order == "newest":
            if env.seq > tr.seq:
                tr.seq, tr.stamp = env.seq, env.stamp
                return "ok"
            return "duplicate" if env.seq == tr.seq else "stale"
        if env.seq in tr.seen:
            return "duplicate"
        tr.seen.append(env.seq)
        if env.seq > tr.seq:
            tr.seq, tr.stamp = env.seq, env.stamp
        return "ok"

    def _dispatch_loop(self) -> None:
        assert self._on_message is not None
        while True:
            with self._cv:
                while not self._dispatch and not self._closed:
                    self._cv.wait()
                if self._closed and not self._dispatch:
                    return
                env = self._dispatch.popleft()
            try:
                self._on_message(env)
            except Exception:
                log.exception("%s: on_message handler failed", self.key)

    # consumer side
    def latest(self) -> Envelope[M] | None:
        with self._cv:
            return self._latest

    def latest_per_key(self) -> dict[str, Envelope[M]]:
        with self._cv:
            return dict(self._per_key)

    def drain(self) -> list[Envelope[M]]:
        with self._cv:
            out = [e for _, e in self._queue]
            self._queue.clear()
            return out

    def drain_with_keys(self) -> list[tuple[str, Envelope[M]]]:
        with self._cv:
            out = list(self._queue)
            self._queue.clear()
            return out

    def get(self, timeout: float | None = None) -> Envelope[M] | None:
        """Pop the oldest queued message, waiting up to ``timeout`` wall seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while not self._queue:
                remaining = None if deadline is None else deadline - time.monotonic()
                if (remaining is not None and remaining <= 0) or self._closed:
                    return None
                self._cv.wait(remaining)
            return self._queue.popleft()[1]

    def wait_newer(self, version: int, timeout: float) -> int:
        """Block until a message newer than ``version`` was accepted; returns the new version."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while self._version <= version and not self._closed:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cv.wait(remaining)
            return self._version

    def wait_latest(self, pred: Callable[[Envelope[M]], bool], timeout: float) -> Envelope[M] | None:
        """The first latest message for which ``pred`` holds, waiting up to ``timeout`` wall
        seconds (None if none did)."""
        deadline = time.monotonic() + timeout
        version = 0
        while time.monotonic() < deadline:
            version = self.wait_newer(version, deadline - time.monotonic())
            env = self.latest()
            if env is not None and pred(env):
                return env
        return None

    def fault_counts(self) -> dict[str, int]:
        """What the fault layer did on this subscription, summed over its keys."""
        out: dict[str, int] = {}
        for chain in list(self._chains.values()):
            if chain is not None:
                for k, v in chain.counts.items():
                    out[f"rx.{self.name}.fault.{k}"] = out.get(f"rx.{self.name}.fault.{k}", 0) + v
        return out

    @property
    def version(self) -> int:
        with self._cv:
            return self._version

    def undeclare(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        try:
            self._sub.undeclare()
        except Exception as exc:  # session already closed
            log.debug("subscriber undeclare: %s", exc)


# --- presence ------------------------------------------------------------------------------------
class Presence:
    """Watches liveliness tokens under a key expression: who is alive, and join/leave events."""

    def __init__(self, session: zenoh.Session, key: str, on_change: Callable[[str, bool], None] | None = None) -> None:
        self.key = key
        self._cv = threading.Condition()
        self._alive: dict[str, float] = {}  # key -> monotonic time it appeared
        self.events: deque[tuple[float, str, bool]] = deque(maxlen=1024)
        self._on_change = on_change
        self._sub = session.liveliness().declare_subscriber(key, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        up = sample.kind == zenoh.SampleKind.PUT
        with self._cv:
            if up:
                self._alive.setdefault(key, time.monotonic())
            else:
                self._alive.pop(key, None)
            self.events.append((time.monotonic(), key, up))
            self._cv.notify_all()
        if self._on_change is not None:
            try:
                self._on_change(key, up)
            except Exception:
                log.exception("presence on_change failed")

    def alive(self) -> set[str]:
        with self._cv:
            return set(self._alive)

    def wait_until(self, predicate: Callable[[set[str]], bool], timeout: float) -> bool:
        """Block until ``predicate(alive keys)`` holds or ``timeout`` wall seconds passed."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while not predicate(set(self._alive)):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cv.wait(remaining)
            return True

    def undeclare(self) -> None:
        try:
            self._sub.undeclare()
        except Exception as exc:
            log.debug("presence undeclare: %s", exc)


def declare_token(session: zenoh.Session, key: str) -> Any:
    """Declare a liveliness token (presence); it disappears when undeclared or the process dies."""
    return session.liveliness().declare_token(key)


def alive_now(session: zenoh.Session, key: str, timeout: float = 1.0) -> set[str]:
    """One-shot query of the liveliness tokens alive under ``key``."""
    out: set[str] = set()
    replies: Iterable[Any] = session.liveliness().get(key, timeout=timeout)
    for reply in replies:
        if reply.ok is not None:
            out.add(str(reply.ok.key_expr))
    return out
