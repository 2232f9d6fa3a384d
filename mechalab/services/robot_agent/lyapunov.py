"""The Lyapunov function of the VFO + APF closed loop and the seed's bound on it (seed 000,
"VFO with collision avoidance — stability"; REFERENCE §A).

Per robot i, with e_i = q_di − q_i (the reference it follows, frozen inside APF areas):

    V_l,i = V_tl,i + V_al,i,    V_tl,i = ½ e_iᵀ e_i,
    V_al,i = Σ_j V_a(l_ij; r, R) + Σ_k V_a(l_ik; r_o,k, R_o,k)        (robots j, obstacles k)

with V_a of ``apf.py`` (+∞ at the collision radius, 0 beyond the interaction radius).  The seed
states that V_l satisfies

    V_l(t) ≤ (V_l(0) − 2(ε/λ)√V_l(0) + ε²/λ²) e^{−λt} + 2((ε/λ)√V_l(0) − ε²/λ²) e^{−λt/2} + ε²/λ²

for positive constants ε, λ, i.e. (the right side is a square)

    √V_l(t) ≤ √V_l(0) e^{−λt/2} + (ε/λ)(1 − e^{−λt/2}),

the comparison bound of V̇ ≤ −λV + ε√V: V_l decays at rate λ into the ball V_l ≤ ε²/λ², where the
position error is at most √2·ε/λ.  The seed leaves ε and λ open.  Here λ is fixed a priori from
the gain — ``lam = k_p/2``: a quarter of the rate 2k_p at which ½|e|² decays under ė = −k_p e, a margin of 4
for the sampling, the delays, the limits and the motors' spin-up (Do's law: half its kinematic
rate k_0 ū_d²) — and ``epsilon_needed`` is the least ε for which the bound holds along a measured
run: a figure to check against a stated tolerance, not a fit that holds by construction.

The bound is taken from the end of the heading transient, t₀ = 3/k_a (three time constants of the
auxiliary orientation error, which decays as e^{−k_a t}): before it the kinematic VFO's error obeys
ė = −k_p e + h_⊥ with |h_⊥| = |h| |sin e_a| — the robot first turns, and V_l may rise or stay
flat — and measured from t = 0 such a start alone would make ε/λ as large as the initial error.
The same holds of any plateau: the envelope is one exponential with one ε, so where V_l stops
decreasing (an encounter: V_al grows, or the reference is frozen) the ball ε²/λ² it certifies
must contain that level.  The bound is then true but loose — it proves boundedness, not accuracy.
"""

from __future__ import annotations

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.apf import potential

__all__ = ["HEADING_TIME_CONSTANTS", "LAMBDA_MARGIN", "bound", "epsilon_needed", "lyapunov", "robot_distances",
           "ultimate_radius"]

LAMBDA_MARGIN = 4.0  # λ = 2k_p / LAMBDA_MARGIN
HEADING_TIME_CONSTANTS = 3.0  # the bound is taken from t₀ = this / k_a


def lyapunov(q: np.ndarray, q_ref: np.ndarray, r: np.ndarray, R: np.ndarray, obstacles: np.ndarray,
             ro: np.ndarray, Ro: np.ndarray, body_radius: float, apf: np.ndarray, d: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """V_tl and V_al along a run: ``q``, ``q_ref`` (T, N, 2) positions and followed references;
    ``r``, ``R``, ``ro``, ``Ro`` (N,) each robot's APF radii (robot pairs) and margins (obstacles:
    the collision/interaction radius is obstacle radius + body radius + margin); ``obstacles``
    (M, 3); ``apf`` (N,) which robots run an APF controller (the others get V_al = 0); ``d`` the
    robots' distances (T, N, N) if already at hand (:func:`robot_distances`).  Returns two (T, N)
    arrays; V_al is +inf where a robot is inside a collision radius."""
    q = np.asarray(q, float)
    e = np.asarray(q_ref, float) - q
    v_t = 0.5 * np.sum(e * e, axis=2)
    T, N, _ = q.shape
    v_a = np.zeros((T, N))
    if N > 1:
        d = robot_distances(q) if d is None else d  # (T, N, N)
        _pair_potentials(d, np.ascontiguousarray(np.broadcast_to(r, (N,)), dtype=float),
                         np.ascontiguousarray(np.broadcast_to(R, (N,)), dtype=float), v_a)
    obstacles = np.asarray(obstacles, float).reshape(-1, 3)
    if len(obstacles):
        dob = np.linalg.norm(q[:, :, None, :] - obstacles[None, None, :, :2], axis=3)  # (T, N, M)
        base = obstacles[None, None, :, 2] + body_radius
        v_a += potential(dob, base + ro[None, :, None], base + Ro[None, :, None]).sum(axis=2)
    v_a = np.where(np.asarray(apf, bool)[None, :], v_a, 0.0)
    return v_t, v_a


@njit(cache=True)
def _distances(q: np.ndarray, out: np.ndarray) -> None:
    for t in range(q.shape[0]):
        for i in range(q.shape[1]):
            out[t, i, i] = 0.0
            for j in range(i + 1, q.shape[1]):
                dx, dy = q[t, i, 0] - q[t, j, 0], q[t, i, 1] - q[t, j, 1]
                out[t, i, j] = out[t, j, i] = np.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def _pair_potentials(d: np.ndarray, r: np.ndarray, R: np.ndarray, out: np.ndarray) -> None:
    """out[t, i] += Σ_{j≠i} V_a(d[t, i, j]) with robot i's radii (``apf.potential``, pair by pair:
    +inf at or inside r, 0 from R on)."""
    for t in range(d.shape[0]):
        for i in range(d.shape[1]):
            acc = 0.0
            for j in range(d.shape[2]):
                l = d[t, i, j]
                if j == i or not l < R[i]:
                    continue
                if l <= r[i]:
                    acc = np.inf
                    continue
                e = np.exp((l - r[i]) / (l - R[i]))
                acc += e / (1.0 - e)
            out[t, i] += acc


def robot_distances(q: np.ndarray) -> np.ndarray:
    """(T, N, N) centre distances between the robots at positions ``q`` (T, N, 2) (diagonal 0)."""
    q = np.ascontiguousarray(q, dtype=float)
    out = np.empty((q.shape[0], q.shape[1], q.shape[1]))
    _distances(q, out)
    return out


def bound(t: np.ndarray, v0: float, lam: float, eps: float) -> np.ndarray:
    """The seed's envelope on V_l(t) for V_l(0) = ``v0``."""
    x = np.exp(-0.5 * lam * np.asarray(t, float))
    return (np.sqrt(v0) * x + (eps / lam) * (1.0 - x)) ** 2


def epsilon_needed(t: np.ndarray, v: np.ndarray, lam: float) -> float:
    """The least ε ≥ 0 for which ``bound(t, v[0], lam, ε)`` ≥ ``v`` at every sample (t from 0).

    The bound grows with ε, so at each sample the ε that makes it tight is
    λ (√V(t) − √V(0) e^{−λt/2}) / (1 − e^{−λt/2}); the largest over the run is the answer
    (+inf if V_l is ever infinite)."""
    t = np.asarray(t, float) - float(t[0])
    v = np.asarray(v, float)
    if not np.all(np.isfinite(v)):
        return float("inf")
    x = np.exp(-0.5 * lam * t[1:])
    need = lam * (np.sqrt(v[1:]) - np.sqrt(v[0]) * x) / (1.0 - x)
    return float(max(0.0, need.max())) if need.size else 0.0


def ultimate_radius(eps: float, lam: float) -> float:
    """[m] The position error the bound allows in the steady state: V_tl ≤ ε²/λ² ⇒ |e| ≤ √2·ε/λ."""
    return float(np.sqrt(2.0) * eps / lam)
