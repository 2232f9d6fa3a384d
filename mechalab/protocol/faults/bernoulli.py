"""Independent (Bernoulli) packet loss: netem ``loss random P``."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.chain import Delivery


@dataclass
class BernoulliLoss:
    p: float  # probability that a packet is lost
    name: str = "loss"

    def __post_init__(self) -> None:
        if not 0.0 <= self.p <= 1.0:
            raise ConfigError(f"loss probability {self.p} outside [0, 1]")

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]:
        kept = [d for d in items if rng.random() >= self.p]
        counts[f"{self.name}.dropped"] += len(items) - len(kept)
        return kept
