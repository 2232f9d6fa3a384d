"""msgpack codec: envelope + typed body.

Wire layout, one msgpack array of seven items followed by the CRC-32 of those bytes::

    [tag: str, version: int, sender: str, incarnation: int, seq: int, stamp: float, body: map] crc32

The CRC (zlib's, 4 bytes big-endian) is there because the fault layer corrupts payloads, as a
radio or a bad cable would: without it about half of all single-bit flips still decode to a
valid message with a wrong value in it (measured on a pose frame: 868 of 1944), which a
controller would act on. CRC-32 detects every burst of up to 32 bits.

``incarnation`` is a random 32-bit number drawn when the sending process starts; with ``seq`` it
lets a receiver order messages of one sender and notice that the sender restarted (its ``seq``
begins again).  Decoding checks the size, the checksum, the msgpack syntax, the envelope, the tag,
the schema version and then the body against its model; any failure is one :class:`ProtocolError`
whose text says what was wrong.  No pickle, no eval, no msgpack extension types.

Example::

    >>> from mechalab.protocol.messages import Ack
    >>> raw = encode(Ack(cmd_id=7, robot=3, ok=True, state="RUN"), sender="robot_agent.3", seq=1, stamp=2.5)
    >>> env = decode(raw)
    >>> env.body.cmd_id, env.sender, env.seq
    (7, 'robot_agent.3', 1)
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import msgpack
from pydantic import ValidationError

from mechalab.protocol.errors import ProtocolError
from mechalab.protocol.messages import MESSAGE_TYPES, Message

__all__ = ["MAX_MESSAGE_BYTES", "Envelope", "decode", "encode", "seal"]

MAX_MESSAGE_BYTES = 256 * 1024  # [B] a pose frame of 254 robots is ~10 kB; camera images never ride the bus
CRC_BYTES = 4
_SENDER = re.compile(r"^[A-Za-z0-9_.\-/]{1,64}$")

M = TypeVar("M", bound=Message)


@dataclass(frozen=True, slots=True)
class Envelope(Generic[M]):
    """A decoded message with its envelope fields."""

    tag: str
    version: int
    sender: str
    incarnation: int
    seq: int
    stamp: float
    body: M


def encode(msg: Message, *, sender: str, seq: int, stamp: float, incarnation: int = 0) -> bytes:
    """Encode ``msg`` with its envelope.  Raises :class:`ProtocolError` for a bad envelope value."""
    if not msg.TAG:
        raise ProtocolError(f"{type(msg).__name__} has no TAG; only Message subclasses go on the wire")
    if not _SENDER.match(sender):
        raise ProtocolError(f"sender {sender!r} must match {_SENDER.pattern}")
    if not (0 <= seq < 2**63):
        raise ProtocolError(f"seq {seq} outside [0, 2**63)")
    if not (0 <= incarnation < 2**32):
        raise ProtocolError(f"incarnation {incarnation} outside [0, 2**32)")
    if not math.isfinite(stamp):
        raise ProtocolError(f"stamp {stamp} is not finite")
    body = msg.model_dump(mode="python")
    raw = seal(msgpack.packb([msg.TAG, msg.VERSION, sender, incarnation, seq, float(stamp), body],
                             use_bin_type=True))
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"{msg.TAG} encodes to {len(raw)} bytes > MAX_MESSAGE_BYTES={MAX_MESSAGE_BYTES}")
    return raw


def seal(packed: bytes) -> bytes:
    """``packed`` with its CRC-32 trailer: what goes on the wire (tools and tests that build raw
    envelopes by hand seal them to reach the checks behind the checksum)."""
    return packed + zlib.crc32(packed).to_bytes(CRC_BYTES, "big")


def _no_ext(code: int, data: bytes) -> Any:
    raise ProtocolError(f"msgpack extension type {code} is not allowed")


def decode(raw: bytes | bytearray | memoryview, expect: type[M] | tuple[type[M], ...] | None = None) -> Envelope[M]:
    """Decode bytes into an :class:`Envelope`; ``expect`` restricts the accepted message types."""
    n = len(raw)
    if n == 0:
        raise ProtocolError("empty payload")
    if n > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"payload of {n} bytes > MAX_MESSAGE_BYTES={MAX_MESSAGE_BYTES}")
    data = bytes(raw)
    if n <= CRC_BYTES:
        raise ProtocolError(f"payload of {n} bytes is shorter than an envelope and its checksum")
    packed, crc = data[:-CRC_BYTES], int.from_bytes(data[-CRC_BYTES:], "big")
    if zlib.crc32(packed) != crc:
        raise ProtocolError("checksum mismatch: the payload was corrupted on the way (or is not a mechalab message)")
    try:
        obj = msgpack.unpackb(
            packed,
            raw=False,
            use_list=True,
            strict_map_key=True,
            ext_hook=_no_ext,
            timestamp=0,
        )
    except ProtocolError:
        raise
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as exc:
        # ExtraData, FormatError, StackError, UnicodeDecodeError, OutOfData all land here
        raise ProtocolError(f"not a msgpack message ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, list) or len(obj) != 7:
        what = f"array of {len(obj)}" if isinstance(obj, list) else type(obj).__name__
        raise ProtocolError(f"envelope must be an array of 7 items, got {what}")
    tag, version, sender, inc, seq, stamp, body = obj
    if not isinstance(tag, str):
        raise ProtocolError(f"envelope tag must be a string, got {type(tag).__name__}")
    cls = MESSAGE_TYPES.get(tag)
    if cls is None:
        raise ProtocolError(f"unknown message tag {tag[:40]!r}; known: {', '.join(sorted(MESSAGE_TYPES))}")
    if type(version) is not int or version < 1:
        raise ProtocolError(f"{tag}: schema version must be a positive int, got {version!r}")
    if version > cls.VERSION:
        raise ProtocolError(
            f"{tag}: schema version {version} is newer than this build understands (<= {cls.VERSION}); "
            "upgrade this service"
        )
    if version < cls.VERSION:
        raise ProtocolError(f"{tag}: schema version {version} is no longer supported (this build: {cls.VERSION})")
    if not isinstance(sender, str) or not _SENDER.match(sender):
        raise ProtocolError(f"{tag}: bad sender {str(sender)[:80]!r}")
    if type(inc) is not int or not (0 <= inc < 2**32):
        raise ProtocolError(f"{tag} from {sender}: bad incarnation {inc!r}")
    if type(seq) is not int or not (0 <= seq < 2**63):
        raise ProtocolError(f"{tag} from {sender}: bad seq {seq!r}")
    if type(stamp) is not float or not math.isfinite(stamp):
        raise ProtocolError(f"{tag} from {sender}: bad stamp {stamp!r}")
    if expect is not None:
        allowed = expect if isinstance(expect, tuple) else (expect,)
        if cls not in allowed:
            names = ", ".join(c.TAG for c in allowed)
            raise ProtocolError(f"got {tag} from {sender} where {names} was expected")
    if not isinstance(body, dict):
        raise ProtocolError(f"{tag} from {sender}: body must be a map, got {type(body).__name__}")
    try:
        msg = cls.model_validate(body)
    except ValidationError as exc:
        raise ProtocolError(f"{tag} from {sender}: {_describe(exc)}") from None
    except RecursionError:
        raise ProtocolError(f"{tag} from {sender}: body nested too deeply") from None
    return Envelope(tag, version, sender, inc, seq, stamp, msg)  # type: ignore[arg-type]


def _describe(exc: ValidationError) -> str:
    """First three errors as 'field.path: message (got value)'."""
    parts = []
    for err in exc.errors(include_url=False)[:3]:
        loc = ".".join(str(p) for p in err["loc"]) or "<body>"
        got = repr(err.get("input"))
        if len(got) > 60:
            got = got[:57] + "..."
        parts.append(f"field {loc!r}: {err['msg']} (got {got})")
    more = exc.error_count() - len(parts)
    if more > 0:
        parts.append(f"and {more} more error(s)")
    return "; ".join(parts)
