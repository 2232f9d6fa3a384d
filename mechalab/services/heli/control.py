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
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mechalab.services.heli.control_derived import FNS
from mechalab.services.heli.model import hover_u1

U1_MIN = 0.5  # [V] below this the travel law is not used
COS_MIN = np.cos(np.deg2rad(75.0))


def hurwitz_gains(poles: list[float]) -> np.ndarray:
    """[σ_1 .. σ_n] of s^n + σ_n s^(n-1) + … + σ_1 with roots at −poles (all > 0: Hurwitz)."""
    c = np.poly(-np.asarray(poles, float))  # [1, σ_n, …, σ_1]
    return c[1:][::-1].copy()


@dataclass(frozen=True)
class ModelFollowingGains:
    """The law's frozen tuning: the imposed error dynamics' coefficients (σ1 of the 2nd-order
    elevation error, σ2 of the 4th-order travel error) and the reference model's last rows (k_M,
    b_M), which the travel law differentiates through."""

    sigma1: tuple[float, ...] = tuple(hurwitz_gains([2.0, 2.0]).tolist())
    sigma2: tuple[float, ...] = tuple(hurwitz_gains([1.5, 1.5, 1.5, 1.5]).tolist())
    km: tuple[float, ...] = (0.0,) * 8
    bm: tuple[float, ...] = (0.0, 0.0)

    @classmethod
    def for_model(cls, A: np.ndarray, B: np.ndarray, **kw: tuple[float, ...]) -> ModelFollowingGains:
        """The gains that follow the reference model ``ẋ_M = A x_M + B u_M``."""
        km = tuple(np.concatenate([A[3, :4], A[7, 4:]]).tolist())
        return cls(km=km, bm=(float(B[3, 0]), float(B[7, 1])), **kw)

    @property
    def sigma(self) -> tuple[float, ...]:
        return (*self.sigma1, *self.sigma2)


@dataclass(frozen=True)
class ModelFollowingState:
    """What the law holds between periods: the parameter estimates it uses (certainty
    equivalence: the identifier replaces them), the estimated constant accelerations, and the
    periods spent in the safe fallback."""

    p: tuple[float, ...]
    dist: tuple[float, ...] = (0.0, 0.0, 0.0)
    singular: int = 0

    def estimates(self, p: np.ndarray, dist: np.ndarray) -> ModelFollowingState:
        """The same state with new estimates (the identifier's)."""
        return replace(self, p=tuple(np.asarray(p, float).tolist()), dist=tuple(np.asarray(dist, float).tolist()))


Ref = tuple[np.ndarray, np.ndarray]  # (x_M, u_M): the reference model's state and input


@dataclass(frozen=True)
class ModelFollowing:
    """The control law (:class:`mechalab.protocol.control.Controller`): ``obs`` the estimated rig state
    ``s``, ``ref`` the reference model's ``(x_M, u_M)``, the command ``(u1, u2)``."""

    gains: ModelFollowingGains = field(default_factory=ModelFollowingGains)

    def init(self, p: np.ndarray) -> ModelFollowingState:
        """The state from the initial parameter estimates ``p`` (p1..p10), no disturbance estimated."""
        return ModelFollowingState(p=tuple(np.asarray(p, float).tolist()))

    def _args(self, st: ModelFollowingState, s: np.ndarray, xm: np.ndarray, um: np.ndarray) -> list[Any]:
        """The generated functions' arguments, as Python floats (their arithmetic is plain Python)."""
        g = self.gains
        return [tuple(np.asarray(s, float).tolist()), tuple(np.asarray(xm, float).tolist()), (*st.p, *st.dist),
                g.sigma, g.km, g.bm, tuple(np.asarray(um, float).tolist())]

    def errors(self, st: ModelFollowingState, s: np.ndarray, xm: np.ndarray) -> np.ndarray:
        """[e1, ė1, e2, ė2, ë2, e2⁽³⁾] (the last two from the model, as the law sees them)."""
        a = self._args(st, s, xm, np.zeros(2))
        return np.array([xm[0] - s[0], xm[1] - s[3], xm[4] - s[2], xm[5] - s[5], FNS["h2"](*a), FNS["h3"](*a)])

    def step(self, st: ModelFollowingState, obs: np.ndarray, ref: Ref, dt: float
             ) -> tuple[ModelFollowingState, tuple[float, float]]:
        """(u1, u2) for the state ``obs`` (estimated) and the model's ``(x_M, u_M)``; the state
        comes back as it was unless the law fell back (its counter then moves)."""
        xm, um = ref
        a = self._args(st, obs, xm, um)
        th = a[0][1]
        try:
            u1 = float(FNS["u1"](*a)) if abs(math.cos(th)) > COS_MIN else math.nan
            if math.isfinite(u1) and abs(u1) >= U1_MIN:
                e2, de2 = a[1][4] - a[0][2], a[1][5] - a[0][5]
                h2, h3 = FNS["h2"](*a), FNS["h3"](*a)
                sg = a[3][2:]  # σ21 .. σ24
                v2 = -sg[3] * h3 - sg[2] * h2 - sg[1] * de2 - sg[0] * e2
                u2 = float((v2 - FNS["R2"](*a)) / FNS["D2"](*a))
                if math.isfinite(u2):
                    return st, (u1, u2)
        except (ArithmeticError, ValueError):  # a float overflowed or divided by zero: the fallback
            pass
        hover = hover_u1(np.asarray(st.p), float(obs[0]), st.dist[0])
        return replace(st, singular=st.singular + 1), (max(hover, U1_MIN), float((-8.0 * th - 2.0 * obs[4]) / st.p[7]))
