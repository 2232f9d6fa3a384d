"""RS232 framing: COBS-encoded (payload + CRC-16/CCITT-FALSE), each frame ended by a 0x00 byte.

COBS makes 0x00 a reliable frame delimiter, so a receiver that starts mid-stream or loses bytes
resynchronizes at the next zero.  The decoder rejects — and counts — frames whose COBS encoding
is broken, whose CRC does not match, that are too short to hold a CRC, or that grow past
``max_frame`` bytes without a delimiter (runaway garbage); it never raises on input bytes.
"""

from __future__ import annotations

import binascii
from collections import Counter

from cobs import cobs

__all__ = ["FrameDecoder", "crc16_ccitt", "encode_frame"]

MAX_FRAME = 96  # [B] longest encoded frame we accept (telemetry: 61 + 2 CRC + COBS overhead)


def crc16_ccitt(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(payload: bytes) -> bytes:
    """COBS(payload + CRC16 big-endian) + 0x00."""
    body = payload + crc16_ccitt(payload).to_bytes(2, "big")
    return cobs.encode(body) + b"\x00"


class FrameDecoder:
    """Streaming decoder: ``feed(bytes)`` -> list of valid payloads; ``counts`` says what was dropped."""

    def __init__(self, max_frame: int = MAX_FRAME) -> None:
        self.buf = bytearray()
        self.max_frame = max_frame
        self.counts: Counter[str] = Counter()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes]:
        out: list[bytes] = []
        start = 0
        while True:
            z = data.find(b"\x00", start)
            if z < 0:
                self._append(data[start:])
                return out
            self._append(data[start:z])
            frame = bytes(self.buf)
            discarding = self._discarding
            self.buf.clear()
            self._discarding = False
            start = z + 1
            if discarding:
                continue
            if not frame:
                continue  # idle delimiter
            payload = self._decode(frame)
            if payload is not None:
                out.append(payload)

    def _append(self, part: bytes) -> None:
        if self._discarding:
            return
        self.buf += part
        if len(self.buf) > self.max_frame:
            self.counts["oversize"] += 1
            self.buf.clear()
            self._discarding = True

    def _decode(self, frame: bytes) -> bytes | None:
        try:
            body = cobs.decode(frame)
        except cobs.DecodeError:
            self.counts["cobs_errors"] += 1
            return None
        if len(body) < 3:
            self.counts["truncated"] += 1
            return None
        payload, crc = body[:-2], int.from_bytes(body[-2:], "big")
        if crc16_ccitt(payload) != crc:
            self.counts["crc_errors"] += 1
            return None
        self.counts["frames"] += 1
        return payload

    @property
    def rejected(self) -> int:
        c = self.counts
        return c["cobs_errors"] + c["truncated"] + c["crc_errors"] + c["oversize"]
