"""The cc2500 radio link: packets, CRC, airtime, half duplex (no acknowledgement).

Packet (variable length mode, address check on): ``[length][address][payload...][CRC-16]`` with
length = 1 + len(payload) ≤ 63 (the 64-byte FIFO holds length, address and payload) and the
CC2500's CRC-16 (polynomial 0x8005, initial value 0xFFFF, MSB first) over length, address and
payload.  On air a packet is preceded by a 4-byte preamble and a 4-byte sync word; at 256 kbps
a full 61-byte payload takes ≈ 2.3 ms.

Half duplex: a radio cannot receive while it transmits.  :class:`HalfDuplex` keeps a radio's own
transmit intervals; a packet whose airtime overlaps one of them is lost at that receiver.
There is no acknowledgement and no retransmission: loss is for the watchdog to handle.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import crcmod

from mechalab.protocol.errors import LinkError

__all__ = ["HalfDuplex", "RadioPacket", "airtime", "build_packet", "crc16_cc2500", "parse_packet"]

BITRATE = 256_000  # [bit/s] seed: cc2500 256 kbps
PREAMBLE = 4  # [B]
SYNC = 4  # [B]
MAX_PAYLOAD = 61  # [B] 64-byte FIFO minus length, address (and the payload's own 'type' is inside)
BROADCAST = 0xFF

crc16_cc2500 = crcmod.mkCrcFun(0x18005, initCrc=0xFFFF, rev=False, xorOut=0x0000)


@dataclass(frozen=True)
class RadioPacket:
    address: int
    payload: bytes


def build_packet(address: int, payload: bytes) -> bytes:
    if not 0 <= address <= 255:
        raise LinkError(f"radio address {address} outside [0, 255]")
    if len(payload) > MAX_PAYLOAD:
        raise LinkError(f"radio payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes([1 + len(payload), address]) + payload
    return body + crc16_cc2500(body).to_bytes(2, "big")


def parse_packet(packet: bytes) -> RadioPacket:
    """Check length and CRC; raises :class:`LinkError` saying which failed."""
    if len(packet) < 4:
        raise LinkError(f"radio packet of {len(packet)} bytes is too short")
    length = packet[0]
    if length < 1 or length > MAX_PAYLOAD + 1 or len(packet) != length + 3:
        raise LinkError(f"radio length byte {length} does not match a packet of {len(packet)} bytes")
    body, crc = packet[:-2], int.from_bytes(packet[-2:], "big")
    if crc16_cc2500(body) != crc:
        raise LinkError("radio CRC mismatch")
    return RadioPacket(packet[1], bytes(packet[2:-2]))


def airtime(packet_len: int) -> float:
    """[s] on air for a packet of ``packet_len`` bytes (length..CRC), with preamble and sync."""
    return (PREAMBLE + SYNC + packet_len) * 8 / BITRATE


class HalfDuplex:
    """A radio's own transmissions, to tell which incoming packets it could not hear."""

    def __init__(self, keep: int = 64) -> None:
        self.tx: deque[tuple[float, float]] = deque(maxlen=keep)
        self.busy_until = 0.0

    def transmit(self, t: float, packet_len: int) -> tuple[float, float]:
        """Start a transmission at ``t`` (or when the radio's previous one ends); its interval."""
        start = max(t, self.busy_until)
        end = start + airtime(packet_len)
        self.busy_until = end
        self.tx.append((start, end))
        return start, end

    def heard(self, start: float, end: float) -> bool:
        """Could this radio receive a packet on air over [start, end]?"""
        return all(end <= a or start >= b for a, b in self.tx)
