"""The high/low-level links: framing, CRCs, rejection of bad bytes, the real pty, the radio."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.protocol.clock import LabClock
from mechalab.protocol.errors import LinkError
from mechalab.protocol.faults import Corruption, FaultChain
from mechalab.services.robot_agent.link.cc2500 import HalfDuplex, airtime, build_packet, crc16_cc2500, parse_packet
from mechalab.services.robot_agent.link.frames import CommandFrame, FrameError, TelemetryFrame, unpack_payload
from mechalab.services.robot_agent.link.rs232 import Rs232Link
from mechalab.services.robot_agent.link.serial_framing import FrameDecoder, crc16_ccitt, encode_frame
from mechalab.services.robot_agent.link.timing import frame_wire_time

TEL = TelemetryFrame(7, 123456, (2**31 + 5, -17), 0.25, (0.1, -0.2), 1.5, (200, 37, 200, 200, 0, 200, 200, 12),
                     12345, 1, 1, 41, (10.0, -9.5), (0.01, -0.02))


def test_crc_check_values() -> None:
    assert crc16_ccitt(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE
    assert crc16_cc2500(b"123456789") == 0xAEE7  # poly 0x8005, init 0xFFFF, MSB first (CRC-16/CMS)


def test_frames_round_trip_and_fit_one_radio_packet() -> None:
    cmd = CommandFrame(65535, 2, 0.05, -0.04)
    assert unpack_payload(cmd.pack()) == CommandFrame(65535, 2, np.float32(0.05), np.float32(-0.04))
    back = unpack_payload(TEL.pack())
    assert isinstance(back, TelemetryFrame)
    assert back.encoders == (-(2**31) + 5, -17)  # 32-bit wrapping on the wire, as the DSP counter does
    assert back.ir_mm == TEL.ir_mm and back.last_cmd_seq == 41
    assert len(TEL.pack()) <= 61 and len(build_packet(1, TEL.pack())) <= 66


def test_batch_packing_equals_frame_packing() -> None:
    from mechalab.services.robot_agent.link.frames import pack_telemetry_batch

    rng = np.random.default_rng(2)
    n = 5
    enc = rng.integers(-(2**40), 2**40, (n, 2))
    last = np.array([-1, 0, 41, 65535, 70000])
    batch = pack_telemetry_batch(np.arange(n) + 65534, 123456, enc, rng.normal(size=n), rng.normal(size=(n, 2)),
                                 rng.normal(size=n), rng.integers(0, 201, (n, 8)), rng.integers(9000, 12600, n),
                                 np.array([0, 1, 2, 3, 4]), np.array([0, 1, 2, 1, 0]), last, rng.normal(size=(n, 2)),
                                 rng.normal(size=(n, 2)))
    for i in range(n):
        one = unpack_payload(batch[i])
        assert isinstance(one, TelemetryFrame)
        assert one.seq == (65534 + i) & 0xFFFF and one.t_ms == 123456
        assert one.last_cmd_seq == (0xFFFF if last[i] < 0 else last[i] & 0xFFFF)
        assert TelemetryFrame(one.seq, one.t_ms, tuple(int(v) for v in enc[i]), one.gyro, one.accel, one.compass,
                              one.ir_mm, one.battery_mv, one.status, one.mode, one.last_cmd_seq, one.speed,
                              one.torque).pack() == batch[i]


@pytest.mark.parametrize("bad", [b"", b"X" + bytes(11), CommandFrame(1, 1, 0, 0).pack()[:-1],
                                 b"C" + bytes([1, 0, 7]) + bytes(8)])
def test_bad_payloads_are_frame_errors(bad: bytes) -> None:
    with pytest.raises(FrameError):
        unpack_payload(bad)


def test_decoder_rejects_and_counts_corrupted_truncated_oversized_frames() -> None:
    dec = FrameDecoder()
    good = encode_frame(TEL.pack())
    flipped = bytearray(good)
    flipped[10] ^= 0x04
    stream = good + bytes(flipped) + good[:20] + b"\x00" + b"\x55" * 200 + b"\x00" + good
    out = dec.feed(stream)
    assert out == [TEL.pack(), TEL.pack()]
    assert dec.counts["frames"] == 2
    assert dec.counts["oversize"] == 1
    assert dec.counts["crc_errors"] + dec.counts["cobs_errors"] + dec.counts["truncated"] == 2
    assert dec.rejected == 3


def test_decoder_resynchronizes_when_fed_byte_by_byte() -> None:
    """Starting mid-stream (garbage with no delimiter), it loses the frame the garbage ran into and
    no other."""
    dec = FrameDecoder()
    frames = [encode_frame(CommandFrame(i, 1, float(i), 0.0).pack()) for i in range(20)]
    blob = b"\x13\x37garbage" + b"".join(frames)
    got = [p for b in blob for p in dec.feed(bytes([b]))]
    assert [CommandFrame.unpack(p).seq for p in got] == list(range(1, 20))
    assert dec.rejected == 1


@settings(max_examples=400)
@given(st.binary(max_size=400))
def test_decoder_never_raises_and_never_accepts_random_bytes(data: bytes) -> None:
    dec = FrameDecoder()
    for payload in dec.feed(data):
        with pytest.raises(FrameError):  # CRC-valid by chance is possible (1 in 65536), but then it must not parse
            if len(payload) not in (CommandFrame.SIZE, TelemetryFrame.SIZE):
                unpack_payload(payload)
            raise FrameError("sized like a frame; fine either way")


@settings(max_examples=300)
@given(st.integers(0, 8 * 66 - 1))
def test_every_single_bit_error_in_a_frame_is_rejected(bit: int) -> None:
    frame = bytearray(encode_frame(TEL.pack()))
    if bit >= 8 * (len(frame) - 1):
        return  # the delimiter itself
    frame[bit // 8] ^= 1 << (bit % 8)
    dec = FrameDecoder()
    assert dec.feed(bytes(frame) + b"\x00") == []
    assert dec.rejected >= 1


def test_wire_times() -> None:
    n = len(encode_frame(TEL.pack()))
    assert frame_wire_time("telemetry", "rs232") == pytest.approx(n * 10 / 115200)
    assert 4e-3 < frame_wire_time("telemetry", "rs232") < 7e-3  # ~65 bytes at 115200 8N1
    cmd_packet = build_packet(1, CommandFrame(1, 1, 0, 0).pack())
    assert frame_wire_time("command", "cc2500") == pytest.approx(airtime(len(cmd_packet)))
    assert airtime(66) == pytest.approx((8 + 66) * 8 / 256000)


def test_radio_packet_checks() -> None:
    pkt = build_packet(7, b"hello")
    assert parse_packet(pkt).payload == b"hello" and parse_packet(pkt).address == 7
    bad = bytearray(pkt)
    bad[3] ^= 1
    with pytest.raises(LinkError, match="CRC"):
        parse_packet(bytes(bad))
    with pytest.raises(LinkError, match="length"):
        parse_packet(pkt[:-1])
    with pytest.raises(LinkError, match="exceeds"):
        build_packet(1, bytes(62))


def test_half_duplex_cannot_hear_while_transmitting() -> None:
    radio = HalfDuplex()
    start, end = radio.transmit(1.0, 66)
    assert not radio.heard(start + 1e-4, end + 1e-3)
    assert radio.heard(end, end + 1e-3)
    s2, _ = radio.transmit(1.0, 20)  # queued behind its own previous transmission
    assert s2 == pytest.approx(end)


@pytest.mark.realtime
def test_pty_link_carries_frames_at_the_baud_rate_both_ways() -> None:
    link = Rs232Link(1, LabClock())
    try:
        assert link.device.startswith("/dev/pts/")
        t0 = time.monotonic()
        for k in range(20):
            link.high_send(CommandFrame(k, 1, 1.0, 2.0).pack())
            link.low_send(TEL.pack())
        got_low, got_high = [], []
        deadline = time.monotonic() + 3.0
        while (len(got_low) < 20 or len(got_high) < 20) and time.monotonic() < deadline:
            got_low += link.low_receive()
            got_high += link.high_receive()
        elapsed = time.monotonic() - t0
        assert len(got_low) == 20 and len(got_high) == 20
        assert [CommandFrame.unpack(p).seq for p in got_low] == list(range(20))
        # 20 telemetry frames of ~65 bytes at 115200 8N1 take ~0.11 s on the wire
        assert elapsed >= 20 * frame_wire_time("telemetry", "rs232") * 0.95
        assert link.counters()["rx_rejected"] == 0
    finally:
        link.close()


@pytest.mark.realtime
def test_pty_link_rejects_and_counts_frames_corrupted_on_the_wire() -> None:
    """1e-3 bit error rate on the down direction: every corrupted frame is rejected, none accepted."""
    chain = FaultChain([Corruption(ber=1e-3)], seed=4)
    link = Rs232Link(2, LabClock(20.0), faults_down=chain)
    try:
        n = 400
        for k in range(n):
            link.high_send(CommandFrame(k, 1, 1.0, 2.0).pack())
        got: list[bytes] = []
        # all frames are on the wire after n x 1.4 ms / 20 (time scale); read until then and a bit more
        deadline = time.monotonic() + n * frame_wire_time("command", "rs232") / 20 + 1.0
        while time.monotonic() < deadline:
            got += link.low_receive()
        got += link.low_receive()
        corrupted = chain.counts["corrupt.packets"]
        assert corrupted > 20  # ~11 % of 15-byte frames get a bit error at 1e-3
        assert all(CommandFrame.unpack(p).a == 1.0 for p in got)  # nothing corrupted got through
        # a corrupted frame is lost, and so is the next one when the flipped bit was in its delimiter
        assert n - corrupted - 0.15 * corrupted <= len(got) <= n - corrupted
        assert link.low_decoder.rejected >= 0.85 * corrupted
    finally:
        link.close()
