"""``lab report RUN``: PNG figures like the seed's (000: simulation and experiment results).

* ``xy.png`` — paths on the (X, Y) plane: ground truth, references, obstacles, the arena;
* ``states.png`` — X, Y and θ against time, truth and reference;
* ``errors.png`` — position and orientation errors against time;
* ``velocities.png`` — linear and angular velocities (truth) and the commanded ones.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from services.console.analysis import Run

__all__ = ["write_report"]


def _colors(n: int) -> list:
    return [plt.get_cmap("tab10")(k % 10) for k in range(n)]


def write_report(run: Run, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    robots = [s for s in run.robots.values() if s.t.size or s.truth_t.size]
    colors = _colors(len(robots))
    t0 = min([s.t[0] for s in robots if s.t.size] + [s.truth_t[0] for s in robots if s.truth_t.size] or [0.0])
    files = []

    fig, ax = plt.subplots(figsize=(9, 7.5))
    xmin, ymin, xmax, ymax = run.arena
    ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, ec="0.6", lw=1))
    for o in run.obstacles:
        ax.add_patch(plt.Circle(o[:2], o[2], color="tab:red", alpha=0.7))
    for s, c in zip(robots, colors, strict=True):
        if s.truth_t.size:
            ax.plot(s.truth[:, 0], s.truth[:, 1], color=c, lw=1.4, label=f"robot {s.robot}")
            ax.plot(*s.truth[0, :2], "o", color=c, ms=5)
            ax.plot(*s.truth[-1, :2], "s", color=c, ms=5)
        if s.t.size:
            moving = np.array([m in ("trajectory", "formation", "setpoint") for m in s.mode])
            ref = _break_jumps(s.reference[moving][:, :2])
            if len(ref):
                ax.plot(ref[:, 0], ref[:, 1], ":", color=c, lw=1, alpha=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(f"run {run.run}: positions on the (X, Y) plane (dotted: references; o start, □ end)")
    ax.legend(loc="upper right", fontsize=8)
    files.append(_save(fig, out / "xy.png"))

    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for s, c in zip(robots, colors, strict=True):
        for k, name in enumerate(("X [m]", "Y [m]", "θ [rad]")):
            if s.truth_t.size:
                axs[k].plot(s.truth_t - t0, s.truth[:, k], color=c, lw=1.2, label=f"robot {s.robot}")
            if s.t.size:
                axs[k].plot(s.t - t0, s.reference[:, k], ":", color=c, lw=1)
            axs[k].set_ylabel(name)
    axs[-1].set_xlabel("t [s]")
    axs[0].legend(loc="upper right", fontsize=8, ncol=4)
    axs[0].set_title("X, Y and θ against time (dotted: references)")
    files.append(_save(fig, out / "states.png"))

    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for s, c in zip(robots, colors, strict=True):
        if not (s.t.size and s.truth_t.size):
            continue
        e_pos, e_head = s.errors()
        axs[0].plot(s.t - t0, e_pos * 1e3, color=c, lw=1, label=f"robot {s.robot}")
        axs[1].plot(s.t - t0, np.degrees(e_head), color=c, lw=1)
    axs[0].set_ylabel("position error [mm]")
    axs[1].set_ylabel("orientation error [deg]")
    axs[1].set_xlabel("t [s]")
    axs[0].set_yscale("symlog", linthresh=10)
    axs[0].legend(loc="upper right", fontsize=8, ncol=4)
    axs[0].set_title("tracking errors (ground truth against the reference)")
    files.append(_save(fig, out / "errors.png"))

    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for s, c in zip(robots, colors, strict=True):
        if s.truth_t.size:
            axs[0].plot(s.truth_t - t0, s.truth_vel[:, 0], color=c, lw=1, label=f"robot {s.robot}")
            axs[1].plot(s.truth_t - t0, s.truth_vel[:, 1], color=c, lw=1)
        if s.t.size:
            axs[0].plot(s.t - t0, s.u[:, 0], ":", color=c, lw=1)
            axs[1].plot(s.t - t0, s.u[:, 1], ":", color=c, lw=1)
    axs[0].set_ylabel("v [m/s]")
    axs[1].set_ylabel("ω [rad/s]")
    axs[1].set_xlabel("t [s]")
    axs[0].legend(loc="upper right", fontsize=8, ncol=4)
    axs[0].set_title("velocities (dotted: commanded)")
    files.append(_save(fig, out / "velocities.png"))
    return files


def _break_jumps(xy: np.ndarray, jump: float = 0.15) -> np.ndarray:
    """A NaN row where the reference jumps (a new task) so that the plot does not join them."""
    if len(xy) < 2:
        return xy
    cut = np.flatnonzero(np.linalg.norm(np.diff(xy, axis=0), axis=1) > jump) + 1
    return np.insert(xy, cut, np.nan, axis=0)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
