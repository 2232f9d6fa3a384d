"""Swarm of 2-link mobile manipulators under the Lyapunov-based control scheme (seed 001,
REFERENCE §B): the model (1), body centres (2), every avoidance function (3)–(13), the Lyapunov
function (14) and the controllers (15) with their f and g terms. Free of I/O; vectorised over the
swarm, so one call serves ``lab sim`` (all robots) and a live agent (its own row).

State X[i] = (x, y, θ1, θ2, θ3, v, ω1, ω2, ω3), (x, y) the end effector, row 0 the leader.

How (15) is obtained — and checked. With L = Σ_i [V_i + F_i B_i] (B_i = A_i + σ_i/Q_i, A_i the
sum of tuning/avoidance ratios of (14)), L̇ along (1) is linear in the accelerations; the
printed controllers make it −Σ δ (v² + ω²). They are written in terms of

    f_i1, f_i2   ∂L/∂(x_i, y_i) with the body centres held fixed,
    f_i3 … f_i8  ∂L/∂(x_im, y_im), the centres of the platform, link 1 and link 2,
    g_i1 … g_i3  ∂L/∂θ_ik with the end effector and centres held fixed,
    g_i4 … g_i7  ∂L/∂(v, ω1, ω2, ω3) divided by the velocity: 1 + F_i β_ir / U_ir²,

and the chain rule through (2) (∂x_im/∂θ_k) gives exactly the coefficients of (15) (the ½f_i3
etc.). Each of these partials is derived here by hand and checked in the tests against the
complex-step derivative of :func:`lyapunov` — L as printed in (14), evaluated on complex
numbers — at random states (to 1e-9; measured ~1e-15 relative). The complex step is automatic
differentiation in forward mode carried by complex arithmetic: ∂L/∂x = Im L(x + ih)/h with no
difference quotient, so nothing cancels, and at h = 1e-30 the truncation term h²·L‴/6 is far
below rounding — the derivative of the code of (14) itself, not an estimate of it.

The seed's inconsistencies, resolved (REFERENCE §B):

* Table 2 names the dimensions ℓ0, b0, ℓ1, ℓ2; the model uses l1, b1 (platform length, width),
  l2, l3 (links): ℓ0 → l1, b0 → b1, ℓ1 → l2, ℓ2 → l3.
* (4) and Remark 2 say ‖d_i − d_j‖ < M_ij², but R_ij = ½(M_ij² − ‖d_i − d_j‖²) > 0 means
  ‖d_i − d_j‖ < M_ij: the latter is used.
* The printed f/g list differs from the derivatives of (14) in four places. ``law: gradient`` (the
  default) uses the derivatives; ``law: printed`` uses every term exactly as printed, which are:

  1. f_02 carries (x_0 − x_j) and (x_i − x_0) in its R terms where (y_0 − y_j), (y_i − y_0) are meant;
  2. the bracket multiplying a follower's ghost-target error in the leader's f_03/f_04 is
     [1 + A_i], without the σ_i/Q_i that F_i also multiplies in (14);
  3. the leader's f_03, f_04, f_05 and f_07 weight its own inter-robot terms φ_mu0j/MO² by "F_i"
     where F_0 is meant (f_06, f_08 have F_0); i is unbound in those lines, the only index in
     scope is the sum's j, so ``printed`` reads it as F_j;
  4. every ghost-wall term (f_i3 … f_i8, leader and followers) is weighted by ψ where L has ζ
     (ψ = 0.01 against ζ = 1.2 in the Tables: walls 120 times weaker), and its bracket
     (1 − Δa q1)(x − c) − Δb q1 (y − d) moves the closest point along the wall even where that
     point is a wall's end (the derivative of the clamped foot is zero there; inside the segment
     both agree).

  ``slips`` (scenario key ``printed_slips``) keeps a subset of the four, to tell which one matters.
  Under ``printed`` the controllers are no longer −∇L·(…): L̇ ≤ 0 need not hold, and ``lab sim``
  measures L̇ from the exact gradient whatever the law. The tests show each printed line.
* Scenario 1's Table 2 has M_03 = 4.5 m while the initial distance of A_0 and A_3 is 5 m (R_03 < 0:
  the start is outside D(L)); M_30 = 5.5 m and the arrowhead's symmetry (M_01 = 5.5 m) say M_03 =
  5.5 m: the scenario file uses that.
* Neither the ghost walls' coordinates nor the target radii are given: each target gets three
  walls (front, left, right, in the frame of its final platform heading) at documented distances
  in the scenario file; the target radius is a scenario parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mechalab.protocol import integrate
from mechalab.protocol.integrate import BarrierCrossedError, StepControlled

NX = 9
X_, Y_, T1, T2, T3, V_, W1, W2, W3 = range(NX)


@dataclass(frozen=True)
class SwarmParams:
    """Everything (14) and (15) need; arrays are per robot (row 0 the leader)."""

    l1: float  # platform length
    b1: float  # platform width
    l2: float  # link 1
    l3: float  # link 2
    eps: tuple[float, float, float]  # clearance ε1, ε2, ε3
    target0: np.ndarray  # (2,) leader's target centre
    k: np.ndarray  # (N, 2) ghost offsets of the followers (row 0 unused)
    final: np.ndarray  # (N, 3) final orientations p_i3, p_i4, p_i5
    rho: np.ndarray  # (N, 3) angle-gain parameters
    M: np.ndarray  # (N, N) maximum inter-robot distances
    eps_heading: np.ndarray  # (N,) ε_0i (row 0 unused)
    obstacles: np.ndarray  # (q, 3) centre x, y, radius
    walls: np.ndarray  # (N, 3, 4) ghost walls a1, b1, a2, b2
    eta: tuple[float, float]  # workspace [0, η1] × [0, η2]
    v_max: float
    phi_max: float
    w2_max: float
    w3_max: float
    alpha: np.ndarray = field(default_factory=lambda: np.full(8, 0.01))
    gamma: float = 0.5
    zeta: float = 1.2
    xi: np.ndarray = field(default_factory=lambda: np.full(3, 0.5))
    beta: np.ndarray = field(default_factory=lambda: np.full(4, 0.1))
    psi: float = 0.01
    phi: float = 0.5
    sigma: float = 0.1
    delta: np.ndarray = field(default_factory=lambda: np.full(4, 15.0))
    target_radius: float = 0.1
    law: str = "gradient"  # "gradient": the derivatives of (14); "printed": the f/g terms as printed
    slips: tuple[int, ...] = (1, 2, 3, 4)  # under "printed", which of the four printed slips apply (SLIPS)

    @property
    def n(self) -> int:
        return len(self.k)

    @property
    def radii(self) -> np.ndarray:
        """r1 (platform), r2 (link 1), r3 (link 2): the protective circles of (2)."""
        e1, e2, e3 = self.eps
        return np.array([math.hypot(self.l1 + 2 * e1, self.b1 + 2 * e2) / 2, self.l2 / 2, self.l3 / 2 + e3])

    @property
    def rho_min(self) -> float:
        return self.l1 / math.tan(self.phi_max)

    @property
    def u_bounds(self) -> np.ndarray:
        """The squared bounds of (13): v_max², (v_max/ρ_min)², ω2max², ω3max²."""
        return np.array([self.v_max ** 2, (self.v_max / self.rho_min) ** 2, self.w2_max ** 2, self.w3_max ** 2])

    @property
    def lengths(self) -> np.ndarray:
        return np.array([self.l1, self.l2, self.l3])


# --- geometry (2) ----------------------------------------------------------------------------------
def angles(X: np.ndarray) -> np.ndarray:
    """(N, 3) absolute angles Θ1 = θ1, Θ2 = θQ = θ1 + θ2, Θ3 = θT = θ1 + θ2 + θ3."""
    return np.cumsum(X[:, T1:T3 + 1], axis=1)


def _weights(p: SwarmParams) -> np.ndarray:
    """w[m, k']: body m's centre is d − Σ_k' w[m, k'] (cos Θ_k', sin Θ_k') (ℓ_k / 2^⌊m/k⌋)."""
    L = p.lengths
    w = np.zeros((3, 3))
    for m in range(3):
        for kk in range(m, 3):
            w[m, kk] = L[kk] / 2 if kk == m else L[kk]
    return w


def centres(X: np.ndarray, p: SwarmParams) -> np.ndarray:
    """(N, 3, 2) centres of the platform, link 1 and link 2 (2)."""
    th = angles(X)
    cs = np.stack([np.cos(th), np.sin(th)], axis=-1)  # (N, 3, 2)
    w = _weights(p)
    return X[:, None, :2] - np.einsum("mk,nkc->nmc", w, cs)


def centre_jacobian(X: np.ndarray, p: SwarmParams) -> np.ndarray:
    """(N, 3 bodies, 3 angles, 2): ∂c_m/∂θ_k = Σ_{k' ≥ max(m, k)} w[m, k'] (sin Θ_k', −cos Θ_k')."""
    th = angles(X)
    sc = np.stack([np.sin(th), -np.cos(th)], axis=-1)  # (N, 3, 2)
    w = _weights(p)
    D = np.zeros((len(X), 3, 3, 2), dtype=X.dtype)
    for m in range(3):
        for k in range(3):
            for kk in range(max(m, k), 3):
                D[:, m, k] += w[m, kk] * sc[:, kk]
    return D


def ghost_targets(C: np.ndarray, p: SwarmParams) -> np.ndarray:
    """(N, 2): the leader's target; the followers' ghosts at the leader's platform centre − k_i."""
    P = C[0, 0][None, :] - p.k
    P[0] = p.target0
    return P


# --- the avoidance functions (3)–(13) ----------------------------------------------------------------
@dataclass
class Terms:
    """Values of every function of (14) at one state (complex when the state is)."""

    C: np.ndarray  # (N, 3, 2) body centres
    P: np.ndarray  # (N, 2) targets / ghost targets
    W: np.ndarray  # (N, 8) workspace (9a–d, 10a–d)
    FO: np.ndarray  # (N, 3, q) fixed obstacles (11)
    LS: np.ndarray  # (N, 3, 3) ghost walls (7), body m × wall k
    closest: np.ndarray  # (N, 3, 3, 2) the minimum-distance points on the walls
    U: np.ndarray  # (N, 4) velocity bounds (13)
    S: np.ndarray  # (N, 3) singularities (12)
    MO: np.ndarray  # (N, N, 3, 3) inter-robot bodies (5), diagonal blocks set to 1 (unused)
    R: np.ndarray  # (N, N) maximum inter-robot distance (4), diagonal 1 (unused)
    Q: np.ndarray  # (N,) heading (6), Q_0 = 1 (unused)
    F: np.ndarray  # (N,) auxiliary (8)
    V: np.ndarray  # (N,) attractive (3)
    A: np.ndarray  # (N,) Σ tuning / avoidance of (14)
    B: np.ndarray  # (N,) A_i + σ_i/Q_i (the whole multiplier of F_i)

    def lyapunov(self) -> complex | float:
        """L of (14) from these values: Σ_i V_i + F_i A_i, plus Σ_{i ≥ 1} σ_i F_i / Q_i."""
        return (self.V + self.F * self.B).sum()


def _abs(z: np.ndarray) -> np.ndarray:
    """|z| that is complex-step safe: z·sign(Re z)."""
    return z * np.sign(np.real(z))


def terms(X: np.ndarray, p: SwarmParams, C: np.ndarray | None = None) -> Terms:
    """Every function of (14) at X; ``C`` overrides the centres (the tests differentiate with
    respect to them as independent variables)."""
    N = len(X)
    r = p.radii
    if C is None:
        C = centres(X, p)
    P = ghost_targets(C, p)
    d = X[:, :2]
    e1, e2 = p.eta
    c1, c3 = C[:, 0], C[:, 2]
    W = np.stack([c1[:, 0] - r[0], c1[:, 1] - r[0], e1 - (r[0] + c1[:, 0]), e2 - (r[0] + c1[:, 1]),
                  c3[:, 0] - r[2], c3[:, 1] - r[2], e1 - (r[2] + c3[:, 0]), e2 - (r[2] + c3[:, 1])], axis=1)
    o = p.obstacles
    if len(o):
        diff = C[:, :, None, :] - o[None, None, :, :2]
        FO = 0.5 * ((diff ** 2).sum(-1) - (r[None, :, None] + o[None, None, :, 2]) ** 2)
    else:
        FO = np.zeros((N, 3, 0), dtype=X.dtype)
    a1, b1, a2, b2 = (p.walls[..., j] for j in range(4))  # (N, 3)
    den = (a2 - a1) ** 2 + (b2 - b1) ** 2
    q1, q2 = (a2 - a1) / den, (b2 - b1) / den
    lam = (C[:, :, None, 0] - a1[:, None, :]) * q1[:, None, :] + (C[:, :, None, 1] - b1[:, None, :]) * q2[:, None, :]
    lam = np.where(np.real(lam) < 0.0, 0.0, np.where(np.real(lam) > 1.0, 1.0, lam))
    closest = np.stack([a1[:, None, :] + lam * (a2 - a1)[:, None, :], b1[:, None, :] + lam * (b2 - b1)[:, None, :]],
                       axis=-1)  # (N, m, k, 2)
    LS = 0.5 * (((C[:, :, None, :] - closest) ** 2).sum(-1) - (r[None, :, None]) ** 2)
    vel = X[:, V_:]
    U = 0.5 * (p.u_bounds[None, :] - vel ** 2)
    th2, th3 = X[:, T2], X[:, T3]
    S = np.stack([_abs(th3), math.pi - _abs(th3), 0.5 * (math.pi / 2 - th2) * (math.pi / 2 + th2)], axis=1)
    dc = C[:, None, :, None, :] - C[None, :, None, :, :]  # (i, j, m, u, 2)
    MO = 0.5 * ((dc ** 2).sum(-1) - (r[:, None] + r[None, :]) ** 2)
    eye = np.eye(N, dtype=bool)
    MO = np.where(eye[:, :, None, None], 1.0, MO)
    dd = d[:, None, :] - d[None, :, :]
    R = np.where(eye, 1.0, 0.5 * (p.M ** 2 - (dd ** 2).sum(-1)))
    Q = 0.5 * (p.eps_heading ** 2 - (X[0, T1] - X[:, T1]) ** 2)
    Q = np.where(np.arange(N) == 0, 1.0, Q)
    err = d - P
    F = 0.5 * ((err ** 2).sum(-1) + (p.rho * (X[:, T1:T3 + 1] - p.final) ** 2).sum(-1))
    V = 0.5 * ((err ** 2).sum(-1) + (vel ** 2).sum(-1))
    off = ~eye
    A = ((p.alpha[None, :] / W).sum(1) + (p.gamma / FO).sum((1, 2)) + (p.zeta / LS).sum((1, 2))
         + (p.beta[None, :] / U).sum(1) + (p.xi[None, :] / S).sum(1)
         + np.where(off[:, :, None, None], p.phi / MO, 0.0).sum((1, 2, 3)) + np.where(off, p.psi / R, 0.0).sum(1))
    sig = np.where(np.arange(N) == 0, 0.0, p.sigma)
    B = A + sig / Q
    return Terms(C, P, W, FO, LS, closest, U, S, MO, R, Q, F, V, A, B)


def lyapunov(X: np.ndarray, p: SwarmParams, C: np.ndarray | None = None) -> complex | float:
    """L of (14) at a state."""
    return terms(X, p, C).lyapunov()


def contributions(t: Terms, p: SwarmParams) -> dict[str, float]:
    """L (14) split into its terms, summed over the swarm, keyed ``V A3`` (V_i of robot 3) or
    ``F·ψ/R A0`` (F_i times that family of ratios): which part of L holds a swarm up."""
    N = len(t.F)
    off = ~np.eye(N, dtype=bool)
    fam = {
        "α/W": (p.alpha[None, :] / t.W).sum(1), "γ/FO": (p.gamma / t.FO).sum((1, 2)),
        "ζ/LS": (p.zeta / t.LS).sum((1, 2)), "β/U": (p.beta[None, :] / t.U).sum(1), "ξ/S": (p.xi[None, :] / t.S).sum(1),
        "φ/MO": np.where(off[:, :, None, None], p.phi / t.MO, 0.0).sum((1, 2, 3)),
        "ψ/R": np.where(off, p.psi / t.R, 0.0).sum(1),
        "σ/Q": np.where(np.arange(N) == 0, 0.0, p.sigma / t.Q),
    }
    out = {f"V A{i}": float(np.real(t.V[i])) for i in range(N)}
    for name, v in fam.items():
        for i in range(N):
            out[f"F·{name} A{i}"] = float(np.real(t.F[i] * v[i]))
    return out


def top_contributions(t: Terms, p: SwarmParams, n: int = 5) -> list[tuple[str, float]]:
    """The ``n`` largest terms of L (14) at a state, largest first."""
    c = contributions(t, p)
    return sorted(c.items(), key=lambda kv: -abs(kv[1]))[:n]


def domain_margins(t: Terms) -> dict[str, float]:
    """The smallest value of every avoidance function: all > 0 means x ∈ D(L) (no collision,
    no boundary, singularity, heading or velocity-bound violation)."""
    N = len(t.F)
    off = ~np.eye(N, dtype=bool)
    return {"W": float(t.W.min()), "FO": float(t.FO.min()) if t.FO.size else math.inf, "LS": float(t.LS.min()),
            "U": float(t.U.min()), "S": float(t.S.min()), "MO": float(t.MO[off].min()) if N > 1 else math.inf,
            "R": float(t.R[off].min()) if N > 1 else math.inf, "Q": float(t.Q[1:].min()) if N > 1 else math.inf}


# --- the f and g terms of (15), derived from (14) ---------------------------------------------------
LAWS = ("gradient", "printed")
SLIPS = (1, 2, 3, 4)  # the printed list's four departures from ∂L (module docstring)


@dataclass
class Partials:
    f: np.ndarray  # (N, 8) f_i1 … f_i8
    g: np.ndarray  # (N, 7) g_i1 … g_i7
    terms: Terms
    law: str = "gradient"


def partials(X: np.ndarray, p: SwarmParams, t: Terms | None = None, law: str | None = None) -> Partials:
    """The f and g terms of (15) under ``law`` (default ``p.law``; see the module docstring)."""
    law = law or p.law
    if law not in LAWS:
        raise ValueError(f"law {law!r}: expected one of {LAWS}")
    printed = law == "printed"
    slip = {k: printed and k in p.slips for k in SLIPS}
    N = len(X)
    t = t or terms(X, p)
    d = X[:, :2]
    F, B, C = t.F, t.B, t.C
    off = ~np.eye(N, dtype=bool)
    err = d - t.P
    f = np.zeros((N, 8))
    # f_i1, f_i2: V_i and F_i through (d − p), R_ij and R_ji through d_i − d_j
    kR = np.where(off, p.psi / t.R ** 2, 0.0)
    wR = F[:, None] * kR + (F[:, None] * kR).T  # F_i ψ/R_ij² + F_j ψ/R_ji²
    f[:, 0:2] = (1.0 + B)[:, None] * err + (wR[:, :, None] * (d[:, None, :] - d[None, :, :])).sum(1)
    if slip[1]:  # (1) f_02 with the x differences
        f[0, 1] = (1.0 + B[0]) * err[0, 1] + (wR[0] * (d[0, 0] - d[:, 0])).sum()
    # f_i3 … f_i8: through the centres
    fc = np.zeros((N, 3, 2))
    a = p.alpha
    fc[:, 0, 0] = -F * (a[0] / t.W[:, 0] ** 2 - a[2] / t.W[:, 2] ** 2)
    fc[:, 0, 1] = -F * (a[1] / t.W[:, 1] ** 2 - a[3] / t.W[:, 3] ** 2)
    fc[:, 2, 0] = -F * (a[4] / t.W[:, 4] ** 2 - a[6] / t.W[:, 6] ** 2)
    fc[:, 2, 1] = -F * (a[5] / t.W[:, 5] ** 2 - a[7] / t.W[:, 7] ** 2)
    if t.FO.size:
        o = p.obstacles
        fc -= F[:, None, None] * ((p.gamma / t.FO ** 2)[..., None] * (C[:, :, None, :] - o[None, None, :, :2])).sum(2)
    # ghost walls: ∂LS/∂c = c − closest point (the closest point's own motion is along the wall, ⊥)
    e_wall = C[:, :, None, :] - t.closest  # (N, m, k, 2)
    if slip[4]:  # (4) ψ for ζ, and the foot moved along the wall even at its ends
        a1, b1, a2, b2 = (p.walls[..., j] for j in range(4))  # (N, k)
        dw = np.stack([a2 - a1, b2 - b1], axis=-1)  # (N, k, 2)
        qw = dw / (dw ** 2).sum(-1, keepdims=True)
        e_wall = e_wall - qw[:, None] * (e_wall * dw[:, None]).sum(-1, keepdims=True)
    fc -= F[:, None, None] * (((p.psi if slip[4] else p.zeta) / t.LS ** 2)[..., None] * e_wall).sum(2)
    kMO = np.where(off[:, :, None, None], p.phi / t.MO ** 2, 0.0)  # (i, j, m, u)
    wMO = F[:, None, None, None] * kMO + np.transpose(F[:, None, None, None] * kMO, (1, 0, 3, 2))
    dc = C[:, None, :, None, :] - C[None, :, None, :, :]
    fc -= (wMO[..., None] * dc).sum((1, 3))
    if slip[3] and N > 1:  # (3) the leader's own φ/MO² weighted by F_j in f_03, f_04, f_05, f_07
        wrong = ((F[:, None, None] - F[0]) * kMO[0])[..., None] * dc[0]  # (j, m, u, 2)
        extra = wrong.sum((0, 2))  # (m, 2)
        for m, c in ((0, 0), (0, 1), (1, 0), (2, 0)):
            fc[0, m, c] -= extra[m, c]
    # the followers' ghost targets move with the leader's platform centre
    fc[0, 0] -= ((1.0 + (t.A if slip[2] else B)[1:])[:, None] * err[1:]).sum(0)  # (2) printed: no σ_i/Q_i
    f[:, 2:] = fc.reshape(N, 6)
    # g_i1 … g_i3: direct angle dependence (F's ρ terms, Q, S)
    g = np.zeros((N, 7))
    g[:, 0:3] = B[:, None] * p.rho * (X[:, T1:T3 + 1] - p.final)
    hq = X[0, T1] - X[:, T1]
    kq = np.where(np.arange(N) == 0, 0.0, p.sigma * F / t.Q ** 2)
    g[:, 0] -= kq * hq
    g[0, 0] += (kq * hq).sum()
    th2, th3 = X[:, T2], X[:, T3]
    g[:, 1] += F * p.xi[2] / t.S[:, 2] ** 2 * th2
    g[:, 2] -= F * (p.xi[0] / t.S[:, 0] ** 2 - p.xi[1] / t.S[:, 1] ** 2) * np.sign(th3)
    # g_i4 … g_i7: ∂L/∂(velocity) / velocity
    g[:, 3:] = 1.0 + F[:, None] * p.beta[None, :] / t.U ** 2
    return Partials(f, g, t, law)


def gradient(X: np.ndarray, p: SwarmParams, pr: Partials | None = None) -> np.ndarray:
    """(N, 9) total ∂L/∂X assembled from the partials by the chain rule through (2) — the exact
    gradient whatever ``p.law`` (a ``printed`` ``pr`` is not used: its terms are not ∂L)."""
    if pr is None or pr.law != "gradient":
        pr = partials(X, p, pr.terms if pr is not None else None, law="gradient")
    N = len(X)
    f, g = pr.f, pr.g
    fc = f[:, 2:].reshape(N, 3, 2)
    D = centre_jacobian(X, p)  # (N, m, k, 2)
    G = np.zeros((N, NX))
    G[:, 0:2] = f[:, 0:2] + fc.sum(1)
    G[:, T1:T3 + 1] = g[:, 0:3] + np.einsum("nmc,nmkc->nk", fc, D)
    G[:, V_:] = g[:, 3:] * X[:, V_:]
    return G


def controls(X: np.ndarray, p: SwarmParams, pr: Partials | None = None) -> np.ndarray:
    """(N, 4) accelerations u_i1 … u_i4 of (15), written as printed in terms of f and g."""
    pr = pr or partials(X, p)
    f, g = pr.f.T, pr.g.T
    th = angles(X)
    s1, sQ, sT = np.sin(th).T
    c1, cQ, cT = np.cos(th).T
    l1, l2, l3 = p.l1, p.l2, p.l3
    dl = p.delta
    v, w1, w2, w3 = X[:, V_], X[:, W1], X[:, W2], X[:, W3]
    u = np.empty((len(X), 4))
    u[:, 0] = -(dl[0] * v + (f[0] + f[2] + f[4] + f[6]) * c1 + (f[1] + f[3] + f[5] + f[7]) * s1) / g[3]
    link2 = -(f[0] + 0.5 * f[6]) * l3 * sT + (f[1] + 0.5 * f[7]) * l3 * cT
    link1 = -(f[0] + 0.5 * f[4] + f[6]) * l2 * sQ + (f[1] + 0.5 * f[5] + f[7]) * l2 * cQ
    plat = -(f[0] + 0.5 * f[2] + f[4] + f[6]) * l1 * s1 + (f[1] + 0.5 * f[3] + f[5] + f[7]) * l1 * c1
    u[:, 1] = -(dl[1] * w1 + plat + link1 + link2 + g[0]) / g[4]
    u[:, 2] = -(dl[2] * w2 + link1 + link2 + g[1]) / g[5]
    u[:, 3] = -(dl[3] * w3 + link2 + g[2]) / g[6]
    return u


# --- the model (1) and its integration -----------------------------------------------------------------
def rhs(X: np.ndarray, U: np.ndarray, p: SwarmParams) -> np.ndarray:
    """Ẋ of (1) under accelerations U."""
    th = angles(X)
    v, w1, w2, w3 = X[:, V_], X[:, W1], X[:, W2], X[:, W3]
    wQ, wT = w1 + w2, w1 + w2 + w3
    dX = np.empty_like(X)
    dX[:, X_] = v * np.cos(th[:, 0]) - p.l1 * w1 * np.sin(th[:, 0]) - p.l2 * wQ * np.sin(th[:, 1]) \
        - p.l3 * wT * np.sin(th[:, 2])
    dX[:, Y_] = v * np.sin(th[:, 0]) + p.l1 * w1 * np.cos(th[:, 0]) + p.l2 * wQ * np.cos(th[:, 1]) \
        + p.l3 * wT * np.cos(th[:, 2])
    dX[:, T1], dX[:, T2], dX[:, T3] = w1, w2, w3
    dX[:, V_:] = U
    return dX


def closed_loop(X: np.ndarray, p: SwarmParams) -> np.ndarray:
    return rhs(X, controls(X, p), p)


def rk4(X: np.ndarray, p: SwarmParams, dt: float) -> np.ndarray:
    """One RK4 step of the closed loop (the compiled kernel under ``law: gradient``)."""
    from mechalab.services.manipulator.kernel import kernel_for
    from mechalab.services.manipulator.kernel import rk4 as rk4_compiled

    pk = kernel_for(p)
    if pk is not None:
        return rk4_compiled(np.ascontiguousarray(X, float), pk, float(dt))
    return rk4_numpy(X, p, dt)


def closed_loop_rates(t: float, X: np.ndarray, u: None, p: SwarmParams) -> np.ndarray:
    """The closed loop as a plant of the one convention, ``f(t, x, u, p)``: autonomous (the law is
    inside, so no input)."""
    return closed_loop(X, p)


def rk4_numpy(X: np.ndarray, p: SwarmParams, dt: float) -> np.ndarray:
    """One RK4 step of the closed loop, in NumPy (any law; the reference of the compiled one)."""
    return integrate.rk4(closed_loop_rates, 0.0, X, None, p, dt)


def ghost_walls(centre: np.ndarray, heading: float, front: float, side: float, back: float) -> np.ndarray:
    """Three walls (a1, b1, a2, b2) around a target: across the front, along the left and right,
    open at the back, in the frame of the final platform heading (the seed gives none)."""
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    c = np.asarray(centre, float)
    fl, fr = c + front * u + side * n, c + front * u - side * n
    bl, br = c - back * u + side * n, c - back * u - side * n
    return np.array([[*fr, *fl], [*fl, *bl], [*fr, *br]])


MARGINS = ("W", "FO", "LS", "U", "S", "MO", "R", "Q")  # the keys of domain_margins, in order


def margins_min(t: Terms) -> np.ndarray:
    """The smallest avoidance value of each kind (see :func:`domain_margins`)."""
    return np.array(list(domain_margins(t).values()))


def margins_at(X: np.ndarray, p: SwarmParams) -> np.ndarray:
    """:func:`margins_min` at a state (the compiled kernel under ``law: gradient``: the margins do
    not depend on the law)."""
    from mechalab.services.manipulator.kernel import margins, packed

    return margins(np.ascontiguousarray(X, float), packed(p))


class LeftDomainError(BarrierCrossedError):
    """No step, however small, keeps the state in D(L): the law drives the swarm across a barrier
    (a collision, a bound). ``function`` names the avoidance function that would be crossed."""

    @staticmethod
    def describe(t: float, function: str, value: float) -> str:
        return f"the state leaves D(L) at t = {t:.3f} s (+ the current step): {function} → {value:.3g}"


class Integrator(StepControlled):
    """RK4 on the closed loop with step control near the barriers (:class:`mechalab.protocol.integrate.StepControlled`).

    The avoidance functions are barriers of D(L): in continuous time L̇ ≤ 0 keeps the state inside,
    but the seed's barriers are weighted by F_i (e.g. a follower near its ghost target has F_i ≪ 1,
    so its velocity bound |ω3| < 1 is felt only very near the bound) and a fixed step steps
    across them. The margins are :data:`MARGINS`; the step is :func:`rk4` (the compiled kernel
    under ``law: gradient``)."""

    def __init__(self, p: SwarmParams, dt: float) -> None:
        super().__init__(step=lambda X, h: rk4(X, p, h), margins=lambda X: margins_at(X, p), names=MARGINS,
                         dt=dt, error=LeftDomainError)
        self.p = p
