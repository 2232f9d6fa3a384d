"""The seed 001 Figure 2/3 panels from a swarm trajectory (``lab sim --report``, ``lab report``):

* ``a_paths.png`` — integrated end-effector paths with obstacles, targets and ghost walls;
* ``b_formation.png`` — formation snapshots: every body's protective circle at several instants;
* ``c_leader_orientations.png`` — θ01 (platform), θ02 (link 1), θ03 (link 2) of A_0;
* ``d_end_effector_orientations.png`` — θ_iT of every robot;
* ``e_controls_platform.png`` — u01 (translational) and u02 (rotational) of A_0;
* ``f_controls_links.png`` — u03 and u04 of A_0;
* ``lyapunov.png`` and ``distortion.png`` — L(t) and the formation distortion.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mechalab.services.manipulator.swarm import SwarmParams, centres

__all__ = ["write_figures"]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(t: np.ndarray, X: np.ndarray, U: np.ndarray, L: np.ndarray, distortion: np.ndarray,
                  p: SwarmParams, out: Path, title: str) -> list[Path]:
    """``t`` (K,), ``X`` (K, N, 9), ``U`` (K, N, 4), ``L`` (K,), ``distortion`` (K,)."""
    out.mkdir(parents=True, exist_ok=True)
    n = X.shape[1]
    colors = [plt.get_cmap("tab10")(i % 10) for i in range(n)]
    files = []

    def scene(ax: plt.Axes) -> None:
        e1, e2 = p.eta
        ax.add_patch(plt.Rectangle((0, 0), e1, e2, fill=False, ec="0.6"))
        for o in p.obstacles:
            ax.add_patch(plt.Circle(o[:2], o[2], color="tab:red", alpha=0.5))
        for w in p.walls.reshape(-1, 4):
            ax.plot([w[0], w[2]], [w[1], w[3]], color="0.35", lw=1)
        ax.set_aspect("equal")
        ax.set_xlabel("z1 [m]")
        ax.set_ylabel("z2 [m]")

    fig, ax = plt.subplots(figsize=(9, 7))
    scene(ax)
    for i in range(n):
        ax.plot(X[:, i, 0], X[:, i, 1], color=colors[i], lw=1.4, label=f"A{i}" + (" (leader)" if i == 0 else ""))
        ax.plot(*X[0, i, :2], "o", color=colors[i])
        ax.plot(*X[-1, i, :2], "s", color=colors[i])
    ax.set_title(f"{title}: (a) integrated trajectories (o start, □ end)")
    ax.legend(fontsize=8)
    files.append(_save(fig, out / "a_paths.png"))

    fig, ax = plt.subplots(figsize=(9, 7))
    scene(ax)
    snaps = np.unique(np.linspace(0, len(t) - 1, 9).astype(int))
    r = p.radii
    for k in snaps:
        C = centres(X[k], p)
        for i in range(n):
            for m in range(3):
                ax.add_patch(plt.Circle(C[i, m], r[m], fill=False, color=colors[i], lw=0.7))
        ax.plot(X[k, :, 0], X[k, :, 1], "k.", ms=3)
        ax.annotate(f"{t[k]:.0f} s", X[k, 0, :2], fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_title(f"{title}: (b) formation snapshots (protective circles)")
    files.append(_save(fig, out / "b_formation.png"))

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, name in enumerate(("θ01 platform", "θ02 link 1", "θ03 link 2")):
        ax.plot(t, X[:, 0, 2 + k], label=name)
        ax.axhline(p.final[0, k], color=f"C{k}", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[rad]")
    ax.set_title("(c) orientations of the bodies of A0 (dotted: final orientations)")
    ax.legend()
    files.append(_save(fig, out / "c_leader_orientations.png"))

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i in range(n):
        ax.plot(t, X[:, i, 2:5].sum(1), color=colors[i], label=f"A{i}")
    ax.axhline(p.final[0].sum(), color="0.4", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θ_iT [rad]")
    ax.set_title("(d) orientations of the end effectors")
    ax.legend(fontsize=8)
    files.append(_save(fig, out / "d_end_effector_orientations.png"))

    for name, cols, label in (("e_controls_platform.png", (0, 1), "(e) u01 (translational), u02 (rotational) of A0"),
                              ("f_controls_links.png", (2, 3), "(f) u03 (link 1), u04 (link 2) of A0")):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for c, ls in zip(cols, ("-", "--"), strict=True):
            ax.plot(t, U[:, 0, c], ls, label=f"u0{c + 1}")
        ax.set_xlabel("t [s]")
        ax.set_title(label)
        ax.legend()
        files.append(_save(fig, out / name))

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogy(t, np.maximum(L, 1e-12))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("L")
    ax.set_title("Lyapunov function (14) along the trajectory")
    files.append(_save(fig, out / "lyapunov.png"))

    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, distortion)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[m]")
    ax.set_title("formation distortion: max over followers of |d_i − ghost target_i|")
    files.append(_save(fig, out / "distortion.png"))
    return files
