"""Manipulator swarm: time of one evaluation of the controllers (15) — every avoidance function,
the f and g terms, the accelerations — and of one RK4 step, against the swarm size, in NumPy and
in the compiled kernel (``kernel.py``, what ``lab sim`` and the live agents run). The scheme is
pairwise (inter-robot bodies MO, distances R: 9·n(n−1) + n(n−1) terms), so the cost grows as n².

Baseline, measured in the same run: the same f/g terms computed the straightforward way, one
term at a time in Python loops over robots, bodies, pairs, obstacles and walls (checked equal to
the vectorised ones). The last line is JSON.

    python bench/manipulator_step.py [--sizes 2 4 8 16 32 64] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from mechalab.services.manipulator import kernel
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.swarm import SwarmParams, centres, controls, ghost_walls, partials, rk4, rk4_numpy

ROOT = Path(__file__).resolve().parents[1]


def swarm(n: int) -> tuple[np.ndarray, SwarmParams]:
    """An n-robot column-of-rows swarm with Scenario 1's robots and tuning (leader in front)."""
    base = load_manipulator_scenario(ROOT / "scenarios/manip_arrowhead_4.yaml").params_()
    rows = math.ceil(math.sqrt(n))
    pos = [(20.0 - 4.0 * (k // rows), 10.0 + 3.5 * (k % rows)) for k in range(n)]
    X = np.zeros((n, 9))
    X[:, :2] = pos
    X[:, 3], X[:, 4], X[:, 5], X[:, 6:] = math.pi / 3, -2 * math.pi / 3, 1.0, 0.1
    lead = np.array(pos[0])
    C0 = centres(X[:1], base)[0, 0]
    k = C0[None, :] - np.array(pos)
    k[0] = 0.0
    M = np.full((n, n), 60.0)
    final = np.tile(base.final[0], (n, 1))
    targets = lead + np.array([20.0, 0.0]) - k
    walls = np.stack([ghost_walls(t, 0.0, 1.0, 1.5, 0.5) for t in targets])
    p = SwarmParams(l1=base.l1, b1=base.b1, l2=base.l2, l3=base.l3, eps=base.eps, target0=targets[0], k=k,
                    final=final, rho=np.ones((n, 3)), M=M, eps_heading=np.full(n, 0.2), obstacles=base.obstacles,
                    walls=walls, eta=(200.0, 200.0), v_max=base.v_max, phi_max=base.phi_max, w2_max=base.w2_max,
                    w3_max=base.w3_max)
    return X, p


def per_term(X: np.ndarray, p: SwarmParams) -> tuple[np.ndarray, np.ndarray]:
    """f (n, 8) and g (n, 7), one term at a time."""
    n = len(X)
    r = p.radii
    C = centres(X, p).tolist()
    e1, e2 = p.eta
    x = X.tolist()
    cx01, cy01 = C[0][0]
    P = [(p.target0[0], p.target0[1])] + [(cx01 - p.k[i][0], cy01 - p.k[i][1]) for i in range(1, n)]
    ub = p.u_bounds.tolist()
    W, FO, LS, CL, U, S, MO, R, Q, F, A = [], [], [], [], [], [], [], [], [], [], []
    for i in range(n):
        c1, c3 = C[i][0], C[i][2]
        W.append([c1[0] - r[0], c1[1] - r[0], e1 - r[0] - c1[0], e2 - r[0] - c1[1],
                  c3[0] - r[2], c3[1] - r[2], e1 - r[2] - c3[0], e2 - r[2] - c3[1]])
        FO.append([[0.5 * ((C[i][m][0] - o[0]) ** 2 + (C[i][m][1] - o[1]) ** 2 - (r[m] + o[2]) ** 2)
                    for o in p.obstacles] for m in range(3)])
        ls, cl = [], []
        for m in range(3):
            row, crow = [], []
            for a1, b1, a2, b2 in p.walls[i]:
                d2 = (a2 - a1) ** 2 + (b2 - b1) ** 2
                lam = ((C[i][m][0] - a1) * (a2 - a1) + (C[i][m][1] - b1) * (b2 - b1)) / d2
                lam = min(max(lam, 0.0), 1.0)
                cx, cy = a1 + lam * (a2 - a1), b1 + lam * (b2 - b1)
                row.append(0.5 * ((C[i][m][0] - cx) ** 2 + (C[i][m][1] - cy) ** 2 - r[m] ** 2))
                crow.append((cx, cy))
            ls.append(row)
            cl.append(crow)
        LS.append(ls)
        CL.append(cl)
        U.append([0.5 * (ub[k] - x[i][5 + k] ** 2) for k in range(4)])
        S.append([abs(x[i][4]), math.pi - abs(x[i][4]), 0.5 * (math.pi / 2 - x[i][3]) * (math.pi / 2 + x[i][3])])
        Q.append(1.0 if i == 0 else 0.5 * (p.eps_heading[i] ** 2 - (x[0][2] - x[i][2]) ** 2))
        F.append(0.5 * ((x[i][0] - P[i][0]) ** 2 + (x[i][1] - P[i][1]) ** 2
                        + sum(p.rho[i][k] * (x[i][2 + k] - p.final[i][k]) ** 2 for k in range(3))))
    for i in range(n):
        MO.append([[[0.5 * ((C[i][m][0] - C[j][u][0]) ** 2 + (C[i][m][1] - C[j][u][1]) ** 2 - (r[m] + r[u]) ** 2)
                     for u in range(3)] for m in range(3)] if j != i else None for j in range(n)])
        R.append([0.5 * (p.M[i][j] ** 2 - (x[i][0] - x[j][0]) ** 2 - (x[i][1] - x[j][1]) ** 2) if j != i else None
                  for j in range(n)])
    for i in range(n):
        a = sum(p.alpha[s] / W[i][s] for s in range(8)) + sum(p.beta[k] / U[i][k] for k in range(4)) \
            + sum(p.xi[k] / S[i][k] for k in range(3))
        for m in range(3):
            a += sum(p.gamma / v for v in FO[i][m]) + sum(p.zeta / v for v in LS[i][m])
        for j in range(n):
            if j != i:
                a += p.psi / R[i][j] + sum(p.phi / MO[i][j][m][u] for m in range(3) for u in range(3))
        A.append(a)
    B = [A[i] + (p.sigma / Q[i] if i else 0.0) for i in range(n)]
    f = np.zeros((n, 8))
    g = np.zeros((n, 7))
    for i in range(n):
        for c in range(2):
            v = (1 + B[i]) * (x[i][c] - P[i][c])
            for j in range(n):
                if j != i:
                    v += (F[i] * p.psi / R[i][j] ** 2 + F[j] * p.psi / R[j][i] ** 2) * (x[i][c] - x[j][c])
            f[i, c] = v
        for m in range(3):
            for c in range(2):
                v = 0.0
                if m != 1:
                    s0 = 0 if m == 0 else 4
                    v -= F[i] * (p.alpha[s0 + c] / W[i][s0 + c] ** 2 - p.alpha[s0 + 2 + c] / W[i][s0 + 2 + c] ** 2)
                for lo, o in enumerate(p.obstacles):
                    v -= F[i] * p.gamma / FO[i][m][lo] ** 2 * (C[i][m][c] - o[c])
                for kw in range(3):
                    v -= F[i] * p.zeta / LS[i][m][kw] ** 2 * (C[i][m][c] - CL[i][m][kw][c])
                for j in range(n):
                    if j != i:
                        for u in range(3):
                            v -= (F[i] * p.phi / MO[i][j][m][u] ** 2 + F[j] * p.phi / MO[j][i][u][m] ** 2) \
                                * (C[i][m][c] - C[j][u][c])
                if i == 0 and m == 0:
                    v -= sum((1 + B[j]) * (x[j][c] - P[j][c]) for j in range(1, n))
                f[i, 2 + 2 * m + c] = v
        for k in range(3):
            g[i, k] = B[i] * p.rho[i][k] * (x[i][2 + k] - p.final[i][k])
        if i:
            g[i, 0] -= p.sigma * F[i] / Q[i] ** 2 * (x[0][2] - x[i][2])
            g[0, 0] += p.sigma * F[i] / Q[i] ** 2 * (x[0][2] - x[i][2])
        g[i, 1] += F[i] * p.xi[2] / S[i][2] ** 2 * x[i][3]
        g[i, 2] -= F[i] * (p.xi[0] / S[i][0] ** 2 - p.xi[1] / S[i][1] ** 2) * math.copysign(1.0, x[i][4])
        for k in range(4):
            g[i, 3 + k] = 1 + F[i] * p.beta[k] / U[i][k] ** 2
    return f, g


def timed(fn, repeats: int) -> float:  # noqa: ANN001
    fn()
    best = []
    for _ in range(repeats):
        n = 0
        t = time.perf_counter()
        while time.perf_counter() - t < 0.2:
            fn()
            n += 1
        best.append((time.perf_counter() - t) / n)
    return statistics.median(best)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32, 64])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    res: dict[str, dict[str, float]] = {}
    print(f"{'n':>4} {'controls (15)':>14} {'compiled':>10} {'RK4 numpy':>10} {'RK4 compiled':>13} "
          f"{'per-term Python':>16} {'ratio':>7}")
    for n in a.sizes:
        X, p = swarm(n)
        pr = partials(X, p)
        f, g = per_term(X, p)
        assert np.allclose(f, pr.f, rtol=1e-9, atol=1e-9) and np.allclose(g, pr.g, rtol=1e-9, atol=1e-9)
        t_ctrl = timed(lambda X=X, p=p: controls(X, p), a.repeats)
        pk = kernel.kernel_for(p)
        t_comp = timed(lambda X=X, pk=pk: kernel.evaluate(X, pk), a.repeats)
        t_rk4n = timed(lambda X=X, p=p: rk4_numpy(X, p, 0.01), a.repeats)
        t_rk4 = timed(lambda X=X, p=p: rk4(X, p, 0.01), a.repeats)
        t_base = timed(lambda X=X, p=p: per_term(X, p), max(1, a.repeats // 2))
        res[str(n)] = {"controls_us": t_ctrl * 1e6, "compiled_controls_us": t_comp * 1e6,
                       "rk4_numpy_us": t_rk4n * 1e6, "rk4_us": t_rk4 * 1e6, "per_term_python_us": t_base * 1e6,
                       "speedup": t_base / t_ctrl, "compiled_rk4_speedup": t_rk4n / t_rk4}
        print(f"{n:4d} {t_ctrl * 1e6:11.0f} µs {t_comp * 1e6:7.0f} µs {t_rk4n * 1e3:7.2f} ms {t_rk4 * 1e3:10.3f} ms "
              f"{t_base * 1e3:13.2f} ms {t_base / t_ctrl:6.1f}x")
    ns = np.array(a.sizes, float)
    slope = float(np.polyfit(np.log(ns[ns >= 8]), np.log([res[str(int(k))]["controls_us"] for k in ns[ns >= 8]]),
                             1)[0]) if (ns >= 8).sum() >= 2 else None  # JSON has no NaN
    if slope is not None:
        print(f"growth of the vectorised evaluation for n ≥ 8: ~n^{slope:.2f} (the pairwise terms: n²)")
    print(json.dumps({"sizes": res, "growth_exponent": slope}))


if __name__ == "__main__":
    main()
