"""Payloads exchanged by the high-level and the low-level controller (little-endian structs).

Down (high -> low), 12 bytes:  'C', seq u16, mode u8, a f32, b f32
Up (low -> high), 61 bytes:    'T', seq u16, t_ms u32, enc_l i32, enc_r i32, gyro f32, acc_x f32,
                               acc_y f32, compass f32, ir u8[8] (mm), battery u16 (mV), status u8,
                               mode u8, last_cmd_seq u16, speed_l f32, speed_r f32, torque_l f32,
                               torque_r f32

Both fit one cc2500 packet (≤ 61 payload bytes after length and address).  Unpacking checks the
type, the exact size and every value's finiteness; anything else is a :class:`FrameError`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.errors import LinkError

__all__ = ["CommandFrame", "FrameError", "TelemetryFrame", "pack_telemetry_batch", "unpack_payload"]

_CMD = struct.Struct("<cHBff")
_TEL = struct.Struct("<cHIiiffff8sHBBHffff")
NO_SEQ = 0xFFFF  # last_cmd_seq when nothing was accepted yet


class FrameError(LinkError):
    """A payload that is not a valid frame (wrong type, size or value)."""


@dataclass(frozen=True)
class CommandFrame:
    seq: int  # 16-bit, wraps
    mode: int  # firmware.Mode
    a: float
    b: float
    TYPE = b"C"
    SIZE = _CMD.size

    def pack(self) -> bytes:
        return _CMD.pack(self.TYPE, self.seq & 0xFFFF, self.mode, self.a, self.b)

    @classmethod
    def unpack(cls, buf: bytes) -> CommandFrame:
        if len(buf) != _CMD.size:
            raise FrameError(f"command frame of {len(buf)} bytes, expected {_CMD.size}")
        _, seq, mode, a, b = _CMD.unpack(buf)
        if mode > 2:
            raise FrameError(f"command mode {mode} unknown (0 brake, 1 velocity, 2 torque)")
        if not (math.isfinite(a) and math.isfinite(b)):
            raise FrameError("command set-point is not finite")
        return cls(seq, mode, a, b)


@dataclass(frozen=True)
class TelemetryFrame:
    seq: int
    t_ms: int
    encoders: tuple[int, int]
    gyro: float
    accel: tuple[float, float]
    compass: float
    ir_mm: tuple[int, ...]
    battery_mv: int
    status: int
    mode: int
    last_cmd_seq: int
    speed: tuple[float, float]
    torque: tuple[float, float]
    TYPE = b"T"
    SIZE = _TEL.size

    def pack(self) -> bytes:
        enc = [((e + 2**31) % 2**32) - 2**31 for e in self.encoders]
        return _TEL.pack(self.TYPE, self.seq & 0xFFFF, self.t_ms & 0xFFFFFFFF, enc[0], enc[1], self.gyro,
                         self.accel[0], self.accel[1], self.compass, bytes(min(255, max(0, v)) for v in self.ir_mm),
                         max(0, min(65535, self.battery_mv)), self.status & 0xFF, self.mode & 0xFF,
                         self.last_cmd_seq & 0xFFFF, self.speed[0], self.speed[1], self.torque[0], self.torque[1])

    @classmethod
    def unpack(cls, buf: bytes) -> TelemetryFrame:
        if len(buf) != _TEL.size:
            raise FrameError(f"telemetry frame of {len(buf)} bytes, expected {_TEL.size}")
        (_, seq, t_ms, el, er, gyro, ax, ay, compass, ir, bat, status, mode, last, sl, sr, tl, tr) = _TEL.unpack(buf)
        floats = (gyro, ax, ay, compass, sl, sr, tl, tr)
        if not all(math.isfinite(f) for f in floats):
            raise FrameError("telemetry value is not finite")
        if mode > 2 or status > 7:
            raise FrameError(f"telemetry mode {mode} / status {status} out of range")
        return cls(seq, t_ms, (el, er), gyro, (ax, ay), compass, tuple(ir), bat, status, mode, last, (sl, sr),
                   (tl, tr))


_TEL_DTYPE = np.dtype([("type", "S1"), ("seq", "<u2"), ("t_ms", "<u4"), ("enc", "<i4", 2), ("gyro", "<f4"),
                       ("accel", "<f4", 2), ("compass", "<f4"), ("ir", "u1", 8), ("battery", "<u2"),
                       ("status", "u1"), ("mode", "u1"), ("last", "<u2"), ("speed", "<f4", 2),
                       ("torque", "<f4", 2)])
assert _TEL_DTYPE.itemsize == _TEL.size


def pack_telemetry_batch(seq: np.ndarray, t_ms: int, encoders: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                         compass: np.ndarray, ir_mm: np.ndarray, battery_mv: np.ndarray, status: np.ndarray,
                         mode: np.ndarray, last_seq: np.ndarray, speed: np.ndarray, torque: np.ndarray) -> list[bytes]:
    """The 'up' frames of N boards at once, byte for byte what :meth:`TelemetryFrame.pack` gives."""
    n = len(seq)
    a = np.zeros(n, dtype=_TEL_DTYPE)
    a["type"] = TelemetryFrame.TYPE
    a["seq"] = np.asarray(seq) & 0xFFFF
    a["t_ms"] = t_ms & 0xFFFFFFFF
    a["enc"] = ((np.asarray(encoders, dtype=np.int64) + 2**31) % 2**32 - 2**31).astype(np.int32)
    a["gyro"], a["accel"], a["compass"] = gyro, accel, compass
    a["ir"] = np.clip(ir_mm, 0, 255)
    a["battery"] = np.clip(battery_mv, 0, 65535)
    a["status"], a["mode"] = np.asarray(status) & 0xFF, np.asarray(mode) & 0xFF
    a["last"] = np.where(np.asarray(last_seq) < 0, NO_SEQ, np.asarray(last_seq) & 0xFFFF)
    a["speed"], a["torque"] = speed, torque
    raw = a.tobytes()
    size = _TEL.size
    return [raw[k * size:(k + 1) * size] for k in range(n)]


def unpack_payload(buf: bytes) -> CommandFrame | TelemetryFrame:
    if not buf:
        raise FrameError("empty payload")
    kind = buf[:1]
    if kind == CommandFrame.TYPE:
        return CommandFrame.unpack(buf)
    if kind == TelemetryFrame.TYPE:
        return TelemetryFrame.unpack(buf)
    raise FrameError(f"unknown frame type {kind!r}")
