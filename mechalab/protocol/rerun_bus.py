"""A service's Rerun recording over the bus: the services log, one process writes.

rerun-sdk costs a process ~65 MB of RSS (its native SDK, pyarrow and the archetypes' Python), more
than any service's own work; issue 16 bounds a service at 150 MB. So a live service logs into a
:class:`BusRecording` — the few calls of :class:`rerun.RecordingStream` the services make (``log``,
``set_time``, ``flush``, ``disconnect``), with the archetypes of :data:`ARCHETYPES` built by
:data:`archetypes` as plain records — and the Rerun writer
(:mod:`mechalab.services.console.rerun_writer`, the one process that imports rerun-sdk) replays
them into the run's ``<service>.rrd`` (or the viewer) with rerun's own archetypes.

A record is ``[times, entity, static, archetype, constructor, args, kwargs]``: ``times`` the
thread's time context when it was logged (``set_time`` is per thread, as rerun's is), ``constructor``
``""`` (the archetype's ``__init__``) or ``"from_fields"`` (a partial update). NumPy arrays travel
as ``{"nd": dtype, "shape": [...], "data": bytes}``. :func:`decode_records` checks every record
(archetype and constructor named here, numeric dtypes only, sizes that match) and names what is
wrong; the writer refuses that record and goes on.

Batches go when ``BATCH_S`` has passed (a timer thread, so the last instant of a quiet rig is not
held back), when ``BATCH_BYTES`` are pending, and on ``flush``; the bus drops them rather than block
a service's loop (a recording is for watching: the recorder's database is what keeps everything).
They go only while the writer is there (its liveliness token, :meth:`BusRecording.writer_seen`):
until it comes, a service holds up to ``HOLD_BYTES`` (the oldest records beyond that dropped and
counted, the static ones — the scene — kept), so a run's first seconds and its scene are in the
file whichever process started first; a writer that comes back (restarted) is sent the static
records again.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, NamedTuple

import msgpack
import numpy as np

from mechalab.protocol.errors import ProtocolError
from mechalab.protocol.messages import RERUN_BATCH_BYTES, RerunBatch

if TYPE_CHECKING:
    from mechalab.protocol.bus import Publisher

__all__ = ["ARCHETYPES", "BusRecording", "Logged", "Record", "archetypes", "decode_records", "encode_record"]

log = logging.getLogger(__name__)

ARCHETYPES = frozenset({"Arrows2D", "Clear", "EncodedImage", "LineStrips2D", "LineStrips3D", "Points2D",
                        "Points3D", "Scalars", "SeriesLines", "TextLog"})
CONSTRUCTORS = frozenset({"", "from_fields"})
BATCH_S = 0.25  # [s] a record waits at most this long for its batch (plus the timer's wake-up)
BATCH_BYTES = 96 * 1024  # [B] a batch goes at once past this (well under RERUN_BATCH_BYTES)
HOLD_BYTES = 1024 * 1024  # [B] held while no writer is there (a few seconds of a fleet)
MAX_DEPTH = 6  # nested lists of an archetype's argument (strips of points of coordinates: 3)


class Logged(NamedTuple):
    """An archetype as a service logs it: which one, how it is built, with what."""

    archetype: str
    constructor: str
    args: tuple[Any, ...]
    kwargs: dict[str, Any]


class _Archetype:
    """``Points2D(...)`` / ``Points2D.from_fields(...)``, as rerun's, building a :class:`Logged`."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __call__(self, *args: Any, **kwargs: Any) -> Logged:
        return Logged(self.name, "", args, kwargs)

    def from_fields(self, **kwargs: Any) -> Logged:
        return Logged(self.name, "from_fields", (), kwargs)


class _TextLogLevel:
    """rerun.TextLogLevel's names (rerun takes the level as its string)."""

    CRITICAL, ERROR, WARN, INFO, DEBUG, TRACE = "CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE"


class _Archetypes:
    """What a service's logging code calls ``rr``: the archetypes of :data:`ARCHETYPES`."""

    TextLogLevel = _TextLogLevel

    def __init__(self) -> None:
        for name in ARCHETYPES:
            setattr(self, name, _Archetype(name))

    def __getattr__(self, name: str) -> Any:  # only what ARCHETYPES names exists
        raise AttributeError(f"{name} is not an archetype a service logs over the bus ({sorted(ARCHETYPES)})")


archetypes: Any = _Archetypes()


# --- records ---------------------------------------------------------------------------------------
class Record(NamedTuple):
    times: list[tuple[str, str, float | int]]  # (timeline, "duration" | "sequence", value)
    entity: str
    static: bool
    logged: Logged


def _pack_value(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise TypeError(f"an array of {obj.dtype} does not go to a recording")
        a = np.ascontiguousarray(obj)
        return {"nd": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"a {type(obj).__name__} does not go to a recording")


def encode_record(times: dict[str, tuple[str, float | int]], entity: str, logged: Logged, static: bool) -> bytes:
    """One record's msgpack bytes (arrays by value: the caller may reuse its buffers)."""
    return msgpack.packb([[[k, kind, v] for k, (kind, v) in times.items()], entity, static, logged.archetype,
                          logged.constructor, list(logged.args), logged.kwargs], default=_pack_value,
                         use_bin_type=True)


def _unpack_value(v: Any, depth: int = 0) -> Any:
    if depth > MAX_DEPTH:
        raise ProtocolError(f"an argument nested deeper than {MAX_DEPTH}")
    if isinstance(v, dict):
        if set(v) == {"nd", "shape", "data"}:
            return _array(v)
        return {_name(k): _unpack_value(x, depth + 1) for k, x in v.items()}
    if isinstance(v, list):
        return [_unpack_value(x, depth + 1) for x in v]
    if isinstance(v, _Ext):
        raise ProtocolError(f"msgpack extension type {v.code} in a record")
    if v is None or isinstance(v, bool | int | float | str | bytes):
        return v
    raise ProtocolError(f"a {type(v).__name__} in a record")


def _array(v: dict[str, Any]) -> np.ndarray:
    try:
        dtype = np.dtype(v["nd"])
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"array dtype {v['nd']!r}: {exc}") from exc
    shape = v["shape"]
    if dtype.kind not in "biuf" or not isinstance(shape, list) or len(shape) > 4 or not all(
            isinstance(n, int) and 0 <= n <= RERUN_BATCH_BYTES for n in shape):
        raise ProtocolError(f"array of {dtype} shaped {shape!r}")
    data = v["data"]
    if not isinstance(data, bytes) or len(data) != dtype.itemsize * math.prod(shape):
        raise ProtocolError(f"array {dtype}{tuple(shape)} with {len(data) if isinstance(data, bytes) else '?'} bytes")
    return np.frombuffer(data, dtype).reshape(shape)


def _name(k: Any) -> str:
    if not isinstance(k, str) or not k.isidentifier() or k.startswith("_"):  # a field's name, never a dunder
        raise ProtocolError(f"argument name {k!r}")
    return k


def decode_records(raw: bytes) -> Iterable[Record | ProtocolError]:
    """The records of a batch in order; a record that fails its checks comes as the error naming why
    (the others still come: one bad record costs that record)."""
    try:
        items = msgpack.unpackb(raw, raw=False, strict_map_key=True, max_bin_len=RERUN_BATCH_BYTES,
                                ext_hook=_no_ext)
    except Exception as exc:
        yield ProtocolError(f"batch is not msgpack: {exc}")
        return
    if not isinstance(items, list):
        yield ProtocolError(f"batch is a {type(items).__name__}, not a list of records")
        return
    for item in items:
        try:
            yield _record(item)
        except ProtocolError as exc:
            yield exc


class _Ext(NamedTuple):
    """A msgpack extension type where a record has a value: refused with its record, not the batch."""

    code: int


def _no_ext(code: int, data: bytes) -> Any:
    return _Ext(code)


def _record(item: Any) -> Record:
    if isinstance(item, _Ext):
        raise ProtocolError(f"a record is a msgpack extension type ({item.code})")
    if not isinstance(item, list) or len(item) != 7:
        raise ProtocolError("a record is [times, entity, static, archetype, constructor, args, kwargs]")
    times, entity, static, arch, ctor, args, kwargs = item
    if not isinstance(entity, str) or not 0 < len(entity) <= 200:
        raise ProtocolError(f"entity path {entity!r}")
    if arch not in ARCHETYPES:
        raise ProtocolError(f"{entity}: archetype {arch!r} (not one of {sorted(ARCHETYPES)})")
    if ctor not in CONSTRUCTORS or not isinstance(static, bool):
        raise ProtocolError(f"{entity}: constructor {ctor!r}, static {static!r}")
    if not isinstance(args, list) or not isinstance(kwargs, dict):
        raise ProtocolError(f"{entity}: args {type(args).__name__}, kwargs {type(kwargs).__name__}")
    out_times: list[tuple[str, str, float | int]] = []
    for t in times if isinstance(times, list) else [None]:
        if not (isinstance(t, list) and len(t) == 3 and isinstance(t[0], str) and t[1] in ("duration", "sequence")
                and isinstance(t[2], int | float) and not isinstance(t[2], bool) and math.isfinite(t[2])):
            raise ProtocolError(f"{entity}: time {t!r}")
        out_times.append((t[0], t[1], t[2]))
    return Record(out_times, entity, static, Logged(arch, ctor, tuple(_unpack_value(a) for a in args),
                                                    {_name(k): _unpack_value(v) for k, v in kwargs.items()}))


# --- the service's side ------------------------------------------------------------------------------
class BusRecording:
    """What a live service logs into: rerun.RecordingStream's calls the services make, batched
    onto the bus for the Rerun writer. Thread-safe; ``set_time`` is per thread, as rerun's."""

    archetypes = archetypes

    def __init__(self, publisher: Publisher[RerunBatch], service: str, blueprint: str = "", flush_s: float = 1.0,
                 batch_s: float = BATCH_S, writer_up: bool = True) -> None:
        """``writer_up``: False when a presence watch will call :meth:`writer_seen` (held till then)."""
        self.publisher = publisher
        self.service, self.blueprint, self.flush_s = service, blueprint, flush_s
        self.batch_s = batch_s
        self._times = threading.local()
        self._lock = threading.Lock()
        self._pending: list[tuple[bytes, bool]] = []  # (record, static)
        self._bytes = 0
        self._statics: dict[str, bytes] = {}  # entity -> its latest static record (sent again to a new writer)
        self._writer = threading.Event()
        self._sent = False  # some writer has had the statics
        if writer_up:
            self._writer.set()
        self.batches = self.records = self.dropped = 0
        self.presence: Any = None  # the writer's presence watch (start_recording's), undeclared on disconnect
        self._closed = threading.Event()
        self._timer = threading.Thread(target=self._send_on_time, name=f"rerun-{service}", daemon=True)
        self._timer.start()

    def writer_seen(self, _key: str, up: bool) -> None:
        """The Rerun writer's presence changed (a :class:`~mechalab.protocol.bus.Presence` callback)."""
        if not up:
            self._writer.clear()
            return
        with self._lock:
            if self._sent:  # a writer again (restarted): the scene first
                again = [(raw, True) for raw in self._statics.values()]
                self._pending[:0] = again
                self._bytes += sum(len(r) for r, _ in again)
        self._writer.set()

    def _context(self) -> dict[str, tuple[str, float | int]]:
        ctx = getattr(self._times, "ctx", None)
        if ctx is None:
            ctx = self._times.ctx = {}
        return ctx  # type: ignore[no-any-return]

    def set_time(self, timeline: str, *, duration: float | None = None, sequence: int | None = None) -> None:
        if (duration is None) == (sequence is None):
            raise ValueError("set_time takes one of duration, sequence")
        self._context()[timeline] = ("duration", float(duration)) if duration is not None else (
            "sequence", int(sequence))  # type: ignore[arg-type]

    def reset_time(self) -> None:
        self._context().clear()

    def log(self, entity: str, logged: Logged, *, static: bool = False) -> None:
        if not isinstance(logged, Logged):
            raise TypeError(f"{entity}: log takes an archetype of BusRecording.archetypes, not {type(logged).__name__}")
        raw = encode_record({} if static else self._context(), entity, logged, static)
        if len(raw) > BATCH_BYTES:
            raise ValueError(f"{entity}: a {logged.archetype} of {len(raw)} B is over a batch's {BATCH_BYTES} B")
        with self._lock:
            if static:
                self._statics[entity] = raw
            self._pending.append((raw, static))
            self._bytes += len(raw)
            if self._bytes > HOLD_BYTES:  # no writer for a while: the oldest go, the scene stays
                keep = [p for p in self._pending if p[1]]
                rest = [p for p in self._pending if not p[1]]
                while rest and self._bytes > HOLD_BYTES // 2:
                    self._bytes -= len(rest.pop(0)[0])
                    self.dropped += 1
                self._pending = keep + rest
            full = self._bytes >= BATCH_BYTES
        if full:
            self._send()

    def _send(self) -> None:
        if not self._writer.is_set():
            return
        while True:
            with self._lock:  # at most BATCH_BYTES a message (the held records go in several)
                n, size = 0, 0
                while n < len(self._pending) and (n == 0 or size + len(self._pending[n][0]) <= BATCH_BYTES):
                    size += len(self._pending[n][0])
                    n += 1
                batch, self._pending = self._pending[:n], self._pending[n:]
                self._bytes -= size
                if batch:
                    self._sent = True
            if not batch:
                return
            body = b"".join([_array_header(len(batch)), *(raw for raw, _ in batch)])  # the records, as packed
            try:
                self.publisher.put(RerunBatch(service=self.service, blueprint=self.blueprint,  # type: ignore[arg-type]
                                              flush_s=self.flush_s, records=body))
            except Exception as exc:  # the bus closing under a last flush: the recording loses its tail
                self.dropped += len(batch)
                log.debug("%s: %d records not sent: %s", self.service, len(batch), exc)
                return
            self.batches += 1
            self.records += len(batch)

    def _send_on_time(self) -> None:
        while not self._closed.wait(self.batch_s):
            self._send()

    def flush(self, timeout_sec: float = 0.0) -> None:
        self._send()

    def disconnect(self) -> None:
        self._closed.set()
        self._timer.join(timeout=2 * self.batch_s + 1.0)
        self._send()
        if self.presence is not None:
            self.presence.undeclare()


def _array_header(n: int) -> bytes:
    """msgpack's header of an array of ``n`` items (the items packed already)."""
    packer = msgpack.Packer()
    return packer.pack_array_header(n)  # type: ignore[no-any-return]
