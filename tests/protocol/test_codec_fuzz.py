"""Hypothesis fuzzing of the decoder: random, truncated and mutated bytes, random msgpack values
(sealed with a valid checksum where they should reach the parser behind it).

The only exception ``decode`` may raise is ProtocolError — never KeyError, TypeError, ...
"""

from __future__ import annotations

import contextlib

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechalab.protocol.codec import CRC_BYTES, decode, encode, seal
from mechalab.protocol.errors import ProtocolError
from tests.helpers.samples import samples

VALID = [encode(m, sender="fuzz.0", seq=i, stamp=1.0) for i, m in enumerate(samples().values())]

msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=10), children, max_size=8),
    max_leaves=40,
)


def _decode_only_protocol_error(raw: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        decode(raw)


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=512))
def test_random_bytes(raw: bytes) -> None:
    _decode_only_protocol_error(raw)


@settings(max_examples=400)
@given(st.sampled_from(VALID), st.data())
def test_truncated_valid_messages(raw: bytes, data: st.DataObject) -> None:
    cut = data.draw(st.integers(0, len(raw) - 1))
    try:
        decode(raw[:cut])
    except ProtocolError:
        return
    raise AssertionError(f"a message truncated to {cut}/{len(raw)} bytes was accepted")


@settings(max_examples=600)
@given(st.sampled_from(VALID), st.data())
def test_mutated_valid_messages(raw: bytes, data: st.DataObject) -> None:
    buf = bytearray(raw)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    if bytes(buf) != raw:
        try:
            decode(bytes(buf))
        except ProtocolError:
            pass
        else:
            raise AssertionError("a corrupted message passed the checksum")


@settings(max_examples=600)
@given(st.sampled_from(VALID), st.data())
def test_mutated_then_resealed_messages(raw: bytes, data: st.DataObject) -> None:
    """Mutations behind a valid checksum (a sender's bug, not the wire's): the parser's own checks."""
    buf = bytearray(raw[:-CRC_BYTES])
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    _decode_only_protocol_error(seal(bytes(buf)))


@settings(max_examples=400)
@given(st.sampled_from(sorted({m.TAG for m in samples().values()})), msgpack_values)
def test_random_bodies_for_every_tag(tag: str, body: object) -> None:
    raw = seal(msgpack.packb([tag, 1, "fuzz", 0, 0, 0.0, body], use_bin_type=True))
    _decode_only_protocol_error(raw)


@settings(max_examples=300)
@given(st.lists(msgpack_values, min_size=7, max_size=7))
def test_random_envelopes(items: list[object]) -> None:
    _decode_only_protocol_error(seal(msgpack.packb(items, use_bin_type=True)))
