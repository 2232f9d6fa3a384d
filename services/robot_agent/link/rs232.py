"""The RS232 link between a robot's high-level (Atom) and low-level (DSP) controller: a real pty.

The high-level side opens the pty's slave with pyserial at 115200 8N1 (as it would /dev/ttyS0);
the low-level side is the master end.  Each frame takes its true wire time: a direction of the
line is busy until its previous frame's last bit, and a frame's bytes are written to the pty when
its last bit would have arrived (``serial_time``, scaled by the lab's ``time_scale``).  Faults
(bit errors, loss, delay) from the fault spec, keyed by ``keys.serial_link``, act on the encoded
bytes, so corrupted frames reach the decoder and are rejected by COBS or the CRC.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import threading
from collections import Counter
from collections.abc import Callable

import serial

from protocol.clock import Clock
from protocol.faults import FaultChain
from protocol.scheduler import SCHEDULER, Scheduler
from services.robot_agent.link.serial_framing import FrameDecoder, encode_frame
from services.robot_agent.link.timing import BAUD, serial_time

__all__ = ["Rs232Link"]

log = logging.getLogger("mechalab.rs232")


class _Direction:
    """One direction of the line: pacing, faults, counters."""

    def __init__(self, name: str, clock: Clock, faults: FaultChain | None, baud: int, scheduler: Scheduler) -> None:
        self.name = name
        self.clock = clock
        self.faults = faults
        self.baud = baud
        self.scheduler = scheduler
        self.busy_until = -1e18  # [s lab]
        self.counts: Counter[str] = Counter()
        self.lock = threading.Lock()

    def send(self, payload: bytes, write: Callable[[bytes], None]) -> None:
        frame = encode_frame(payload)
        now = self.clock.now()
        with self.lock:
            start = max(now, self.busy_until)
            end = start + serial_time(len(frame), self.baud)
            self.busy_until = end
            self.counts["tx_frames"] += 1
            self.counts["tx_bytes"] += len(frame)
        deliveries = [(0.0, frame)] if self.faults is None else list(self.faults.process(frame))
        if len(deliveries) == 0:
            self.counts["lost"] += 1
        for extra, data in deliveries:
            delay_wall = max(0.0, (end + extra - now) / self.clock.time_scale)
            self.scheduler.after(delay_wall, lambda d=data: write(d))


class Rs232Link:
    kind = "rs232"

    def __init__(self, robot: int, clock: Clock, faults_down: FaultChain | None = None,
                 faults_up: FaultChain | None = None, baud: int = BAUD, scheduler: Scheduler = SCHEDULER) -> None:
        self.robot = robot
        self.master, slave = os.openpty()
        self.device = os.ttyname(slave)
        self.port = serial.Serial(self.device, baudrate=baud, bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
                                  stopbits=serial.STOPBITS_ONE, timeout=0, write_timeout=0)
        os.close(slave)
        os.set_blocking(self.master, False)
        self.down = _Direction("down", clock, faults_down, baud, scheduler)
        self.up = _Direction("up", clock, faults_up, baud, scheduler)
        self.high_decoder = FrameDecoder()  # frames the high level receives (telemetry)
        self.low_decoder = FrameDecoder()  # frames the low level receives (commands)
        self._closed = False

    # high-level side: pyserial on the slave
    def high_send(self, payload: bytes) -> None:
        self.down.send(payload, self._write_high)

    def _write_high(self, data: bytes) -> None:
        if self._closed:
            return
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            self.down.counts["write_errors"] += 1
            log.debug("robot %d: serial write failed: %s", self.robot, exc)

    def high_receive(self) -> list[bytes]:
        if self._closed:
            return []
        try:
            waiting = self.port.in_waiting
            data = self.port.read(waiting) if waiting else b""
        except (serial.SerialException, OSError):
            return []
        return self.high_decoder.feed(data) if data else []

    # low-level side: the pty master
    def low_send(self, payload: bytes) -> None:
        self.up.send(payload, self._write_low)

    def _write_low(self, data: bytes) -> None:
        if self._closed:
            return
        try:
            os.write(self.master, data)
        except OSError as exc:
            if exc.errno != errno.EAGAIN:
                log.debug("robot %d: pty write failed: %s", self.robot, exc)
            self.up.counts["write_errors"] += 1

    def low_receive(self) -> list[bytes]:
        if self._closed:
            return []
        chunks = []
        while True:
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                break
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
        return self.low_decoder.feed(b"".join(chunks)) if chunks else []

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
