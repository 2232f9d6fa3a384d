"""A live service's recording over the bus (``mechalab.protocol.rerun_bus``) and the one process
that writes it (``mechalab.services.console.rerun_writer``): what a service logs is what the
``.rrd`` holds; a bad record is refused with its reason and the rest written; nothing goes before
the writer is there, the scene goes again to a writer that comes back, and what is held is bounded."""

from __future__ import annotations

import threading
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import msgpack
import numpy as np
import pytest

from mechalab.protocol.clock import LabClock
from mechalab.protocol.codec import Envelope
from mechalab.protocol.errors import ProtocolError
from mechalab.protocol.messages import RERUN_BATCH_BYTES, RerunBatch
from mechalab.protocol.recording import RecordingSettings, archetypes
from mechalab.protocol.rerun_bus import (
    BATCH_BYTES,
    HOLD_BYTES,
    BusRecording,
    Logged,
    decode_records,
    encode_record,
)
from mechalab.protocol.rerun_log import log_fleet_frame, log_scene


class Wire:
    """A publisher that keeps what it is given."""

    def __init__(self) -> None:
        self.sent: list[RerunBatch] = []

    def put(self, msg: RerunBatch) -> int:
        self.sent.append(msg)
        return len(self.sent)


def _bus(writer_up: bool = True, **kw: Any) -> tuple[BusRecording, Wire]:
    wire = Wire()
    return BusRecording(wire, "robots-1-2", "fleet", batch_s=3600.0, writer_up=writer_up, **kw), wire  # type: ignore[arg-type]


def _records(wire: Wire) -> list[Any]:
    return [r for b in wire.sent for r in decode_records(b.records)]


def _envelope(b: RerunBatch, seq: int) -> Envelope[RerunBatch]:
    return Envelope("rerun_batch", 1, "robots.1-2", 7, seq, 0.0, b)


def _writer(tmp_path: Path) -> Any:
    from mechalab.services.console.rerun_writer import RerunWriter

    node = SimpleNamespace(fleet="t", subscriber=lambda *a, **k: None, add_stats_hook=lambda hook: None,
                           stop_event=threading.Event(), clock=LabClock())
    return RerunWriter(node, RecordingSettings("save", "run-bus", tmp_path))  # type: ignore[arg-type]


def test_what_a_service_logs_is_what_its_recording_holds(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rec, wire = _bus()
    rr = archetypes(rec)
    ids = [1, 2]
    log_scene(rec, [-1.0, -1.0, 1.0, 1.0], np.array([[0.2, 0.3, 0.1]]), ids)
    poses = np.array([[0.1, 0.2, 0.3], [-0.4, 0.5, -1.0]])
    errors = []
    for k in range(5):
        log_fleet_frame(rec, 0.1 * k, ids, truth=poses + 0.01 * k, estimate=poses, reference=poses)
        errors.append(0.001 * k)
        rec.log("plots/position_error/1", rr.Scalars(np.float64(errors[-1])))
    rec.log("camera/image", rr.EncodedImage(contents=b"\xff\xd8jpeg", media_type="image/jpeg"))
    rec.log("camera/detections", rr.Clear(recursive=False))
    rec.log("mechalab/note", rr.TextLog("hello", level=rr.TextLogLevel.WARN))
    rec.flush()
    assert len(wire.sent) == 1 and rec.records == len(_records(wire)) > 20
    # the records carry the thread's time context, as rerun's set_time is per thread
    scalars = [r for r in _records(wire) if r.entity == "plots/position_error/1" and r.logged.archetype == "Scalars"]
    assert [r.times for r in scalars] == [[("lab_time", "duration", 0.1 * k)] for k in range(5)]
    assert [r.logged.args[0] for r in scalars] == errors

    writer = _writer(tmp_path)
    for seq, b in enumerate(wire.sent):
        writer.write(_envelope(b, seq))
    writer.send_all_series()  # the held time series (sent as columns every flush_s; here at once)
    assert writer.refused == 0 and writer.records == rec.records
    for stream in writer.streams.values():
        stream.flush(timeout_sec=5.0)
        stream.disconnect()
    path = tmp_path / "run-bus" / "robots-1-2.rrd"
    reader = RrdReader(path)
    assert [r.recording_id for r in reader.recordings()] == ["run-bus"] and reader.blueprints()
    chunks = list(reader.stream())
    paths = {str(c.entity_path) for c in chunks}
    assert {"/world/arena", "/world/obstacles", "/world/robots/truth", "/world/robots/truth/heading",
            "/world/robots/reference", "/plots/position_error/1", "/camera/image", "/mechalab/note"} <= paths, paths
    # the time series as logged: every value at its lab time
    rows = [c.to_record_batch() for c in chunks if str(c.entity_path) == "/plots/position_error/1" and not c.is_static]
    got = sorted((t.total_seconds(), v[0]) for rb in rows for t, v in zip(
        rb.column("lab_time").to_pylist(), rb.column("Scalars:scalars").to_pylist(), strict=True))
    assert got == [(pytest.approx(0.1 * k), pytest.approx(errors[k])) for k in range(5)]


def test_a_bad_record_is_refused_with_its_reason_and_the_rest_of_its_batch_is_written(tmp_path: Path) -> None:
    good = encode_record({"lab_time": ("duration", 1.0)}, "plots/v/1", Logged("Scalars", "", (0.5,), {}), False)

    def packed(item: Any) -> bytes:
        return msgpack.packb(item, use_bin_type=True)

    bad = {
        "not an archetype": packed([[], "e", False, "Mesh3D", "", [], {}]),
        "not a constructor": packed([[], "e", False, "Scalars", "__class__", [1.0], {}]),
        "object array": packed([[], "e", False, "Scalars", "", [{"nd": "|O", "shape": [1], "data": b"\0" * 8}], {}]),
        "size mismatch": packed([[], "e", False, "Scalars", "", [{"nd": "<f8", "shape": [4], "data": b"\0" * 8}], {}]),
        "bad time": packed([[["lab_time", "wallclock", 1.0]], "e", False, "Scalars", "", [1.0], {}]),
        "bad kwarg": packed([[], "e", False, "Scalars", "", [], {"__init__": 1}]),
        "extension type": msgpack.packb(msgpack.ExtType(3, b"x")),
        "rerun refuses": packed([[], "e", False, "Points2D", "", [], {"no_such_field": [1.0]}]),
    }
    body = msgpack.Packer().pack_array_header(len(bad) + 2) + good + b"".join(bad.values()) + good
    decoded = list(decode_records(body))
    assert [isinstance(r, ProtocolError) for r in decoded] == [False] + [True] * (len(bad) - 1) + [False, False]
    assert "Mesh3D" in str(decoded[1]) and "constructor" in str(decoded[2]) and "extension" in str(decoded[7])
    writer = _writer(tmp_path)
    writer.write(_envelope(RerunBatch(service="svc", records=body), 0))
    writer.send_all_series()
    assert writer.refused == len(bad) and writer.records == 2  # rerun's own refusal too, the rest written
    assert list(decode_records(b"\xc1")) and isinstance(next(iter(decode_records(b"\xc1"))), ProtocolError)


def test_nothing_goes_before_the_writer_is_there_and_a_writer_that_comes_back_gets_the_scene_again() -> None:
    rec, wire = _bus(writer_up=False)
    rr = archetypes(rec)
    rec.log("world/arena", rr.LineStrips2D([[[0.0, 0.0], [1.0, 0.0]]]), static=True)
    rec.set_time("lab_time", duration=0.5)
    rec.log("plots/v/1", rr.Scalars(0.1))
    rec.flush()
    assert wire.sent == []  # held: no writer yet
    rec.writer_seen("lab/t/alive/rerun/0", True)
    rec.flush()
    assert [r.entity for r in _records(wire)] == ["world/arena", "plots/v/1"]
    rec.writer_seen("lab/t/alive/rerun/0", False)  # the writer restarts
    rec.log("plots/v/1", rr.Scalars(0.2))
    rec.flush()
    assert len(wire.sent) == 1
    rec.writer_seen("lab/t/alive/rerun/0", True)
    rec.flush()
    assert [r.entity for r in _records(wire)[2:]] == ["world/arena", "plots/v/1"]  # the scene first


def test_what_is_held_for_an_absent_writer_is_bounded_and_keeps_the_scene() -> None:
    rec, wire = _bus(writer_up=False)
    rr = archetypes(rec)
    rec.log("world/arena", rr.LineStrips2D([[[0.0, 0.0], [1.0, 0.0]]]), static=True)
    block = np.zeros(1000)  # ~8 kB a record
    n = 3 * HOLD_BYTES // block.nbytes
    for k in range(n):
        rec.set_time("lab_time", duration=float(k))
        rec.log("plots/block", rr.Scalars(block))
    assert rec.dropped > 0
    rec.writer_seen("k", True)
    rec.flush()
    got = _records(wire)
    assert got[0].entity == "world/arena" and len(got) == 1 + n - rec.dropped
    assert [r.times[0][2] for r in got[1:]] == [float(k) for k in range(rec.dropped, n)]  # the newest kept
    assert all(len(b.records) <= RERUN_BATCH_BYTES for b in wire.sent) and len(wire.sent) > 1
    assert sum(len(b.records) for b in wire.sent) <= HOLD_BYTES + BATCH_BYTES


def test_the_stand_in_archetypes_are_only_those_the_writer_replays() -> None:
    import rerun

    rec, _ = _bus()
    rr = archetypes(rec)
    from mechalab.protocol.rerun_bus import ARCHETYPES

    assert all(hasattr(rerun, name) for name in ARCHETYPES)
    with pytest.raises(AttributeError, match="Mesh3D"):
        rr.Mesh3D  # noqa: B018
    with pytest.raises(TypeError):
        rec.log("e", "not an archetype")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="over a batch"):
        rec.log("e", rr.EncodedImage(contents=b"x" * (BATCH_BYTES + 1)))
    assert archetypes(object()) is rerun
