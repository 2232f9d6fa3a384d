"""Packet duplication: netem ``duplicate P``."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.chain import Delivery


@dataclass
class Duplication:
    p: float
    name: str = "duplicate"

    def __post_init__(self) -> None:
        if not 0.0 <= self.p <= 1.0:
            raise ConfigError(f"duplicate probability {self.p} outside [0, 1]")

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]:
        out = []
        for d in items:
            out.append(d)
            if rng.random() < self.p:
                out.append(d)
                counts[f"{self.name}.extra"] += 1
        return out
