"""Online identification of p1..p10 by recursive least squares, two ways (REFERENCE.md §D).

Each axis equation is linear in its parameters, ``q̈ = φ(q, q̇, u)ᵀ θ``:
ε: φ = [cosε, sinε, ε̇, cosθ u1] (p1..p4); θ: [cosθ, sinθ, θ̇, u2] (p5..p8); φ: [φ̇, sinθ u1]
(p9, p10).  With ``extended`` a constant column on the travel axis stands for model uncertainty
and external disturbance (a gust, dry friction: the variant that gave the seed's best results).
On ε and θ a constant column is collinear with cos ε and cos θ over the flight envelope
(|ε|, |θ| < 0.6 rad): the pair is unidentifiable, and in a run here its transient drove the loop
unstable, so those axes keep their four parameters.

* ``de`` — the differential-equation model, by state-variable filters: the same critically
  damped filter ``H(s) = ω_f²/(s + ω_f)²`` is applied to both sides, so ``H[q̈] = H[φ]ᵀθ`` holds
  exactly.  ``H[q̈]`` and ``H[q̇]`` are read off the filter's own states (no difference of a
  measurement), every other column is filtered alike — no phase mismatch between the sides.
  What remains is the seed's handicap: the encoder's quantization, amplified by ``ω_f²`` in
  ``H[q̈]``, and the same noise in the velocity column (a regressor error, which biases LS).
* ``integral`` — both sides under the double window operator
  ``I[f](t) = ∫_{t−T}^{t} ∫_{τ−T}^{τ} f(s) ds dτ``: the left side becomes
  ``q(t) − 2q(t−T) + q(t−2T)``, a velocity column ``I₁[q(τ) − q(τ−T)]``: no derivative of a
  measurement anywhere, and the operator low-passes the encoder noise.

Recursive least squares with exponential forgetting; estimates are projected onto the signs the
physics fixes (p4, p8 > 0, p10 < 0, friction terms ≤ 0) so the controller never divides by a
wrong-signed gain.

Samples taken while an axis rests on a mechanical stop are not used for that axis (``contact``):
the stop's reaction torque is not in the model, so there the regression equation is false — the
pitch pinned at 32° with u2 pushing into it reads as "u2 does nothing" and drives p8 to zero
(measured: p8 fell to 0.2 % of its value after 1.5 s on the stop, u2 = v/D2 with D2 ∝ p8 then
saturated both motors for 9 s and the elevation error grew to 0.12 rad RMS).  With the integral
operator every window of 2T that holds such a sample is dropped.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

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
                 window: float = 0.5, every: int = 10, lam: float = 0.9995, omega_f: float = 10.0) -> None:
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
        # differential-equation method: state-variable filters (value, rate) of q and of every column
        self.omega_f = omega_f
        self._svf_q: np.ndarray | None = None  # (2, 3)
        self._svf_c: list[np.ndarray] | None = None  # per axis (2, ncols)
        self._q_last: np.ndarray | None = None  # the previous sample
        self._q_in: np.ndarray | None = None  # the angle filter's last input
        self._last_contact = np.full(3, -(10**9))  # control period of each axis' last stop contact
        self.skipped = np.zeros(3, int)  # updates not made, per axis, because of a stop contact
        self.updates = 0  # estimate updates made: ``p`` and ``disturbance`` change only when it does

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

    def _svf(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One period of ``H`` on the states ``x = [value, rate]`` (exact for ``u`` held over the
        period: the filter is linear, so its zero-order-hold transition is a 2×2 matrix)."""
        return self._ad @ x + np.outer(self._bd, u)

    def _feed_de(self, q_now: np.ndarray, u1: float, u2: float) -> None:
        # the columns at the middle of the period just ended (its inputs were held over it, the
        # angles are sampled at its ends: their mean is the mid-period value to O(dt²)), filtered
        # as held; the angles themselves through a first-order hold, so that H[q̈] read off the
        # filter at the sample instant has no sawtooth of a staircase in it (ω_f²·dt/2·q̇ of error)
        q_mid = q_now if self._q_last is None else 0.5 * (q_now + self._q_last)
        cols = self._cols(q_mid, np.zeros(3), u1, u2)
        if self._svf_q is None:  # start at rest on the first sample
            w = self.omega_f
            A = np.array([[0.0, 1.0], [-w * w, -2 * w]])
            b = np.array([0.0, w * w])
            M = np.zeros((4, 4))
            M[:2, :2], M[:2, 2], M[2, 3] = A * self.dt, b * self.dt, self.dt
            E = expm(M)  # [x, u, u̇]: x(dt) = E₁₁x + E₁₂u₀ + E₁₃(u₁ − u₀)/dt
            self._ad, self._bd = E[:2, :2], E[:2, 2]
            self._b_foh = (E[:2, 2] - E[:2, 3] / self.dt, E[:2, 3] / self.dt)
            self._svf_q = np.vstack([q_now, np.zeros(3)])
            self._svf_c = [np.vstack([c, np.zeros_like(c)]) for c in cols]
            self._q_last = self._q_in = q_now.copy()
            return
        assert self._svf_c is not None and self._q_last is not None
        b0, b1 = self._b_foh
        self._svf_q = self._ad @ self._svf_q + np.outer(b0, self._q_last) + np.outer(b1, q_now)
        self._q_last = self._q_in = q_now.copy()
        self._svf_c = [self._svf(x, c) for x, c in zip(self._svf_c, cols, strict=True)]
        if self.k % self.every or self.k < 5 * self.omega_f ** -1 / self.dt:  # filters settled
            return
        for ax, (r, (phi, y)) in enumerate(zip(self.rls, self.de_regression(), strict=True)):
            if self._clear(ax, round(5 / (self.omega_f * self.dt))):  # the filter forgets a contact in ~5/ω_f
                r.update(phi, y)
                self.updates += 1

    def de_regression(self) -> list[tuple[np.ndarray, float]]:
        """Per axis (H[φ], H[q̈]) from the filters' states after the last sample: H[q̈] and H[q̇]
        from the angle filter's own states, the other columns filtered alike."""
        assert self._svf_q is not None and self._svf_c is not None and self._q_in is not None
        w = self.omega_f
        qf, dqf = self._svf_q
        ddqf = w * w * (self._q_in - qf) - 2 * w * dqf
        out = []
        for ax in range(3):
            phi = self._svf_c[ax][0].copy()
            phi[VELOCITY_COLUMN[ax]] = dqf[ax]
            out.append((phi, float(ddqf[ax])))
        return out

    def _clear(self, ax: int, span: int) -> bool:
        """No stop contact on axis ``ax`` within the last ``span`` control periods."""
        if self.k - self._last_contact[ax] > span:
            return True
        self.skipped[ax] += 1
        return False

    def feed(self, q: np.ndarray, dq: np.ndarray, u1: float, u2: float,
             contact: np.ndarray | None = None) -> None:
        """One control period: encoder angles ``q``, estimated rates ``dq``, inputs applied, and
        which axes are on a mechanical stop now (``contact``, bool per axis)."""
        self.k += 1
        if contact is not None:
            self._last_contact[np.asarray(contact, bool)] = self.k
        if self.method == "de":
            self._feed_de(q, u1, u2)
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
            if self._clear(ax, 2 * self.n):
                r.update(self._c2[ax] - old2[ax], float(lhs[ax]))
                self.updates += 1
