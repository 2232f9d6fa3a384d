"""A chain of fault stages with counters; the stage interface."""

from __future__ import annotations

from collections import Counter
from typing import NamedTuple, Protocol

import numpy as np


class Delivery(NamedTuple):
    delay: float  # [s lab] after the packet arrived
    payload: bytes


class Stage(Protocol):
    """One fault model: maps the deliveries of one packet to new deliveries, counting what it did."""

    name: str

    def apply(self, items: list[Delivery], rng: np.random.Generator, counts: Counter[str]) -> list[Delivery]: ...


class FaultChain:
    """Stages applied in order (loss, corruption, duplication, delay) with one seeded generator.

    >>> from mechalab.protocol.faults import BernoulliLoss
    >>> chain = FaultChain([BernoulliLoss(1.0)], seed=1)
    >>> chain.process(b"x"), chain.counts["loss.dropped"]
    ([], 1)
    """

    def __init__(self, stages: list[Stage], seed: int | list[int] = 0) -> None:
        self.stages = list(stages)
        self.rng = np.random.default_rng(seed)
        self.counts: Counter[str] = Counter()

    def process(self, payload: bytes) -> list[Delivery]:
        self.counts["packets"] += 1
        items = [Delivery(0.0, payload)]
        for stage in self.stages:
            if not items:
                break
            items = stage.apply(items, self.rng, self.counts)
        self.counts["delivered"] += len(items)
        return items

    def __bool__(self) -> bool:
        return bool(self.stages)
