"""Delay with jitter and reordering: netem ``delay D J [distribution uniform|normal] reorder P``.

Each packet is held ``D + j`` seconds, ``j`` uniform in [−J, J] (netem's default) or normal with
σ = J, never below zero.  Jitter larger than the packet spacing reorders packets by itself.  With
``reorder`` P, a packet is sent at once (no delay) with probability P and so overtakes the packets
still held back — netem's reorder, which likewise needs a delay to act on.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.chain import Delivery


@dataclass
class DelayJitter:
    delay: float = 0.0  # [s] mean delay
    jitter: float = 0.0  # [s] half-width (uniform) or σ (normal)
    distribution: Literal["uniform", "normal"] = "uniform"
    reorder: float = 0.0  # P(packet skips the delay)
    name: str = "delay"

    def __post_init__(self) -> None:
        if self.delay < 0.0 or self.jitter < 0.0:
            raise ConfigError(f"delay {self.delay} s and jitter {self.jitter} s must be >= 0")
        if self.distribution not in ("uniform", "normal"):
            raise ConfigError(f"delay distribution {self.distribution!r} must be 'uniform' or 'normal'")
        if not 0.0 <= self.reorder <= 1.0:
            raise ConfigError(f"reorder probability {self.reorder} outside [0, 1]")
        if self.reorder > 0.0 and self.delay == 0.0:
            raise ConfigError("reorder needs a delay to reorder against (as in netem): set delay_ms > 0")

    def sample(self, rng: np.random.Generator) -> float:
        if self.jitter == 0.0:
            return self.delay
        j = rng.uniform(-self.jitter, self.jitter) if self.distribution == "uniform" else rng.normal(0.0, self.jitter)
        return max(0.0, self.delay + j)

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]:
        out = []
        for d in items:
            if self.reorder > 0.0 and rng.random() < self.reorder:
                counts[f"{self.name}.reordered"] += 1
                out.append(Delivery(d.delay, d.payload))
                continue
            counts[f"{self.name}.delayed"] += 1
            out.append(Delivery(d.delay + self.sample(rng), d.payload))
        return out
