"""The cc2500 radio link between a robot's off-board high level and its low level, over Zenoh.

Each robot has its own channel (its id); the controller's radio has address 0, the robot's its id.
A packet goes on the bus as a :class:`~mechalab.protocol.messages.RadioFrame` (length, address, payload,
CRC-16) stamped with the lab time its transmission starts; the receiver has it once its airtime
has passed (by lab time, when it is next read), and drops it if the CRC fails (the fault layer
may have corrupted it), if it is addressed elsewhere, or if the receiving radio was itself
transmitting meanwhile (half duplex).
There is no acknowledgement.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

from mechalab.protocol import keys
from mechalab.protocol.clock import Clock
from mechalab.protocol.codec import Envelope
from mechalab.protocol.errors import LinkError
from mechalab.protocol.messages import RadioFrame
from mechalab.services.robot_agent.link.cc2500 import HalfDuplex, airtime, build_packet, parse_packet

__all__ = ["RadioLink"]

CONTROLLER = 0  # address of the off-board controller's radio


class _Radio:
    def __init__(self, address: int) -> None:
        self.address = address
        self.half = HalfDuplex()
        self.air: list[tuple[float, float, bytes]] = []  # packets on air or arrived: (start, end, bytes)
        self.counts: Counter[str] = Counter()
        self.lock = threading.Lock()


class RadioLink:
    kind = "cc2500"

    def __init__(self, robot: int, node: Any, clock: Clock) -> None:
        """``node``: the robot's :class:`~mechalab.protocol.node.ServiceNode` (its bus identity)."""
        self.robot = robot
        self.clock = clock
        self.channel = robot
        self.high = _Radio(CONTROLLER)
        self.low = _Radio(robot)
        fleet = node.fleet
        self._pub_down = node.publisher(keys.radio(fleet, self.channel, robot), RadioFrame)
        self._pub_up = node.publisher(keys.radio(fleet, self.channel, CONTROLLER), RadioFrame)
        self._sub_down = node.subscriber(keys.radio(fleet, self.channel, robot), RadioFrame, mode="queue", order="all",
                                         name=f"radio{robot}down", on_message=lambda env: self._arrive(self.low, env))
        self._sub_up = node.subscriber(keys.radio(fleet, self.channel, CONTROLLER), RadioFrame, mode="queue",
                                       order="all", name=f"radio{robot}up",
                                       on_message=lambda env: self._arrive(self.high, env))

    def _send(self, radio: _Radio, dest: int, payload: bytes, pub: Any) -> None:
        packet = build_packet(dest, payload)
        with radio.lock:
            start, _ = radio.half.transmit(self.clock.now(), len(packet))
            radio.counts["tx_frames"] += 1
        pub.put(RadioFrame(channel=self.channel, packet=packet), stamp=start)

    def _arrive(self, radio: _Radio, env: Envelope[RadioFrame]) -> None:
        """A packet came off the bus: it is on air from env.stamp for its airtime, and is received
        (or not) when that ends — decided when the radio is next read, by lab time, so that a
        late-running thread never delays a packet beyond its airtime."""
        packet = env.body.packet
        start = env.stamp
        with radio.lock:
            radio.air.append((start, start + airtime(len(packet)), packet))

    def _take(self, radio: _Radio) -> list[tuple[float, bytes]]:
        """Packets whose airtime has ended by now, received by ``radio``: each with that end."""
        now = self.clock.now()
        out = []
        with radio.lock:
            keep = []
            for start, end, packet in radio.air:
                if end > now:
                    keep.append((start, end, packet))
                    continue
                if not radio.half.heard(start, end):
                    radio.counts["half_duplex_lost"] += 1
                    continue
                try:
                    pkt = parse_packet(packet)
                except LinkError:
                    radio.counts["crc_errors"] += 1
                    continue
                if pkt.address != radio.address:
                    radio.counts["not_for_us"] += 1
                    continue
                radio.counts["rx_frames"] += 1
                out.append((end, pkt.payload))
            radio.air[:] = keep
        return sorted(out)

    def high_send(self, payload: bytes) -> None:
        self._send(self.high, self.robot, payload, self._pub_down)

    def low_send(self, payload: bytes) -> None:
        self._send(self.low, CONTROLLER, payload, self._pub_up)

    def high_receive(self) -> list[bytes]:
        return [p for _, p in self._take(self.high)]

    def low_receive(self) -> list[bytes]:
        return [p for _, p in self._take(self.low)]

    def high_receive_timed(self) -> list[tuple[float, bytes]]:
        """Packets the high level received, each with the lab time its airtime ended."""
        return self._take(self.high)

    def low_receive_timed(self) -> list[tuple[float, bytes]]:
        """Packets the low level received, each with the lab time its airtime ended."""
        return self._take(self.low)

    def counters(self) -> dict[str, int]:
        h, lo = self.high.counts, self.low.counts
        faults = {**self._sub_down.fault_counts(), **self._sub_up.fault_counts()}
        lost_fault = sum(v for k, v in faults.items() if k.endswith("dropped"))
        return {
            "tx_frames": h["tx_frames"] + lo["tx_frames"],
            "rx_frames": h["rx_frames"] + lo["rx_frames"],
            "rx_rejected": h["crc_errors"] + lo["crc_errors"],
            "crc_errors": h["crc_errors"] + lo["crc_errors"],
            "lost": lost_fault + h["half_duplex_lost"] + lo["half_duplex_lost"],
        }

    def close(self) -> None:
        self._sub_down.undeclare()
        self._sub_up.undeclare()
