"""Online identification of p1..p10 by recursive least squares, two ways (REFERENCE.md §D).

Each axis equation is linear in its parameters, ``q̈ = φ(q, q̇, u)ᵀ θ``:
ε: φ = [cosε, sinε, ε̇, cosθ u1] (p1..p4); θ: [cosθ, sinθ, θ̇, u2] (p5..p8); φ: [φ̇, sinθ u1]
(p9, p10).  With ``extended`` a constant column on the travel axis stands for model uncertainty
and external disturbance (a gust, dry friction: the variant that gave the seed's best results).
On ε and θ a constant column is collinear with cos ε and cos θ over the flight envelope
(|ε|, |θ| < 0.6 rad): the pair is unidentifiable, and in a run here its transient drove the loop
unstable, so those axes keep their four parameters.

* ``de`` — the differential-equation model: q̇ and q̈ estimated from the encoders (a filtered
  derivative and a second difference).  Quantization noise in q̈ enters the regression directly.
* ``integral`` — both sides under the double window operator
  ``I[f](t) = ∫_{t−T}^{t} ∫_{τ−T}^{τ} f(s) ds dτ``: the left side becomes
  ``q(t) − 2q(t−T) + q(t−2T)``, a velocity column ``I₁[q(τ) − q(τ−T)]``: no derivative of a
  measurement anywhere, and the operator low-passes the encoder noise.

Recursive least squares with exponential forgetting; estimates are projected onto the signs the
physics fixes (p4, p8 > 0, p10 < 0, friction terms ≤ 0) so the controller never divides by a
wrong-signed gain.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

AXES = {0: [0, 1, 2, 3], 1: [4, 5, 6, 7], 2: [8, 9]}  # axis -> indices of p
VELOCITY_COLUMN = {0: 2, 1: 2, 2: 0}  # which column of each axis is its own velocity
SIGN = {2: -1, 3: 1, 6: -1, 7: 1, 8: -1, 9: -1}  # p index -> required sign


def regressors(q: np.ndarray, dq: np.ndarray, u1: float, u2: float) -> list[np.ndarray]:
    e, th, _ = q
    return [np.array([np.cos(e), np.sin(e), dq[0], np.cos(th) * u1]),
            np.array([np.cos(th), np.sin(th), dq[1], u2]),
            np.array([dq[2], np.sin(th) * u1])]


@dataclass
class RLS:
    theta: np.ndarray
    lam: float = 0.9995
    P: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self) -> None:
        if self.P.size == 0:
            self.P = np.eye(len(self.theta)) * 10.0

    def update(self, phi: np.ndarray, y: float) -> None:
        Pphi = self.P @ phi
        k = Pphi / (self.lam + phi @ Pphi)
        self.theta = self.theta + k * (y - phi @ self.theta)
        self.P = (self.P - np.outer(k, Pphi)) / self.lam
        if np.trace(self.P) > 1e6:  # covariance wind-up under poor excitation
            self.P *= 1e6 / np.trace(self.P)


class Identifier:
    """Feeds measurements at the control rate (1 kHz), updates the estimates every ``every``."""

    def __init__(self, p0: np.ndarray, method: str = "integral", extended: bool = False, dt: float = 1e-3,
                 window: float = 0.5, every: int = 10, lam: float = 0.9995) -> None:
        if method not in ("de", "integral"):
            raise ValueError(f"method {method!r}: de or integral")
        self.method, self.dt, self.every = method, dt, every
        self.p0 = np.asarray(p0, float)
        self.ext = [False, False, extended]  # which axes carry the constant column
        self.rls = [RLS(np.append(self.p0[idx], 0.0) if self.ext[ax] else self.p0[idx].copy(), lam)
                    for ax, idx in AXES.items()]
        self.n = round(window / dt)
        self.k = 0
        # integral method: cumulative trapezoid sums C1 of every column (and of the inner windows)
        cols = [len(i) + (1 if self.ext[ax] else 0) for ax, i in AXES.items()]
        self._c1 = [np.zeros(c) for c in cols]
        self._c2 = [np.zeros(c) for c in cols]
        self._prev = [np.zeros(c) for c in cols]
        self._prev_i1 = [np.zeros(c) for c in cols]
        self._hist_c1: deque[list[np.ndarray]] = deque(maxlen=self.n + 1)
        self._hist_c2: deque[list[np.ndarray]] = deque(maxlen=self.n + 1)
        self._hist_q: deque[np.ndarray] = deque(maxlen=2 * self.n + 1)
        self._dq_prev: np.ndarray | None = None

    @property
    def p(self) -> np.ndarray:
        out = self.p0.copy()
        for r, idx in zip(self.rls, AXES.values(), strict=True):
            out[idx] = r.theta[: len(idx)]
        for i, sgn in SIGN.items():
            out[i] = sgn * max(sgn * out[i], 1e-4 * abs(self.p0[i]) + 1e-9)
        return out

    @property
    def disturbance(self) -> np.ndarray:
        return np.array([r.theta[-1] if ext else 0.0 for r, ext in zip(self.rls, self.ext, strict=True)])

    def _cols(self, q: np.ndarray, dq: np.ndarray, u1: float, u2: float) -> list[np.ndarray]:
        cs = regressors(q, dq, u1, u2)
        return [np.append(c, 1.0) if ext else c for c, ext in zip(cs, self.ext, strict=True)]

    def feed(self, q: np.ndarray, dq: np.ndarray, u1: float, u2: float) -> None:
        """One control period: encoder angles ``q``, estimated rates ``dq``, inputs applied."""
        self.k += 1
        if self.method == "de":
            if self._dq_prev is not None and self.k % self.every == 0:
                ddq = (dq - self._dq_prev) / self.dt
                for ax, (r, phi) in enumerate(zip(self.rls, self._cols(q, dq, u1, u2), strict=True)):
                    r.update(phi, float(ddq[ax]))
            self._dq_prev = dq.copy()
            return
        # integral operator: velocity columns carry q itself (their integral is a difference of q)
        cols = self._cols(q, np.zeros(3), u1, u2)
        for ax, c in enumerate(cols):
            self._c1[ax] = self._c1[ax] + 0.5 * self.dt * (c + self._prev[ax])
            self._prev[ax] = c
        self._hist_c1.append([c.copy() for c in self._c1])
        self._hist_q.append(q.copy())
        if len(self._hist_c1) <= self.n:
            return
        old = self._hist_c1[0]
        q_t, q_tT = self._hist_q[-1], self._hist_q[-1 - self.n]
        for ax in range(3):
            w = self._c1[ax] - old[ax]  # I1 of each column over [t-T, t]
            w[VELOCITY_COLUMN[ax]] = q_t[ax] - q_tT[ax]  # I1[q̇] = Δ_T q
            self._c2[ax] = self._c2[ax] + 0.5 * self.dt * (w + self._prev_i1[ax])
            self._prev_i1[ax] = w
        self._hist_c2.append([c.copy() for c in self._c2])
        if len(self._hist_c2) <= self.n or len(self._hist_q) <= 2 * self.n or self.k % self.every:
            return
        old2 = self._hist_c2[0]
        q_t2T = self._hist_q[0]
        lhs = q_t - 2 * q_tT + q_t2T
        for ax, r in enumerate(self.rls):
            r.update(self._c2[ax] - old2[ax], float(lhs[ax]))
