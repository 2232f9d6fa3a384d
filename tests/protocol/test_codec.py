"""Codec: round trip of every message type; every kind of bad input is one clear ProtocolError;
every single-bit corruption and every truncation is caught by the checksum."""

from __future__ import annotations

import math

import msgpack
import pytest

from mechalab.protocol.codec import MAX_MESSAGE_BYTES, decode, encode, seal
from mechalab.protocol.errors import ProtocolError
from mechalab.protocol.messages import MESSAGE_TYPES, Ack, PoseFrame, RobotCommand, RobotPose
from tests.helpers.samples import samples

SAMPLES = samples()


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip_every_message_type(name: str) -> None:
    msg = SAMPLES[name]
    raw = encode(msg, sender="test.0", seq=41, stamp=12.25, incarnation=7)
    env = decode(raw)
    assert env.body == msg
    assert type(env.body) is type(msg)
    assert (env.tag, env.version, env.sender, env.incarnation, env.seq, env.stamp) == (
        msg.TAG, msg.VERSION, "test.0", 7, 41, 12.25)


def test_every_type_has_a_sample_and_unique_tag() -> None:
    assert {m.TAG for m in SAMPLES.values()} == set(MESSAGE_TYPES)


def _raw(tag="ack", version=1, sender="s", inc=0, seq=0, stamp=0.0, body=None) -> bytes:  # noqa: ANN001
    body = {"cmd_id": 1, "ok": True, "state": "RUN"} if body is None else body
    return seal(msgpack.packb([tag, version, sender, inc, seq, stamp, body], use_bin_type=True))


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        (b"", "empty payload"),
        (b"\xc1", "shorter than an envelope and its checksum"),
        (msgpack.packb(["ack", 1, "s", 0, 0, 0.0, {}]), "checksum mismatch"),  # an unsealed envelope
        (seal(b"\xc1"), "not a msgpack message"),
        (seal(msgpack.packb({"a": 1})), "envelope must be an array of 7"),
        (seal(msgpack.packb([1, 2, 3])), "array of 3"),
        (_raw(tag="nope"), "unknown message tag 'nope'"),
        (_raw(version=2), "newer than this build understands"),
        (_raw(version=0), "schema version must be a positive int"),
        (_raw(version=True), "schema version must be a positive int"),
        (_raw(sender="bad sender!"), "bad sender"),
        (_raw(seq=-1), "bad seq"),
        (_raw(inc=2**40), "bad incarnation"),
        (_raw(stamp=1), "bad stamp"),
        (_raw(stamp=math.nan), "bad stamp"),
        (_raw(body=[1]), "body must be a map"),
        (_raw(body={"cmd_id": 1, "ok": 1, "state": "RUN"}), "field 'ok'"),
        (_raw(body={"cmd_id": -3, "ok": True, "state": "RUN"}), "field 'cmd_id'"),
        (_raw(body={"cmd_id": 1, "ok": True, "state": "RUN", "extra": 1}), "field 'extra'"),
        (_raw(body={"cmd_id": 1, "ok": True}), "field 'state'"),
        (seal(msgpack.packb(["ack", 1, "s", 0, 0, 0.0, {}]) + b"\x00"), "not a msgpack message"),
        (seal(msgpack.packb(msgpack.ExtType(5, b"xx"))), "extension type 5"),
        (b"\x00" * (MAX_MESSAGE_BYTES + 1), "MAX_MESSAGE_BYTES"),
    ],
)
def test_bad_bytes_raise_protocol_error_saying_what(raw: bytes, needle: str) -> None:
    with pytest.raises(ProtocolError) as ei:
        decode(raw)
    assert needle in str(ei.value)


def test_range_and_size_limits_are_enforced() -> None:
    ok = PoseFrame(frame=0, capture_time=0.0, period=0.04, processing_time=0.0, poses=[]).model_dump()
    bad_theta = dict(ok, poses=[{"id": 1, "x": 0.0, "y": 0.0, "theta": math.inf}])
    with pytest.raises(ProtocolError, match=r"poses\.0\.theta"):
        decode(_raw(tag="pose_frame", body=bad_theta))
    bad_id = dict(ok, poses=[{"id": 300, "x": 0.0, "y": 0.0, "theta": 0.0}])
    with pytest.raises(ProtocolError, match=r"poses.0.id.*less than or equal to 254"):
        decode(_raw(tag="pose_frame", body=bad_id))
    dup = dict(ok, poses=[{"id": 1, "x": 0.0, "y": 0.0, "theta": 0.0}] * 2)
    with pytest.raises(ProtocolError, match="unique"):
        decode(_raw(tag="pose_frame", body=dup))
    too_many = dict(ok, poses=[{"id": i % 255, "x": 0.0, "y": 0.0, "theta": 0.0} for i in range(300)])
    with pytest.raises(ProtocolError, match="at most 255"):
        decode(_raw(tag="pose_frame", body=too_many))


def test_cross_field_rules() -> None:
    with pytest.raises(ValueError, match="needs field 'task'"):
        RobotCommand(cmd_id=1, action="task")
    with pytest.raises(ProtocolError, match="needs 'gains', 'limits' or 'reference'"):
        decode(_raw(tag="robot_cmd", body={"cmd_id": 1, "action": "params"}))


def test_expect_restricts_types() -> None:
    raw = encode(Ack(cmd_id=1, ok=True, state="RUN"), sender="a", seq=0, stamp=0.0)
    assert decode(raw, Ack).body.cmd_id == 1
    with pytest.raises(ProtocolError, match="where pose_frame was expected"):
        decode(raw, PoseFrame)


def test_encode_rejects_bad_envelope() -> None:
    msg = Ack(cmd_id=1, ok=True, state="RUN")
    with pytest.raises(ProtocolError, match="sender"):
        encode(msg, sender="", seq=0, stamp=0.0)
    with pytest.raises(ProtocolError, match="seq"):
        encode(msg, sender="a", seq=-1, stamp=0.0)
    with pytest.raises(ProtocolError, match="stamp"):
        encode(msg, sender="a", seq=0, stamp=math.inf)
    big = PoseFrame(frame=0, capture_time=0.0, period=0.0, processing_time=0.0,
                    poses=[RobotPose(id=i, x=0.0, y=0.0, theta=0.0) for i in range(200)])
    assert len(encode(big, sender="a", seq=0, stamp=0.0)) < 16_000  # a full fleet frame stays small


@pytest.mark.parametrize("name", ["pose_frame", "manip_state", "robot_cmd"])
def test_every_single_bit_flip_and_truncation_is_rejected(name: str) -> None:
    """Without the checksum about half of these decoded to a valid message with a wrong value."""
    msg = next(m for m in SAMPLES.values() if name == m.TAG)
    raw = encode(msg, sender="test.0", seq=41, stamp=12.25)
    for bit in range(len(raw) * 8):
        bad = bytearray(raw)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(ProtocolError):
            decode(bytes(bad))
    for cut in range(1, len(raw)):
        with pytest.raises(ProtocolError):
            decode(raw[:cut])
