"""Gilbert–Elliott burst loss in netem's vocabulary: ``loss gemodel p r 1-h 1-k``.

Two states, Good and Bad.  Per packet: a packet is lost with probability ``1-k`` in Good and
``1-h`` in Bad, then the chain moves Good→Bad with probability ``p`` and Bad→Good with ``r``.
Stationary probability of Bad: π_B = p / (p + r); mean loss rate π_B(1−h) + (1−π_B)(1−k); with
1−h = 1 and 1−k = 0 (netem's defaults) losses come in bursts of geometric length with mean 1/r.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.chain import Delivery


@dataclass
class GilbertElliott:
    p: float  # P(Good -> Bad) per packet
    r: float  # P(Bad -> Good) per packet
    one_minus_h: float = 1.0  # loss probability in Bad
    one_minus_k: float = 0.0  # loss probability in Good
    name: str = "gemodel"
    bad: bool = field(default=False)  # current state

    def __post_init__(self) -> None:
        for label, v in (("p", self.p), ("r", self.r), ("1-h", self.one_minus_h), ("1-k", self.one_minus_k)):
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"gemodel {label}={v} outside [0, 1]")
        if self.r == 0.0 and self.p > 0.0:
            raise ConfigError("gemodel r=0 would stay in the Bad state forever")

    @property
    def loss_rate(self) -> float:
        """Stationary loss probability."""
        if self.p + self.r == 0.0:
            return self.one_minus_k
        pi_b = self.p / (self.p + self.r)
        return pi_b * self.one_minus_h + (1.0 - pi_b) * self.one_minus_k

    @property
    def mean_burst(self) -> float:
        """Mean number of consecutive packets spent in Bad (= mean loss burst when 1-h=1, 1-k=0)."""
        return float("inf") if self.r == 0.0 else 1.0 / self.r

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]:
        kept = []
        for d in items:
            lost = rng.random() < (self.one_minus_h if self.bad else self.one_minus_k)
            if self.bad:
                counts[f"{self.name}.bad_packets"] += 1
            if not lost:
                kept.append(d)
            if self.bad:
                self.bad = rng.random() >= self.r
            else:
                self.bad = rng.random() < self.p
        counts[f"{self.name}.dropped"] += len(items) - len(kept)
        return kept
