"""Artificial potential fields for collision avoidance (seed 000, REFERENCE §A).

    B_a(l) = exp((l − r)/(l − R))  for r ≤ l < R,  0 otherwise;     V_a(l) = B_a / (1 − B_a)

V_a → +∞ as l → r⁺ and V_a = 0 for l ≥ R (smoothly: every derivative vanishes there).  The
first three derivatives are the seed's closed forms (checked against finite differences and
against sympy in ``tests/robot_agent/test_apf.py``):

    V'   = (r − R) e / ((l − R)² (e − 1)²)
    V''  = (R − r)(r + r e − 2l + 2l e + R − 3R e) e / ((l − R)⁴ (e − 1)³)
    V''' = (R − r) e P(l, e) / ((l − R)⁶ (e − 1)⁴),   e = B_a(l), P the seed's polynomial.

For a pair at positions p_i, p_j, d = p_i − p_j, l = |d|, the gradient with respect to p_i is
g = V'(l) d / l = φ(l) d with φ = V'/l, and its time derivatives follow from

    ġ = φ ḋ + φ' l̇ d,      g̈ = φ d̈ + 2 φ' l̇ ḋ + (φ'' l̇² + φ' l̈) d,
    φ' = V''/l − V'/l²,   φ'' = V'''/l − 2V''/l² + 2V'/l³,   l̇ = dᵀḋ/l,   l̈ = (ḋᵀḋ + dᵀd̈ − l̇²)/l

— what the VFO needs for θ̇_a (with ġ) and, with dynamics, for θ̈_a (with g̈), from the model
rather than by differencing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mechalab.protocol.compiled import njit

__all__ = ["PairGeometry", "derivs", "pair_geometry", "pair_gradient", "potential", "potential_derivatives"]


@njit(cache=True)
def derivs(l: float, r: float, R: float) -> tuple[float, float, float]:
    """V', V'' and V''' at l of one pair (0 outside (r, R)): the seed's closed forms."""
    if not (r < l < R):
        return 0.0, 0.0, 0.0
    e = np.exp((l - r) / (l - R))
    lr = l - R
    em1 = e - 1.0
    d1 = (r - R) * e / (lr**2 * em1**2)
    d2 = (R - r) * (r + r * e - 2 * l + 2 * l * e + R - 3 * R * e) * e / (lr**4 * em1**3)
    e2 = e * e
    poly = (-24 * l * R * e + 8 * R * r * e - 6 * l * r * e2 + 18 * l * R * e2 + 8 * R * r * e2 - 6 * l**2 * e2
            - r**2 * e2 - 13 * R**2 * e2 + 6 * r * l - r**2 - R**2 - 6 * l**2 + 6 * l * R + 8 * R**2 * e
            - 4 * r**2 * e + 12 * e * l**2 - 4 * R * r)
    d3 = (R - r) * e * poly / (lr**6 * em1**4)
    return d1, d2, d3


@njit(cache=True)
def _derivs_array(l: np.ndarray, r: np.ndarray, R: np.ndarray, out: np.ndarray) -> None:
    for k in range(l.size):
        out[0, k], out[1, k], out[2, k] = derivs(l[k], r[k], R[k])


def potential(l: np.ndarray, r: float | np.ndarray, R: float | np.ndarray) -> np.ndarray:
    """V_a(l); +inf at or below r, 0 from R on."""
    l, r, R = np.broadcast_arrays(np.asarray(l, float), np.asarray(r, float), np.asarray(R, float))
    inside = (l > r) & (l < R)
    v = np.where(l <= r, np.inf, 0.0)
    li, ri, Ri = l[inside], r[inside], R[inside]  # usually a few of many pairs: the exponential only there
    with np.errstate(over="ignore"):
        e = np.exp((li - ri) / (li - Ri))
        v[inside] = e / (1.0 - e)
    return v


def potential_derivatives(l: np.ndarray, r: float | np.ndarray, R: float | np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V'(l), V''(l), V'''(l) elementwise (0 outside (r, R))."""
    l, r, R = np.broadcast_arrays(np.asarray(l, float), np.asarray(r, float), np.asarray(R, float))
    out = np.empty((3, l.size))
    _derivs_array(np.ascontiguousarray(l).ravel(), np.ascontiguousarray(r).ravel(), np.ascontiguousarray(R).ravel(),
                  out)
    return out[0].reshape(l.shape), out[1].reshape(l.shape), out[2].reshape(l.shape)


@dataclass(frozen=True)
class PairGeometry:
    """What the pair terms need from positions alone: d, l, which pairs interact, φ, φ', φ''."""

    d: np.ndarray  # (..., 2)
    inside: np.ndarray  # (...)
    li: np.ndarray  # 1/l inside, 0 outside
    phi: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray

    def gradient(self) -> np.ndarray:
        """g = φ d, (..., 2)."""
        return self.phi[..., None] * self.d

    def gradient_dot(self, dd: np.ndarray) -> np.ndarray:
        """ġ for relative velocities ``dd``."""
        ldot = np.sum(self.d * dd, axis=-1) * self.li
        return self.phi[..., None] * dd + (self.phi1 * ldot)[..., None] * self.d

    def gradient_ddot(self, dd: np.ndarray, ddd: np.ndarray) -> np.ndarray:
        """g̈ for relative velocities ``dd`` and accelerations ``ddd``."""
        d, li = self.d, self.li
        ldot = np.sum(d * dd, axis=-1) * li
        lddot = (np.sum(dd * dd, axis=-1) + np.sum(d * ddd, axis=-1) - ldot**2) * li
        return (self.phi[..., None] * ddd + (2 * self.phi1 * ldot)[..., None] * dd
                + (self.phi2 * ldot**2 + self.phi1 * lddot)[..., None] * d)


def pair_geometry(d: np.ndarray, r: np.ndarray | float, R: np.ndarray | float) -> PairGeometry:
    """Pair terms of V_a(|d|) for relative positions ``d`` (..., 2); r, R broadcastable to (...).

    The potential's derivatives are evaluated only for the pairs inside their interaction radius
    (usually a few), the rest are zero."""
    l = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    r = np.broadcast_to(r, l.shape)
    R = np.broadcast_to(R, l.shape)
    inside = (l > r) & (l < R)
    z = np.zeros(l.shape)
    if not inside.any():
        return PairGeometry(d, inside, z, z, z, z)
    li_in = 1.0 / l[inside]
    v1, v2, v3 = potential_derivatives(l[inside], r[inside], R[inside])
    li, phi, phi1, phi2 = z, z.copy(), z.copy(), z.copy()
    li = z.copy()
    li[inside] = li_in
    phi[inside] = v1 * li_in
    phi1[inside] = v2 * li_in - v1 * li_in**2
    phi2[inside] = v3 * li_in - 2 * v2 * li_in**2 + 2 * v1 * li_in**3
    return PairGeometry(d, inside, li, phi, phi1, phi2)


def pair_gradient(
    d: np.ndarray, dd: np.ndarray, ddd: np.ndarray, r: np.ndarray, R: np.ndarray, order: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gradient g of V_a(|d|) with respect to p_i and its first and second time derivatives.

    ``d``, ``dd``, ``ddd``: (..., 2) relative position p_i − p_j and its first two derivatives;
    ``r``, ``R`` broadcastable to (...).  Returns g, ġ, g̈ (..., 2) and ``inside`` (...) — the
    pairs within their interaction radius.  ``order`` 0/1/2 skips what is not needed.
    """
    geo = pair_geometry(d, r, R)
    g = geo.gradient()
    gd = geo.gradient_dot(dd) if order >= 1 else np.zeros_like(g)
    gdd = geo.gradient_ddot(dd, ddd) if order >= 2 else np.zeros_like(g)
    return g, gd, gdd, geo.inside
