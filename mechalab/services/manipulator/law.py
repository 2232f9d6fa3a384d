"""The swarm's control law (15) in the lab's controller protocol (``mechalab/protocol/control.py``).

Each member runs it on its view of the whole swarm: ``obs`` the swarm's state X (N, 9) as the
member holds it, no reference (the targets, ghost walls and gains are in the frozen
:class:`SwarmParams`), the command the (N, 4) accelerations u_i1 … u_i4 of every member (each
applies its own row). The law remembers nothing between periods; its state carries the
diagnostic the members report with every step, L (14) at the state it was evaluated at — from the
same evaluation of (14)'s terms as the controls (compiled under ``law: gradient``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mechalab.services.manipulator.kernel import controls_and_lyapunov
from mechalab.services.manipulator.swarm import SwarmParams

__all__ = ["SwarmLaw", "SwarmLawState"]


@dataclass(frozen=True)
class SwarmLawState:
    lyapunov: float  # L (14) where the law was last evaluated (NaN before the first step)


@dataclass(frozen=True)
class SwarmLaw:
    params: SwarmParams

    def init(self, p: None = None) -> SwarmLawState:
        return SwarmLawState(math.nan)

    def step(self, state: SwarmLawState, obs: np.ndarray, ref: None, dt: float) -> tuple[SwarmLawState, np.ndarray]:
        """(15) at the swarm's state ``obs``; ``dt`` unused (the law is static in X)."""
        u, lyapunov = controls_and_lyapunov(obs, self.params)
        return SwarmLawState(lyapunov), u
