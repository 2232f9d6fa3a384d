"""Compiled back end (numba) of the swarm's closed loop under ``law: gradient``: the avoidance
functions (3)–(13), L (14), the f/g terms and controllers (15), the model (1), one RK4 step and the
smallest value of every avoidance function — the same arithmetic as ``swarm.py``'s vectorised
NumPy, as loops over robots, bodies, obstacles and walls (checked equal in the tests to 1e-12
relative; ``error_model="numpy"``: a division by zero gives inf as NumPy does, which the step
control rejects, instead of raising). Why: one NumPy closed-loop evaluation of a 4-robot swarm is ~300 small array
operations (1.6 ms on a 2-core VM), so a step-controlled RK4 step cost 7 ms and four agents, each
integrating the swarm at 100 steps per second, could not keep real time on two cores.

:func:`pack` builds the kernel's parameter tuple from a frozen :class:`SwarmParams`, once per
params object (``kernel_for``). ``law: printed`` keeps the NumPy path (its slips are a study, not
a run the lab must keep in real time).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.manipulator.swarm import SwarmParams, _weights

Packed = tuple[Any, ...]
_CACHE: dict[int, tuple[SwarmParams, Packed]] = {}


def pack(p: SwarmParams) -> Packed:
    """The kernel's parameters, in the order the kernels unpack them."""
    f = np.ascontiguousarray
    return (float(p.l1), float(p.l2), float(p.l3), f(p.radii, float), f(_weights(p), float), f(p.target0, float),
            f(p.k, float), f(p.final, float), f(p.rho, float), f(p.M, float), f(p.eps_heading, float),
            f(p.obstacles.reshape(-1, 3), float), f(p.walls, float), float(p.eta[0]), float(p.eta[1]),
            f(p.u_bounds, float), f(p.alpha, float), float(p.gamma), float(p.zeta), f(p.xi, float),
            f(p.beta, float), float(p.psi), float(p.phi), float(p.sigma), f(p.delta, float))


def packed(p: SwarmParams) -> Packed:
    """:func:`pack` of ``p``, built once per params object."""
    hit = _CACHE.get(id(p))
    if hit is None or hit[0] is not p:
        if len(_CACHE) > 64:
            _CACHE.clear()
        hit = (p, pack(p))
        _CACHE[id(p)] = hit
    return hit[1]


def kernel_for(p: SwarmParams) -> Packed | None:
    """The packed parameters of ``p`` if the compiled path serves its law (the controls), else None."""
    return packed(p) if p.law == "gradient" else None


@njit(cache=True, error_model="numpy")
def _centres(X, w):  # noqa: ANN001, ANN202
    N = X.shape[0]
    C = np.empty((N, 3, 2))
    for n in range(N):
        t1 = X[n, 2]
        t2 = t1 + X[n, 3]
        t3 = t2 + X[n, 4]
        cs = ((math.cos(t1), math.sin(t1)), (math.cos(t2), math.sin(t2)), (math.cos(t3), math.sin(t3)))
        for m in range(3):
            cx, cy = X[n, 0], X[n, 1]
            for k in range(3):
                cx -= w[m, k] * cs[k][0]
                cy -= w[m, k] * cs[k][1]
            C[n, m, 0] = cx
            C[n, m, 1] = cy
    return C


@njit(cache=True, error_model="numpy")
def _terms(X, pk):  # noqa: ANN001, ANN202
    """Every function of (14) at X: C, P, W, FO, LS, closest, U, S, MO, R, Q, F, A, B, V."""
    r, w, target0, kk, final, rho, M, eps_h, obs, walls = pk[3], pk[4], pk[5], pk[6], pk[7], pk[8], pk[9], \
        pk[10], pk[11], pk[12]
    e1, e2, ub, alpha, gamma, zeta, xi, beta, psi, phi, sigma = pk[13], pk[14], pk[15], pk[16], pk[17], pk[18], \
        pk[19], pk[20], pk[21], pk[22], pk[23]
    N = X.shape[0]
    q = obs.shape[0]
    C = _centres(X, w)
    P = np.empty((N, 2))
    for n in range(N):
        P[n, 0] = C[0, 0, 0] - kk[n, 0]
        P[n, 1] = C[0, 0, 1] - kk[n, 1]
    P[0, 0], P[0, 1] = target0[0], target0[1]
    W = np.empty((N, 8))
    FO = np.empty((N, 3, q))
    LS = np.empty((N, 3, 3))
    closest = np.empty((N, 3, 3, 2))
    U = np.empty((N, 4))
    S = np.empty((N, 3))
    MO = np.ones((N, N, 3, 3))
    R = np.ones((N, N))
    Q = np.ones(N)
    F = np.empty(N)
    V = np.empty(N)
    A = np.zeros(N)
    B = np.empty(N)
    for n in range(N):
        c1x, c1y, c3x, c3y = C[n, 0, 0], C[n, 0, 1], C[n, 2, 0], C[n, 2, 1]
        W[n, 0] = c1x - r[0]
        W[n, 1] = c1y - r[0]
        W[n, 2] = e1 - (r[0] + c1x)
        W[n, 3] = e2 - (r[0] + c1y)
        W[n, 4] = c3x - r[2]
        W[n, 5] = c3y - r[2]
        W[n, 6] = e1 - (r[2] + c3x)
        W[n, 7] = e2 - (r[2] + c3y)
        for m in range(3):
            for o in range(q):
                dx, dy = C[n, m, 0] - obs[o, 0], C[n, m, 1] - obs[o, 1]
                FO[n, m, o] = 0.5 * (dx * dx + dy * dy - (r[m] + obs[o, 2]) ** 2)
        for k in range(3):
            a1, b1, a2, b2 = walls[n, k, 0], walls[n, k, 1], walls[n, k, 2], walls[n, k, 3]
            den = (a2 - a1) ** 2 + (b2 - b1) ** 2
            q1, q2 = (a2 - a1) / den, (b2 - b1) / den
            for m in range(3):
                lam = (C[n, m, 0] - a1) * q1 + (C[n, m, 1] - b1) * q2
                lam = 0.0 if lam < 0.0 else (1.0 if lam > 1.0 else lam)
                px, py = a1 + lam * (a2 - a1), b1 + lam * (b2 - b1)
                closest[n, m, k, 0], closest[n, m, k, 1] = px, py
                LS[n, m, k] = 0.5 * ((C[n, m, 0] - px) ** 2 + (C[n, m, 1] - py) ** 2 - r[m] ** 2)
        for j in range(4):
            U[n, j] = 0.5 * (ub[j] - X[n, 5 + j] ** 2)
        th2, th3 = X[n, 3], X[n, 4]
        S[n, 0] = abs(th3)
        S[n, 1] = math.pi - abs(th3)
        S[n, 2] = 0.5 * (math.pi / 2 - th2) * (math.pi / 2 + th2)
        for j in range(N):
            if j == n:
                continue
            for m in range(3):
                for u in range(3):
                    dx, dy = C[n, m, 0] - C[j, u, 0], C[n, m, 1] - C[j, u, 1]
                    MO[n, j, m, u] = 0.5 * (dx * dx + dy * dy - (r[m] + r[u]) ** 2)
            dx, dy = X[n, 0] - X[j, 0], X[n, 1] - X[j, 1]
            R[n, j] = 0.5 * (M[n, j] ** 2 - (dx * dx + dy * dy))
        if n > 0:
            Q[n] = 0.5 * (eps_h[n] ** 2 - (X[0, 2] - X[n, 2]) ** 2)
        ex, ey = X[n, 0] - P[n, 0], X[n, 1] - P[n, 1]
        ang = 0.0
        for k in range(3):
            ang += rho[n, k] * (X[n, 2 + k] - final[n, k]) ** 2
        F[n] = 0.5 * (ex * ex + ey * ey + ang)
        vel = 0.0
        for j in range(4):
            vel += X[n, 5 + j] ** 2
        V[n] = 0.5 * (ex * ex + ey * ey + vel)
    for n in range(N):
        a = 0.0
        for j in range(8):
            a += alpha[j] / W[n, j]
        for m in range(3):
            for o in range(q):
                a += gamma / FO[n, m, o]
            for k in range(3):
                a += zeta / LS[n, m, k]
        for j in range(4):
            a += beta[j] / U[n, j]
        for j in range(3):
            a += xi[j] / S[n, j]
        for j in range(N):
            if j == n:
                continue
            for m in range(3):
                for u in range(3):
                    a += phi / MO[n, j, m, u]
            a += psi / R[n, j]
        A[n] = a
        B[n] = a + (sigma / Q[n] if n > 0 else 0.0)
    return C, P, W, FO, LS, closest, U, S, MO, R, Q, F, A, B, V


@njit(cache=True, error_model="numpy")
def _controls(X, pk, T):  # noqa: ANN001, ANN202
    """(N, 4) accelerations of (15), the f/g terms the derivatives of (14) (``partials``)."""
    l1, l2, l3, final, rho, obs = pk[0], pk[1], pk[2], pk[7], pk[8], pk[11]
    alpha, gamma, zeta, xi, beta, psi, phi, sigma, delta = pk[16], pk[17], pk[18], pk[19], pk[20], pk[21], pk[22], \
        pk[23], pk[24]
    C, P, W, FO, LS, closest, U, S, MO, R, Q, F, B = T[0], T[1], T[2], T[3], T[4], T[5], T[6], T[7], T[8], T[9], \
        T[10], T[11], T[13]
    N = X.shape[0]
    q = obs.shape[0]
    f = np.zeros((N, 8))
    fc = np.zeros((N, 3, 2))
    for i in range(N):
        ex, ey = X[i, 0] - P[i, 0], X[i, 1] - P[i, 1]
        sx, sy = (1.0 + B[i]) * ex, (1.0 + B[i]) * ey
        for j in range(N):
            if j == i:
                continue
            wr = F[i] * psi / R[i, j] ** 2 + F[j] * psi / R[j, i] ** 2
            sx += wr * (X[i, 0] - X[j, 0])
            sy += wr * (X[i, 1] - X[j, 1])
        f[i, 0], f[i, 1] = sx, sy
        fc[i, 0, 0] = -F[i] * (alpha[0] / W[i, 0] ** 2 - alpha[2] / W[i, 2] ** 2)
        fc[i, 0, 1] = -F[i] * (alpha[1] / W[i, 1] ** 2 - alpha[3] / W[i, 3] ** 2)
        fc[i, 2, 0] = -F[i] * (alpha[4] / W[i, 4] ** 2 - alpha[6] / W[i, 6] ** 2)
        fc[i, 2, 1] = -F[i] * (alpha[5] / W[i, 5] ** 2 - alpha[7] / W[i, 7] ** 2)
        for m in range(3):
            gx, gy = 0.0, 0.0
            for o in range(q):
                kf = gamma / FO[i, m, o] ** 2
                gx += kf * (C[i, m, 0] - obs[o, 0])
                gy += kf * (C[i, m, 1] - obs[o, 1])
            for k in range(3):
                kl = zeta / LS[i, m, k] ** 2
                gx += kl * (C[i, m, 0] - closest[i, m, k, 0])
                gy += kl * (C[i, m, 1] - closest[i, m, k, 1])
            fc[i, m, 0] -= F[i] * gx
            fc[i, m, 1] -= F[i] * gy
            hx, hy = 0.0, 0.0
            for j in range(N):
                if j == i:
                    continue
                for u in range(3):
                    wm = F[i] * phi / MO[i, j, m, u] ** 2 + F[j] * phi / MO[j, i, u, m] ** 2
                    hx += wm * (C[i, m, 0] - C[j, u, 0])
                    hy += wm * (C[i, m, 1] - C[j, u, 1])
            fc[i, m, 0] -= hx
            fc[i, m, 1] -= hy
    for i in range(1, N):
        fc[0, 0, 0] -= (1.0 + B[i]) * (X[i, 0] - P[i, 0])
        fc[0, 0, 1] -= (1.0 + B[i]) * (X[i, 1] - P[i, 1])
    for i in range(N):
        for m in range(3):
            f[i, 2 + 2 * m] = fc[i, m, 0]
            f[i, 3 + 2 * m] = fc[i, m, 1]
    g = np.zeros((N, 7))
    sq = 0.0
    for i in range(N):
        for k in range(3):
            g[i, k] = B[i] * rho[i, k] * (X[i, 2 + k] - final[i, k])
        if i > 0:
            kq = sigma * F[i] / Q[i] ** 2 * (X[0, 2] - X[i, 2])
            g[i, 0] -= kq
            sq += kq
        g[i, 1] += F[i] * xi[2] / S[i, 2] ** 2 * X[i, 3]
        th3 = X[i, 4]
        sg = 1.0 if th3 > 0 else (-1.0 if th3 < 0 else 0.0)
        g[i, 2] -= F[i] * (xi[0] / S[i, 0] ** 2 - xi[1] / S[i, 1] ** 2) * sg
        for j in range(4):
            g[i, 3 + j] = 1.0 + F[i] * beta[j] / U[i, j] ** 2
    g[0, 0] += sq
    u = np.empty((N, 4))
    for i in range(N):
        t1 = X[i, 2]
        tq = t1 + X[i, 3]
        tt = tq + X[i, 4]
        s1, sQ, sT = math.sin(t1), math.sin(tq), math.sin(tt)
        c1, cQ, cT = math.cos(t1), math.cos(tq), math.cos(tt)
        fi = f[i]
        gi = g[i]
        v, w1, w2, w3 = X[i, 5], X[i, 6], X[i, 7], X[i, 8]
        u[i, 0] = -(delta[0] * v + (fi[0] + fi[2] + fi[4] + fi[6]) * c1 + (fi[1] + fi[3] + fi[5] + fi[7]) * s1) / gi[3]
        link2 = -(fi[0] + 0.5 * fi[6]) * l3 * sT + (fi[1] + 0.5 * fi[7]) * l3 * cT
        link1 = -(fi[0] + 0.5 * fi[4] + fi[6]) * l2 * sQ + (fi[1] + 0.5 * fi[5] + fi[7]) * l2 * cQ
        plat = -(fi[0] + 0.5 * fi[2] + fi[4] + fi[6]) * l1 * s1 + (fi[1] + 0.5 * fi[3] + fi[5] + fi[7]) * l1 * c1
        u[i, 1] = -(delta[1] * w1 + plat + link1 + link2 + gi[0]) / gi[4]
        u[i, 2] = -(delta[2] * w2 + link1 + link2 + gi[1]) / gi[5]
        u[i, 3] = -(delta[3] * w3 + link2 + gi[2]) / gi[6]
    return u


@njit(cache=True, error_model="numpy")
def _rhs(X, U, l1, l2, l3):  # noqa: ANN001, ANN202
    N = X.shape[0]
    dX = np.empty_like(X)
    for n in range(N):
        t1 = X[n, 2]
        tq = t1 + X[n, 3]
        tt = tq + X[n, 4]
        v, w1, w2, w3 = X[n, 5], X[n, 6], X[n, 7], X[n, 8]
        wq, wt = w1 + w2, w1 + w2 + w3
        dX[n, 0] = v * math.cos(t1) - l1 * w1 * math.sin(t1) - l2 * wq * math.sin(tq) - l3 * wt * math.sin(tt)
        dX[n, 1] = v * math.sin(t1) + l1 * w1 * math.cos(t1) + l2 * wq * math.cos(tq) + l3 * wt * math.cos(tt)
        dX[n, 2], dX[n, 3], dX[n, 4] = w1, w2, w3
        for j in range(4):
            dX[n, 5 + j] = U[n, j]
    return dX


@njit(cache=True, error_model="numpy")
def _closed_loop(X, pk):  # noqa: ANN001, ANN202
    return _rhs(X, _controls(X, pk, _terms(X, pk)), pk[0], pk[1], pk[2])


@njit(cache=True, error_model="numpy")
def rk4(X, pk, h):  # noqa: ANN001, ANN201
    """One RK4 step of the closed loop (1) + (15)."""
    k1 = _closed_loop(X, pk)
    k2 = _closed_loop(X + 0.5 * h * k1, pk)
    k3 = _closed_loop(X + 0.5 * h * k2, pk)
    k4 = _closed_loop(X + h * k3, pk)
    return X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


@njit(cache=True, error_model="numpy")
def _margins(T):  # noqa: ANN001, ANN202
    W, FO, LS, U, S, MO, R, Q = T[2], T[3], T[4], T[6], T[7], T[8], T[9], T[10]
    N = W.shape[0]
    out = np.full(8, np.inf)
    out[0] = W.min()
    if FO.size:
        out[1] = FO.min()
    out[2] = LS.min()
    out[3] = U.min()
    out[4] = S.min()
    for i in range(N):
        for j in range(N):
            if i != j:
                out[5] = min(out[5], MO[i, j].min())
                out[6] = min(out[6], R[i, j])
        if i > 0:
            out[7] = min(out[7], Q[i])
    return out


@njit(cache=True, error_model="numpy")
def margins(X, pk):  # noqa: ANN001, ANN201
    """The smallest value of every avoidance function (``swarm.MARGINS`` order)."""
    return _margins(_terms(X, pk))


@njit(cache=True, error_model="numpy")
def evaluate(X, pk):  # noqa: ANN001, ANN201
    """(controls (N, 4), L, margins (8,)) at one state, from one evaluation of the terms."""
    T = _terms(X, pk)
    L = (T[14] + T[11] * T[13]).sum()
    return _controls(X, pk, T), L, _margins(T)


def controls_and_lyapunov(X: np.ndarray, p: SwarmParams) -> tuple[np.ndarray, float]:
    """(N, 4) accelerations of (15) and L (14) at X from one evaluation of the terms: the compiled
    kernel under ``law: gradient``, the NumPy path otherwise (what every swarm member evaluates
    once per step)."""
    pk = kernel_for(p)
    if pk is not None:
        u, L, _ = evaluate(X, pk)
        return u, float(L)
    from mechalab.services.manipulator.swarm import controls, partials

    pr = partials(X, p)
    return controls(X, p, pr), float(pr.terms.lyapunov())


def warm(p: SwarmParams) -> None:
    """Compile (or load from numba's cache) every kernel a run of ``p`` calls."""
    pk = packed(p)
    X = np.zeros((p.n, 9))
    X[:, 0], X[:, 1], X[:, 3], X[:, 4] = 1.0 + 2.0 * np.arange(p.n), 1.0, 0.5, -0.5  # off every singularity
    rk4(X, pk, 0.01)
    evaluate(X, pk)
    margins(X, pk)
