"""Byte corruption: netem ``corrupt P`` (one random bit flipped in a packet with probability P)
and an independent bit error rate ``ber`` (each bit flipped with probability ber), the model of a
noisy serial line."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.chain import Delivery


def flip_bits(payload: bytes, positions: np.ndarray) -> bytes:
    """Flip the given bit positions (0 = LSB of byte 0)."""
    buf = bytearray(payload)
    for pos in positions.tolist():
        buf[pos >> 3] ^= 1 << (pos & 7)
    return bytes(buf)


@dataclass
class Corruption:
    packet_p: float = 0.0  # P(one bit of the packet is flipped)
    ber: float = 0.0  # independent per-bit error rate
    name: str = "corrupt"

    def __post_init__(self) -> None:
        if not 0.0 <= self.packet_p <= 1.0:
            raise ConfigError(f"corrupt probability {self.packet_p} outside [0, 1]")
        if not 0.0 <= self.ber <= 0.5:
            raise ConfigError(f"bit error rate {self.ber} outside [0, 0.5]")

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]:
        out = []
        for d in items:
            nbits = 8 * len(d.payload)
            flips = np.empty(0, dtype=np.int64)
            if nbits and self.ber > 0.0:
                k = rng.binomial(nbits, self.ber)
                if k:
                    flips = rng.choice(nbits, size=k, replace=False)
            if nbits and self.packet_p > 0.0 and rng.random() < self.packet_p:
                flips = np.append(flips, rng.integers(nbits))
            if flips.size:
                counts[f"{self.name}.packets"] += 1
                counts[f"{self.name}.bits"] += int(flips.size)
                out.append(Delivery(d.delay, flip_bits(d.payload, flips)))
            else:
                out.append(d)
        return out
