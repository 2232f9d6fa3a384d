"""The seed 000 figure set of a fleet run, drawn from a :class:`FleetRecord` — an offline run
(``lab sim SCENARIO --report DIR``) or a recorded live one (``lab report RUN``), by the same code:

* ``xy.png`` — position on the (X, Y) plane: paths, references dotted, obstacles with their APF
  circles at r and R, start ○ and end □, the closest pair of robots at their closest approach
  with their collision and interaction radii;
* ``x.png``, ``y.png``, ``theta.png`` — the time graphs of X, Y and θ (references dotted);
* ``position_errors.png``, ``orientation_errors.png`` — e_x, e_y and θ_d − θ (nominal reference);
* ``velocities.png`` — v and ω of the bodies (solid) and as commanded (dotted);
* ``velocities_scaled.png`` — the controls before (thin) and after (solid) the limits; dash-dot,
  what the other limiting method (Joint Motion Limited common scale / per-channel saturation)
  would have made of the same controls;
* ``lyapunov.png`` — V_l = V_tl + V_al per robot (log scale), the seed's bound from t₀ dotted,
  APF activity shaded;
* ``apf.png`` — when each robot was in an APF area, and its least distance to a robot and to an
  obstacle against time;
* offline only, where the run has them: ``auxiliary_orientation.png`` (e_a with the ±π/2 band and
  where its perturbation acted) and ``adaptation.png`` (Do's parameter estimates Θ̂ against the
  true values of each body).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mechalab.protocol.scenario import ROBOT_RADIUS
from mechalab.services.robot_agent.lyapunov import HEADING_TIME_CONSTANTS, bound, epsilon_needed
from mechalab.services.robot_agent.params import MTV3
from mechalab.services.robot_agent.record import FleetRecord, decay_rate, evaluate, pair_distances

__all__ = ["FIGURES", "write_fleet_figures"]

FIGURES = ("xy", "x", "y", "theta", "position_errors", "orientation_errors", "velocities", "velocities_scaled",
           "lyapunov", "apf")


def _colors(n: int) -> list:
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    return [cmap(k % cmap.N) for k in range(n)]


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _legend(ax: plt.Axes, n: int) -> None:
    ax.legend(loc="upper right", fontsize=7, ncol=max(1, min(8, (n + 3) // 4)), framealpha=0.7)


def _title(rec: FleetRecord, what: str) -> str:
    return f"{rec.name} ({rec.source}): {what}"


def _shade(ax: plt.Axes, t: np.ndarray, on: np.ndarray, color: Any, alpha: float = 0.12) -> None:
    """Spans of ``t`` where ``on`` holds."""
    if not on.any():
        return
    edges = np.diff(np.r_[0, on.astype(int), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    for a, b in zip(starts, ends, strict=True):
        ax.axvspan(t[a], t[b], color=color, alpha=alpha, lw=0)


def other_limiting(u_raw: np.ndarray, limits: dict[str, np.ndarray]) -> np.ndarray:
    """What the limiting method *not* in use per robot would make of the controls (T, N, 2)."""
    vmax, wmax = limits["v_max"][None, :], limits["w_max"][None, :]
    joint = limits.get("joint", np.ones_like(limits["v_max"]))[None, :] > 0.5
    uv, uw = u_raw[..., 0], u_raw[..., 1]
    b = MTV3.half_track
    scale = np.maximum.reduce([np.ones_like(uv), np.abs(uv) / vmax, np.abs(uw) / wmax,
                               (np.abs(uv) + b * np.abs(uw)) / MTV3.v_max])
    common = np.stack([uv / scale, uw / scale], axis=-1)
    sat = np.stack([np.clip(uv, -vmax, vmax), np.clip(uw, -wmax, wmax)], axis=-1)
    return np.where(joint[..., None], sat, common)


def _xy(rec: FleetRecord, colors: list, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(9, 7.5))
    xmin, ymin, xmax, ymax = rec.arena
    ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, ec="0.6", lw=1))
    apf = [k for k, c in enumerate(rec.controllers) if c in ("vfo_apf", "vfo_dyn", "do")]
    for o in rec.obstacles:
        ax.add_patch(plt.Circle(o[:2], o[2], color="tab:red", alpha=0.7))
        if apf:
            k = apf[0]
            base = o[2] + ROBOT_RADIUS
            ax.add_patch(plt.Circle(o[:2], base + rec.gains["ro"][k], fill=False, ec="tab:red", ls="--", lw=0.8))
            ax.add_patch(plt.Circle(o[:2], base + rec.gains["Ro"][k], fill=False, ec="tab:red", ls=":", lw=0.8))
    for k, rid in enumerate(rec.ids):
        c = colors[k]
        ax.plot(rec.truth[:, k, 0], rec.truth[:, k, 1], color=c, lw=1.3, label=f"robot {rid}")
        ax.plot(rec.ref[:, k, 0], rec.ref[:, k, 1], ":", color=c, lw=1.0)
        ax.plot(*rec.truth[0, k, :2], "o", color=c, ms=5)
        ax.plot(*rec.truth[-1, k, :2], "s", color=c, ms=5)
        ax.add_patch(plt.Circle(rec.truth[-1, k, :2], ROBOT_RADIUS, fill=False, ec=c, lw=0.6))
    if rec.n > 1:
        q = rec.truth[:, :, :2]
        d = np.linalg.norm(q[:, :, None, :] - q[:, None, :, :], axis=3)
        d[:, np.arange(rec.n), np.arange(rec.n)] = np.inf
        j, a, b = np.unravel_index(np.argmin(d), d.shape)
        for k in (a, b):
            p = q[j, k]
            ax.add_patch(plt.Circle(p, ROBOT_RADIUS, color=colors[k], alpha=0.5))
            if k in apf:  # robot pairs interact at centre distance R: circles of R/2 touch there
                ax.add_patch(plt.Circle(p, rec.gains["r"][k] / 2, fill=False, ec=colors[k], ls="--", lw=0.8))
                ax.add_patch(plt.Circle(p, rec.gains["R"][k] / 2, fill=False, ec=colors[k], ls=":", lw=0.8))
        ax.annotate(f"closest: {d[j, a, b]:.3f} m at {rec.t[j]:.1f} s", q[j, a], fontsize=8, xytext=(6, 6),
                    textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(_title(rec, "position on the (X, Y) plane (dotted: references; o start, □ end; obstacles: APF "
                              "r dashed, R dotted)"), fontsize=9)
    _legend(ax, rec.n)
    return _save(fig, out / "xy.png")


def _series(rec: FleetRecord, colors: list, out: Path, name: str, ylabel: str, truth: np.ndarray,
            ref: np.ndarray | None, what: str) -> Path:
    fig, ax = plt.subplots(figsize=(10, 4))
    for k, rid in enumerate(rec.ids):
        ax.plot(rec.t, truth[:, k], color=colors[k], lw=1.2, label=f"robot {rid}")
        if ref is not None:
            ax.plot(rec.t, ref[:, k], ":", color=colors[k], lw=1.0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(_title(rec, what), fontsize=9)
    _legend(ax, rec.n)
    return _save(fig, out / f"{name}.png")


def _errors(rec: FleetRecord, colors: list, out: Path) -> list[Path]:
    e = rec.ref[:, :, :2] - rec.truth[:, :, :2]
    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, rid in enumerate(rec.ids):
        axs[0].plot(rec.t, e[:, k, 0], color=colors[k], lw=1, label=f"robot {rid}")
        axs[1].plot(rec.t, e[:, k, 1], color=colors[k], lw=1)
    axs[0].set_ylabel("e_x [m]")
    axs[1].set_ylabel("e_y [m]")
    axs[1].set_xlabel("t [s]")
    for ax in axs:
        ax.set_yscale("symlog", linthresh=0.01)
        ax.axhline(0, color="0.5", lw=0.5)
    axs[0].set_title(_title(rec, "position errors q_d − q (nominal reference; symlog below 1 cm)"), fontsize=9)
    _legend(axs[0], rec.n)
    files = [_save(fig, out / "position_errors.png")]
    _, h = rec.errors()
    files.append(_series(rec, colors, out, "orientation_errors", "θ_d − θ [rad]", h, None,
                         "orientation errors (θ_d = direction of the reference's velocity)"))
    return files


def _velocities(rec: FleetRecord, colors: list, out: Path) -> list[Path]:
    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, rid in enumerate(rec.ids):
        axs[0].plot(rec.t, rec.vel[:, k, 0], color=colors[k], lw=1, label=f"robot {rid}")
        axs[1].plot(rec.t, rec.vel[:, k, 1], color=colors[k], lw=1)
        axs[0].plot(rec.t, rec.u[:, k, 0], ":", color=colors[k], lw=1)
        axs[1].plot(rec.t, rec.u[:, k, 1], ":", color=colors[k], lw=1)
    axs[0].set_ylabel("v [m/s]")
    axs[1].set_ylabel("ω [rad/s]")
    axs[1].set_xlabel("t [s]")
    axs[0].set_title(_title(rec, "velocities of the bodies (dotted: commanded)"), fontsize=9)
    _legend(axs[0], rec.n)
    files = [_save(fig, out / "velocities.png")]

    alt = other_limiting(rec.u_raw, rec.limits)
    joint = rec.limits.get("joint", np.ones(rec.n)) > 0.5
    fig, axs = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, rid in enumerate(rec.ids):
        c = colors[k]
        axs[0].plot(rec.t, rec.u_raw[:, k, 0], color=c, lw=0.6, alpha=0.6)
        axs[1].plot(rec.t, rec.u_raw[:, k, 1], color=c, lw=0.6, alpha=0.6)
        axs[0].plot(rec.t, rec.u[:, k, 0], color=c, lw=1.3,
                    label=f"robot {rid} ({'joint' if joint[k] else 'per channel'})")
        axs[1].plot(rec.t, rec.u[:, k, 1], color=c, lw=1.3)
        axs[0].plot(rec.t, alt[:, k, 0], "-.", color=c, lw=0.8, alpha=0.7)
        axs[1].plot(rec.t, alt[:, k, 1], "-.", color=c, lw=0.8, alpha=0.7)
    for ax, key in ((axs[0], "v_max"), (axs[1], "w_max")):
        for lim in np.unique(rec.limits[key]):
            ax.axhline(lim, color="0.4", lw=0.6, ls="--")
            ax.axhline(-lim, color="0.4", lw=0.6, ls="--")
        ax.set_ylim(-1.6 * rec.limits[key].max(), 1.6 * rec.limits[key].max())
    axs[0].set_ylabel("u_v [m/s]")
    axs[1].set_ylabel("u_ω [rad/s]")
    axs[1].set_xlabel("t [s]")
    axs[0].set_title(_title(rec, "velocities – scaled: controls before (thin) and after (solid) the limits (dashed); "
                              "dash-dot: the other method"), fontsize=9)
    _legend(axs[0], rec.n)
    files.append(_save(fig, out / "velocities_scaled.png"))
    return files


def _lyapunov(rec: FleetRecord, colors: list, out: Path) -> Path:
    v_t, v_a = rec.lyapunov()
    v = v_t + v_a
    fig, ax = plt.subplots(figsize=(10, 5))
    floor = 1e-9
    for k, rid in enumerate(rec.ids):
        ax.semilogy(rec.t, np.maximum(v[:, k], floor), color=colors[k], lw=1.2, label=f"robot {rid}")
        _shade(ax, rec.t, rec.apf[:, k], colors[k], 0.08)
        lam = decay_rate(rec, k)
        k0 = int(np.searchsorted(rec.t, HEADING_TIME_CONSTANTS / max(float(rec.gains["ka"][k]), 1e-9)))
        if k0 < rec.t.size - 1 and lam > 0 and np.isfinite(v[k0:, k]).all():
            eps = epsilon_needed(rec.t[k0:], v[k0:, k], lam)
            ax.semilogy(rec.t[k0:], np.maximum(bound(rec.t[k0:] - rec.t[k0], v[k0, k], lam, eps), floor), ":",
                        color=colors[k], lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V_l = ½|e|² + Σ V_a")
    ax.set_title(_title(rec, "Lyapunov function V_l per robot; dotted: the seed's bound from t₀ = 3/k_a "
                              "(λ = k_p/2, least ε); shaded: in an APF area"), fontsize=9)
    _legend(ax, rec.n)
    return _save(fig, out / "lyapunov.png")


def _apf(rec: FleetRecord, colors: list, out: Path) -> Path:
    near, clear = pair_distances(rec)
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [1, 1.3]})
    for k, rid in enumerate(rec.ids):
        on = rec.apf[:, k]
        axs[0].fill_between(rec.t, k + 0.1, k + 0.9, where=on, color=colors[k], step="mid", lw=0)
        axs[1].plot(rec.t, near[:, k], color=colors[k], lw=1, label=f"robot {rid}")
        if np.isfinite(clear[:, k]).any():
            axs[1].plot(rec.t, clear[:, k], "--", color=colors[k], lw=0.8)
    axs[0].set_yticks(np.arange(rec.n) + 0.5, [str(r) for r in rec.ids], fontsize=7)
    axs[0].set_ylabel("robot in an APF area")
    axs[1].axhline(2 * ROBOT_RADIUS, color="tab:red", lw=0.8, ls=":")
    axs[1].set_ylabel("least distance [m]")
    axs[1].set_xlabel("t [s]")
    top = np.nanmax(np.where(np.isfinite(near), near, np.nan)) if np.isfinite(near).any() else 1.0
    axs[1].set_ylim(0, min(max(top, 0.5), 2.0))
    axs[0].set_title(_title(rec, "APF activity; least centre distance to a robot (solid, contact below the red "
                                 "line) and edge clearance to an obstacle (dashed)"), fontsize=9)
    _legend(axs[1], rec.n)
    return _save(fig, out / "apf.png")


def _aux(rec: FleetRecord, colors: list, out: Path) -> Path | None:
    e_a, kick = rec.extra.get("e_a"), rec.extra.get("kick")
    if e_a is None or e_a.size == 0 or not rec.apf.any():
        return None
    fig, ax = plt.subplots(figsize=(10, 4))
    for k, rid in enumerate(rec.ids):
        ax.plot(rec.t, e_a[:, k], color=colors[k], lw=1, label=f"robot {rid}")
        if kick is not None and kick[:, k].any():
            ax.plot(rec.t[kick[:, k]], e_a[kick[:, k], k], "x", color=colors[k], ms=4)
    band = np.deg2rad(8.0)
    for s in (1, -1):
        ax.axhspan(s * np.pi / 2 - band, s * np.pi / 2 + band, color="0.85", lw=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("e_a = θ_a − θ [rad]")
    ax.set_title(_title(rec, "auxiliary orientation error (grey: the ±π/2 band, x: its perturbation acted)"),
                 fontsize=9)
    _legend(ax, rec.n)
    return _save(fig, out / "auxiliary_orientation.png")


def _adaptation(rec: FleetRecord, colors: list, out: Path) -> Path | None:
    th, true = rec.extra.get("theta_hat"), rec.extra.get("theta_true")
    do = [k for k, c in enumerate(rec.controllers) if c == "do"]
    if th is None or th.size == 0 or true is None or not do:
        return None
    names = ("M_b,11 [kg]", "M_b,22 [kg m²]", "m_c d [kg m]", "d_w [N m s]")
    fig, axs = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for j, ax in enumerate(axs.ravel()):
        for k in do:
            ax.plot(rec.t, th[:, k, j], color=colors[k], lw=1, label=f"robot {rec.ids[k]}")
            ax.axhline(true[k, j], color=colors[k], ls="--", lw=0.8)
        ax.set_ylabel(names[j])
    for ax in axs[1]:
        ax.set_xlabel("t [s]")
    axs[0, 0].set_title(_title(rec, "Do's estimates Θ̂ (dashed: the true bodies)"), fontsize=9)
    _legend(axs[0, 0], len(do))
    return _save(fig, out / "adaptation.png")


def write_fleet_figures(rec: FleetRecord, out: Path, metrics: dict[str, Any] | None = None) -> list[Path]:
    """Every figure of the set into ``out`` (created), and ``metrics.json`` (:func:`evaluate` unless
    given); returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    colors = _colors(rec.n)
    files = [_xy(rec, colors, out)]
    for k, (name, label) in enumerate((("x", "X [m]"), ("y", "Y [m]"), ("theta", "θ [rad]"))):
        truth = rec.truth[:, :, k] if k < 2 else np.unwrap(rec.truth[:, :, 2], axis=0)
        ref = rec.ref[:, :, k] if k < 2 else None
        if k == 2:  # the reference heading where it moves, on the unwrapped branch of the body's
            ref = truth + np.angle(np.exp(1j * (rec.ref[:, :, 2] - rec.truth[:, :, 2])))
        files.append(_series(rec, colors, out, name, label, truth, ref, f"time graph of {label.split()[0]}"))
    files += _errors(rec, colors, out)
    files += _velocities(rec, colors, out)
    files.append(_lyapunov(rec, colors, out))
    files.append(_apf(rec, colors, out))
    files += [f for f in (_aux(rec, colors, out), _adaptation(rec, colors, out)) if f is not None]
    m = metrics if metrics is not None else evaluate(rec)
    (out / "metrics.json").write_text(json.dumps(m, indent=1) + "\n")
    files.append(out / "metrics.json")
    return files
