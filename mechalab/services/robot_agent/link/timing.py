"""How long frames take on each link, from their true encoded size."""

from __future__ import annotations

from mechalab.services.robot_agent.link.cc2500 import airtime, build_packet
from mechalab.services.robot_agent.link.frames import CommandFrame, TelemetryFrame
from mechalab.services.robot_agent.link.serial_framing import encode_frame

__all__ = ["BAUD", "BITS_PER_BYTE", "frame_wire_time", "serial_time"]

BAUD = 115_200  # [bit/s]
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop


def serial_time(nbytes: int, baud: int = BAUD) -> float:
    """[s] for ``nbytes`` at ``baud`` 8N1."""
    return nbytes * BITS_PER_BYTE / baud


def _sample(kind: str) -> bytes:
    if kind == "command":
        return CommandFrame(1, 1, 0.0, 0.0).pack()
    return TelemetryFrame(1, 0, (0, 0), 0.0, (0.0, 0.0), 0.0, (200,) * 8, 12000, 0, 1, 1, (0.0, 0.0),
                          (0.0, 0.0)).pack()


def frame_wire_time(kind: str, link: str) -> float:
    """[s] a ``command`` or ``telemetry`` frame takes on ``rs232``, ``cc2500`` or ``ideal``."""
    payload = _sample(kind)
    if link == "rs232":
        return serial_time(len(encode_frame(payload)))
    if link == "cc2500":
        return airtime(len(build_packet(1, payload)))
    return 0.0
