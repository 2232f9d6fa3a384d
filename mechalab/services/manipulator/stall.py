"""Stalls of the swarm: an equilibrium short of the targets, detected and explained.

L̇ = −Σ δ (v² + ω²) ≤ 0 brings the swarm to rest, but not necessarily at its targets: the rest
set of (15) is where the gradient of L has no component along the *inputs* — the platform's
lateral direction is not one (the unicycle cannot move sideways), so a swarm can come to rest
with L > 0 and ∇L ≠ 0 across the platforms (Scenario 1's end), or where the barrier terms of
(14) balance the attraction (Scenario 2 before its obstacle).  Detected, online, as: for
``WINDOW`` seconds every speed below ``V_EPS``, L positive and flat (relative change below
``FLAT``), and at least one end effector outside its target radius.  The report names the
robots outside and the largest terms of L at the stall (``swarm.top_contributions``).

The same detector runs in ``lab sim`` (over the samples) and in each live agent (over its steps).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mechalab.services.manipulator.swarm import SwarmParams, Terms, top_contributions

WINDOW = 5.0  # [s] at rest this long
V_EPS = 1e-3  # [m/s, rad/s] "at rest"
FLAT = 1e-4  # relative change of L over the window


@dataclass(frozen=True)
class Stall:
    since: float  # [s] swarm time the rest began
    L: float
    outside: tuple[int, ...]  # robots (rows) whose end effector is outside its target radius
    errors: tuple[float, ...]  # [m] their distances to their targets
    held_by: tuple[tuple[str, float], ...]  # the largest terms of L

    def text(self) -> str:
        who = ", ".join(f"A{i} {e:.2f} m" for i, e in zip(self.outside, self.errors, strict=True))
        terms = ", ".join(f"{k} {v:.3g}" for k, v in self.held_by[:3])
        return f"stalled since t = {self.since:.1f} s, L = {self.L:.4g}, outside its target: {who}; held by {terms}"

    def as_dict(self) -> dict[str, object]:
        return {"since_s": self.since, "L": self.L, "outside": list(self.outside), "errors_m": list(self.errors),
                "held_by": [[k, v] for k, v in self.held_by]}


class StallDetector:
    """Feed it (t, X, terms) at every step or sample; ``stall`` is set while the swarm is stalled,
    and ``update`` returns it once, when it starts."""

    def __init__(self, p: SwarmParams, window: float = WINDOW) -> None:
        self.p, self.window = p, window
        self._rest: deque[tuple[float, float]] = deque()  # (t, L) since the swarm came to rest
        self.stall: Stall | None = None

    def update(self, t: float, X: np.ndarray, terms: Terms | Callable[[], Terms]) -> Stall | None:
        """``terms`` at X, or a function that gives them (evaluated only while the swarm is at rest)."""
        if np.abs(X[:, 5:]).max() >= V_EPS:
            self._rest.clear()
            self.stall = None
            return None
        if callable(terms):
            terms = terms()
        L = float(np.real(terms.lyapunov()))
        self._rest.append((t, L))
        if self.stall is not None or t - self._rest[0][0] < self.window:
            return None
        Ls = [v for _, v in self._rest]
        err = np.linalg.norm(X[:, :2] - np.real(terms.P), axis=1)
        outside = tuple(int(i) for i in np.flatnonzero(err > self.p.target_radius))
        if L <= 0.0 or (max(Ls) - min(Ls)) > FLAT * abs(L) or not outside:
            return None
        self.stall = Stall(self._rest[0][0], L, outside, tuple(float(err[i]) for i in outside),
                           tuple(top_contributions(terms, self.p, 5)))
        return self.stall


def rest_forces(X: np.ndarray, p: SwarmParams) -> tuple[np.ndarray, np.ndarray]:
    """∂L along each robot's four input directions (v, ω1, ω2, ω3: how Ẋ moves with each) and
    along its platform's lateral direction, which no input moves.  At rest under (15) the first
    vanish; a stall with the second ≠ 0 is held by the nonholonomic platform, not by a minimum."""
    from mechalab.services.manipulator.swarm import angles, gradient

    G = gradient(X, p)[:, :5]
    th = angles(X)
    s, c = np.sin(th), np.cos(th)
    N = len(X)
    B = np.zeros((N, 4, 5))
    B[:, 0, 0], B[:, 0, 1] = c[:, 0], s[:, 0]
    B[:, 1, 0] = -p.l1 * s[:, 0] - p.l2 * s[:, 1] - p.l3 * s[:, 2]
    B[:, 1, 1] = p.l1 * c[:, 0] + p.l2 * c[:, 1] + p.l3 * c[:, 2]
    B[:, 1, 2] = 1.0
    B[:, 2, 0], B[:, 2, 1], B[:, 2, 3] = -p.l2 * s[:, 1] - p.l3 * s[:, 2], p.l2 * c[:, 1] + p.l3 * c[:, 2], 1.0
    B[:, 3, 0], B[:, 3, 1], B[:, 3, 4] = -p.l3 * s[:, 2], p.l3 * c[:, 2], 1.0
    inputs = np.einsum("nk,nik->ni", G, B)
    lateral = -s[:, 0] * G[:, 0] + c[:, 0] * G[:, 1]
    return inputs, lateral


def turning_terms(X: np.ndarray, p: SwarmParams, i: int, h: float = 1e-6) -> dict[str, float]:
    """Robot ``i``'s generalized force along its ω1 input, ∂L/∂(ω1 direction), split by the terms
    of (14) (central differences of ``swarm.contributions``, h = 1e-6 rad).  (15) gives
    ω̇1 = −(δ ω1 + Σ of these)/g_i5: a negative entry turns the platform left (θ1 up)."""
    from mechalab.services.manipulator.swarm import angles, contributions, terms

    th = angles(X)[i]
    b = np.zeros_like(X)
    b[i, 0] = -p.l1 * np.sin(th[0]) - p.l2 * np.sin(th[1]) - p.l3 * np.sin(th[2])
    b[i, 1] = p.l1 * np.cos(th[0]) + p.l2 * np.cos(th[1]) + p.l3 * np.cos(th[2])
    b[i, 2] = 1.0
    up, down = contributions(terms(X + h * b, p), p), contributions(terms(X - h * b, p), p)
    return {k: (up[k] - down[k]) / (2 * h) for k in up}
