"""Model-following control by the nonlinear structure algorithm (REFERENCE.md §D).

Outputs ``y = [ε, φ]`` follow the reference model: ``e1 = x_M1 − ε``, ``e2 = x_M5 − φ``.

* Elevation: ``ë1 = r1 − p4 cosθ u1`` with ``r1 = −p1 cosε − p2 sinε − p3 ε̇ + x_M3``; imposing
  ``ë1 = −σ12 ė1 − σ11 e1 =: v1`` gives ``u1 = (r1 − v1)/(p4 cosθ)``.
* Travel: with that u1, ``ë2 = x_M7 − p9 φ̇ − p10 sinθ u1`` is a function of the state (h2); its
  derivative h3 still is (u2 acts on θ̈ only), and the next one is affine in u2:
  ``e2⁽⁴⁾ = R2 + D2 u2`` (u_M enters R2 through x_M4', x_M8').  Imposing
  ``e2⁽⁴⁾ = −σ24 e2⁽³⁾ − σ23 ë2 − σ22 ė2 − σ21 e2`` gives u2.  This is the seed's 2×2 system
  (19) with u1 substituted; the seed's printed r2 and d1 are garbled, so h2, h3, R2 and D2 are
  derived with sympy (``derive.py``; the service runs the code generated from them,
  ``control_derived.py``, and never imports sympy — checked equal in the tests).
  ``D2 = −(p8 p10 / p4) (r1 − v1) / cos²θ`` — zero when u1 is: the singular case.

Singular cases: when the elevation loop asks for |u1| < U1_MIN (no thrust to steer travel with)
or the pitch is near ±90° (cosθ → 0; the stops are at ±32° but a wrong estimate may aim past),
u2 falls back to levelling the pitch (PD) and u1 to the hover value — safe, not tracking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from services.heli.control_derived import FNS
from services.heli.model import hover_u1

U1_MIN = 0.5  # [V] below this the travel law is not used
COS_MIN = np.cos(np.deg2rad(75.0))


def hurwitz_gains(poles: list[float]) -> np.ndarray:
    """[σ_1 .. σ_n] of s^n + σ_n s^(n-1) + … + σ_1 with roots at −poles (all > 0: Hurwitz)."""
    c = np.poly(-np.asarray(poles, float))  # [1, σ_n, …, σ_1]
    return c[1:][::-1].copy()


@dataclass
class ModelFollowing:
    """The control law; parameters ``p`` may be estimates (certainty equivalence)."""

    p: np.ndarray
    sigma1: np.ndarray = field(default_factory=lambda: hurwitz_gains([2.0, 2.0]))
    sigma2: np.ndarray = field(default_factory=lambda: hurwitz_gains([1.5, 1.5, 1.5, 1.5]))
    km: np.ndarray = field(default_factory=lambda: np.zeros(8))
    bm: np.ndarray = field(default_factory=lambda: np.zeros(2))
    dist: np.ndarray = field(default_factory=lambda: np.zeros(3))  # estimated constant accelerations
    singular: int = 0  # control periods spent in the safe fallback

    def __post_init__(self) -> None:
        self.fns = FNS

    def set_model(self, A: np.ndarray, B: np.ndarray) -> None:
        self.km = np.concatenate([A[3, :4], A[7, 4:]])
        self.bm = np.array([B[3, 0], B[7, 1]])

    def errors(self, s: np.ndarray, xm: np.ndarray) -> np.ndarray:
        """[e1, ė1, e2, ė2, ë2, e2⁽³⁾] (the last two from the model, as the law sees them)."""
        a = self._args(s, xm, np.zeros(2))
        return np.array([xm[0] - s[0], xm[1] - s[3], xm[4] - s[2], xm[5] - s[5],
                         self.fns["h2"](*a), self.fns["h3"](*a)])

    def _args(self, s: np.ndarray, xm: np.ndarray, um: np.ndarray) -> list[Any]:
        """The generated functions' arguments, as Python floats (their arithmetic is plain Python)."""
        return [tuple(np.asarray(s, float).tolist()), tuple(np.asarray(xm, float).tolist()),
                (*self.p.tolist(), *self.dist.tolist()), (*self.sigma1.tolist(), *self.sigma2.tolist()),
                tuple(self.km.tolist()), tuple(self.bm.tolist()), tuple(np.asarray(um, float).tolist())]

    def __call__(self, s: np.ndarray, xm: np.ndarray, um: np.ndarray) -> tuple[float, float]:
        """(u1, u2) for the state ``s`` (estimated), model state ``xm`` and model input ``um``."""
        a = self._args(s, xm, um)
        f = self.fns
        th = a[0][1]
        try:
            u1 = float(f["u1"](*a)) if abs(math.cos(th)) > COS_MIN else math.nan
            if math.isfinite(u1) and abs(u1) >= U1_MIN:
                e2, de2 = a[1][4] - a[0][2], a[1][5] - a[0][5]
                h2, h3 = f["h2"](*a), f["h3"](*a)
                sg = a[3][2:]  # σ21 .. σ24
                v2 = -sg[3] * h3 - sg[2] * h2 - sg[1] * de2 - sg[0] * e2
                u2 = float((v2 - f["R2"](*a)) / f["D2"](*a))
                if math.isfinite(u2):
                    return u1, u2
        except (ArithmeticError, ValueError):  # a float overflowed or divided by zero: the fallback
            pass
        self.singular += 1
        hover = hover_u1(self.p, float(s[0]), float(self.dist[0]))
        return max(hover, U1_MIN), float((-8.0 * th - 2.0 * s[4]) / self.p[7])
