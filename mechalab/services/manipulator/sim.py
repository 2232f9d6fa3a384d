"""``lab sim`` for a manipulator-swarm scenario: the whole swarm on one virtual clock with the same
numerical core as the live agents (``swarm.py``), recorded every nominal step: states, controls,
L and its analytic derivative, the smallest value of every avoidance function, the formation
distortion. Figures (``figures.py``) and a Rerun recording from the result."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mechalab.services.manipulator.scenario import ManipulatorScenario
from mechalab.services.manipulator.stall import Stall, StallDetector
from mechalab.services.manipulator.swarm import (
    MARGINS,
    SLIPS,
    Integrator,
    LeftDomainError,
    SwarmParams,
    centres,
    controls,
    domain_margins,
    gradient,
    partials,
    rhs,
    terms,
)

TRANSIENT = 10.0  # [s] formation distortion is also reported after this (the start is not in formation)


@dataclass
class SwarmRun:
    scenario: ManipulatorScenario
    params: SwarmParams
    t: np.ndarray  # (K,)
    X: np.ndarray  # (K, N, 9)
    U: np.ndarray  # (K, N, 4)
    L: np.ndarray  # (K,)
    Ldot: np.ndarray  # (K,) ∇L · Ẋ along the closed loop (analytic: −Σ δ (v² + ω²))
    margins: np.ndarray  # (K, 8) smallest avoidance value of each kind
    distortion: np.ndarray  # (K,) max over followers of |d_i − p_i| (offset from the prescribed formation)
    wall_s: float
    steps: int
    rejected: int
    min_step: float
    stall: Stall | None = None  # an equilibrium short of the targets (``stall.py``), the first one
    left_domain: dict[str, Any] | None = None  # the law drove the state out of D(L): when, which function

    def metrics(self) -> dict[str, Any]:
        p, sc = self.params, self.scenario
        X = self.X[-1]
        P = terms(X, p).P
        err = np.linalg.norm(X[:, :2] - P, axis=1)
        ang = np.abs(X[:, 2:5] - p.final)
        dL = np.diff(self.L)
        after = self.t >= TRANSIENT
        law = p.law if p.law == "gradient" or p.slips == SLIPS else \
            f"printed (slips {', '.join(map(str, p.slips))})"
        return {
            "scenario": sc.name, "law": law, "robots": p.n, "duration_s": float(self.t[-1]), "wall_s": self.wall_s,
            "rk4_steps": self.steps, "rejected_steps": self.rejected, "min_step_s": self.min_step,
            "L_start": float(self.L[0]), "L_end": float(self.L[-1]),
            "L_increases": int((dL > 0).sum()), "L_max_relative_increase":
                float((dL / np.abs(self.L[:-1])).max()) if dL.size else 0.0,
            "Ldot_max": float(self.Ldot.max()),
            "min_margins": {k: float(self.margins[:, j].min()) for j, k in enumerate(MARGINS)},
            "final_error_m": [float(e) for e in err], "target_radius_m": p.target_radius,
            "inside_target": [bool(e <= p.target_radius) for e in err],
            "final_orientation_error_rad": [[float(a) for a in row] for row in ang],
            "max_speed": float(np.abs(self.X[:, :, 5]).max()), "max_w2": float(np.abs(self.X[:, :, 7]).max()),
            "max_w3": float(np.abs(self.X[:, :, 8]).max()),
            "distortion_max_m": float(self.distortion.max()),
            "distortion_max_after_transient_m": float(self.distortion[after].max()) if after.any() else math.nan,
            "distortion_median_after_transient_m":
                float(np.median(self.distortion[after])) if after.any() else math.nan,
            "distortion_final_m": float(self.distortion[-1]),
            "stall": None if self.stall is None else self.stall.as_dict(),
            "left_domain": self.left_domain,
        }


def sample(X: np.ndarray, p: SwarmParams) -> tuple[np.ndarray, float, float, np.ndarray, float]:
    """Controls, L, L̇, the margins and the distortion at one state."""
    pr = partials(X, p)
    U = controls(X, p, pr)
    G = gradient(X, p, pr)
    ldot = float((G * rhs(X, U, p)).sum())
    m = np.array(list(domain_margins(pr.terms).values()))
    dist = float(np.linalg.norm(X[1:, :2] - pr.terms.P[1:], axis=1).max()) if len(X) > 1 else 0.0
    return U, float(pr.terms.lyapunov()), ldot, m, dist  # L (14) from the terms already evaluated


def run_swarm(sc: ManipulatorScenario, duration: float | None = None,
              progress: Callable[[float], None] | None = None, every: int = 10) -> SwarmRun:
    """Integrate the scenario; sample every ``every`` nominal steps (0.1 s at dt = 0.01)."""
    p = sc.params_()
    X = sc.initial_state()
    dt = sc.dt
    n = round((duration or sc.duration) / dt)
    integ = Integrator(p, dt)
    stalls = StallDetector(p)
    first: list[Stall] = []
    ts, Xs, Us, Ls, Lds, Ms, Ds = [], [], [], [], [], [], []

    def rec(k: int, X: np.ndarray) -> None:
        U, L, ld, m, dist = sample(X, p)
        ts.append(k * dt)
        Xs.append(X.copy())
        Us.append(U)
        Ls.append(L)
        Lds.append(ld)
        Ms.append(m)
        Ds.append(dist)
        st = stalls.update(k * dt, X, terms(X, p))
        if st is not None and not first:
            first.append(st)

    t0 = time.perf_counter()
    rec(0, X)
    left: dict[str, Any] | None = None
    for k in range(1, n + 1):
        try:
            X = integ.advance(X)
        except LeftDomainError as exc:  # an outcome of the law, not an error of the run: stop and report it
            left = {"t_s": (k - 1) * dt + exc.t, "function": exc.function, "value": exc.value}
            if (k - 1) % every:
                rec(k - 1, X)  # the last state inside D(L)
            break
        if k % every == 0 or k == n:
            rec(k, X)
            if progress is not None:
                progress(k * dt)
    return SwarmRun(sc, p, np.array(ts), np.array(Xs), np.array(Us), np.array(Ls), np.array(Lds), np.array(Ms),
                    np.array(Ds), time.perf_counter() - t0, integ.steps, integ.rejected, integ.min_h,
                    first[0] if first else None, left)


def write_json(run: SwarmRun, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(run.metrics(), indent=2))


def write_rrd(run: SwarmRun, path: Path) -> None:
    """The run as a Rerun recording: bodies, paths, targets, walls, obstacles; L, controls, margins."""
    import rerun as rr
    import rerun.blueprint as rrb

    from mechalab.protocol.rerun_log import TIMELINE

    p = run.params
    rec = rr.RecordingStream("mechalab", recording_id=f"sim-{run.scenario.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    bp = rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(origin="swarm", name="swarm (workspace, m)"),
        rrb.Vertical(rrb.TimeSeriesView(origin="plots/lyapunov", name="L"),
                     rrb.TimeSeriesView(origin="plots/distortion", name="formation distortion [m]"),
                     rrb.TimeSeriesView(origin="plots/controls", name="controls of A0"))))
    rec.save(path, default_blueprint=bp)
    e1, e2 = p.eta
    rec.log("swarm/workspace", rr.LineStrips2D([[[0, 0], [e1, 0], [e1, e2], [0, e2], [0, 0]]]), static=True)
    if len(p.obstacles):
        rec.log("swarm/obstacles", rr.Points2D(p.obstacles[:, :2], radii=p.obstacles[:, 2], colors=[[200, 60, 60]]),
                static=True)
    rec.log("swarm/ghost_walls", rr.LineStrips2D([[[w[0], w[1]], [w[2], w[3]]] for w in p.walls.reshape(-1, 4)],
                                                 colors=[[120, 120, 120]]), static=True)
    radii = np.tile(p.radii, p.n)
    for k, t in enumerate(run.t):
        rec.set_time(TIMELINE, duration=float(t))
        X = run.X[k]
        C = centres(X, p)
        rec.log("swarm/bodies", rr.Points2D(C.reshape(-1, 2), radii=radii, colors=[[90, 160, 230]]))
        rec.log("swarm/end_effectors", rr.Points2D(X[:, :2], radii=0.15, colors=[[250, 200, 60]],
                                                   labels=[f"A{i}" for i in range(p.n)]))
        rec.log("swarm/targets", rr.Points2D(terms(X, p).P, radii=p.target_radius, colors=[[60, 200, 90]]))
        rec.log("plots/lyapunov", rr.Scalars(run.L[k]))
        rec.log("plots/distortion", rr.Scalars(run.distortion[k]))
        rec.log("plots/controls", rr.Scalars(run.U[k, 0]))
    rec.log("swarm/paths", rr.LineStrips2D([run.X[:, i, :2] for i in range(p.n)]), static=True)
    rec.flush()
