"""The RS232 link between a robot's high-level (Atom) and low-level (DSP) controller: a real pty.

The high-level side opens the pty's slave with pyserial at 115200 8N1 (as it would /dev/ttyS0);
the low-level side is the master end.  Each frame takes its true wire time: a direction of the
line is busy until its previous frame's last bit, and a frame becomes readable at the far end
when its last bit would have arrived (``serial_time``, scaled by the lab's ``time_scale``).  The
bytes cross the pty when sent; the receiving end releases them to its decoder in line order as
their frames come due — a serial line cannot reorder, so a delayed frame holds back the ones
behind it.  Faults (bit errors, loss, delay) from the fault spec, keyed by ``keys.serial_link``,
act on the encoded bytes, so corrupted frames reach the decoder and are rejected by COBS or CRC.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import threading
from collections import Counter, deque
from collections.abc import Callable

import serial

from mechalab.protocol.clock import Clock
from mechalab.protocol.faults import FaultChain
from mechalab.services.robot_agent.link.serial_framing import FrameDecoder, encode_frame
from mechalab.services.robot_agent.link.timing import BAUD, serial_time

__all__ = ["Rs232Link"]

log = logging.getLogger("mechalab.rs232")


class _Direction:
    """One direction of the line: pacing, faults, what is due at the far end, counters."""

    def __init__(self, name: str, clock: Clock, faults: FaultChain | None, baud: int) -> None:
        self.name = name
        self.clock = clock
        self.faults = faults
        self.baud = baud
        self.busy_until = -1e18  # [s lab]
        self.due: deque[list[float]] = deque()  # [arrival lab time, bytes] in line order
        self.pending = bytearray()  # bytes that crossed the pty but are not due yet
        self.counts: Counter[str] = Counter()
        self.lock = threading.Lock()

    def send(self, payload: bytes, write: Callable[[bytes], int]) -> None:
        frame = encode_frame(payload)
        now = self.clock.now()
        with self.lock:
            start = max(now, self.busy_until)
            end = start + serial_time(len(frame), self.baud)
            self.busy_until = end
            self.counts["tx_frames"] += 1
            self.counts["tx_bytes"] += len(frame)
        deliveries = [(0.0, frame)] if self.faults is None else list(self.faults.process(frame))
        if not deliveries:
            self.counts["lost"] += 1
        for extra, data in deliveries:
            written = write(data)
            if written:
                self.due.append([end + extra, written])

    def release(self, read: Callable[[], bytes]) -> list[tuple[float, bytes]]:
        """The bytes whose frames have arrived by now (reads what the pty holds), in line order,
        each chunk with the lab time its last bit arrived."""
        data = read()
        if data:
            self.pending += data
        now = self.clock.now()
        out: list[tuple[float, bytes]] = []
        while self.due and self.due[0][0] <= now and self.pending:
            at, n = self.due[0][0], int(self.due[0][1])
            if n > len(self.pending):  # not all crossed yet (cannot happen after a complete write)
                self.due[0][1] = n - len(self.pending)
                n = len(self.pending)
            else:
                self.due.popleft()
            out.append((at, bytes(self.pending[:n])))
            del self.pending[:n]
        return out


class Rs232Link:
    kind = "rs232"

    def __init__(self, robot: int, clock: Clock, faults_down: FaultChain | None = None,
                 faults_up: FaultChain | None = None, baud: int = BAUD) -> None:
        self.robot = robot
        self.master, slave = os.openpty()
        self.device = os.ttyname(slave)
        self.port = serial.Serial(self.device, baudrate=baud, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                                  stopbits=serial.STOPBITS_ONE, timeout=0, write_timeout=0)
        os.close(slave)
        os.set_blocking(self.master, False)
        self.down = _Direction("down", clock, faults_down, baud)
        self.up = _Direction("up", clock, faults_up, baud)
        self.high_decoder = FrameDecoder()  # frames the high level receives (telemetry)
        self.low_decoder = FrameDecoder()  # frames the low level receives (commands)
        self._closed = False

    # high-level side: pyserial on the slave
    def high_send(self, payload: bytes) -> None:
        self.down.send(payload, self._write_high)

    def _write_high(self, data: bytes) -> int:
        if self._closed:
            return 0
        try:
            return int(self.port.write(data) or 0)
        except (serial.SerialException, OSError) as exc:
            self.down.counts["write_errors"] += 1
            log.debug("robot %d: serial write failed: %s", self.robot, exc)
            return 0

    def _read_high(self) -> bytes:
        try:
            waiting = self.port.in_waiting
            return self.port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError):
            return b""

    def high_receive(self) -> list[bytes]:
        return [f for _, f in self.high_receive_timed()]

    def high_receive_timed(self) -> list[tuple[float, bytes]]:
        """Frames the high level received, each with the lab time its last bit arrived."""
        if self._closed:
            return []
        return [(at, f) for at, data in self.up.release(self._read_high) for f in self.high_decoder.feed(data)]

    # low-level side: the pty master
    def low_send(self, payload: bytes) -> None:
        self.up.send(payload, self._write_low)

    def _write_low(self, data: bytes) -> int:
        if self._closed:
            return 0
        try:
            return os.write(self.master, data)
        except OSError as exc:
            if exc.errno != errno.EAGAIN:
                log.debug("robot %d: pty write failed: %s", self.robot, exc)
            self.up.counts["write_errors"] += 1
            return 0

    def _read_low(self) -> bytes:
        chunks = []
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:  # EAGAIN: nothing more now
                break
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks)

    def low_receive(self) -> list[bytes]:
        return [f for _, f in self.low_receive_timed()]

    def low_receive_timed(self) -> list[tuple[float, bytes]]:
        """Frames the low level received, each with the lab time its last bit arrived (the board
        runs at 1 kHz: it acts on a command from that millisecond on)."""
        if self._closed:
            return []
        return [(at, f) for at, data in self.down.release(self._read_low) for f in self.low_decoder.feed(data)]

    # counters for telemetry
    def counters(self) -> dict[str, int]:
        hd, ld = self.high_decoder.counts, self.low_decoder.counts
        return {
            "tx_frames": self.down.counts["tx_frames"] + self.up.counts["tx_frames"],
            "rx_frames": hd["frames"] + ld["frames"],
            "rx_rejected": self.high_decoder.rejected + self.low_decoder.rejected,
            "crc_errors": hd["crc_errors"] + ld["crc_errors"],
            "lost": self.down.counts["lost"] + self.up.counts["lost"],
        }

    def close(self) -> None:
        self._closed = True
        try:
            self.port.close()
        finally:
            with contextlib.suppress(OSError):
                os.close(self.master)
