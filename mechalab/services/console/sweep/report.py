"""A sweep's figures, from its rows (any results file): each figure of a run against each numeric
grid key, spread over the seeds — median, quartiles, worst — a line for each value of the other
keys (each controller); a heat map of the median where the grid has two numeric keys; and the
robustness curve: the fraction of runs that converged without a collision against the fault
level on the pose frames, for each controller (and fault model), with its 95 % Wilson interval.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FIGURES", "robustness", "spread", "write_report"]

# what is drawn against each numeric grid key; "worst" is the max, or the min for a margin
FIGURES: dict[str, tuple[str, str]] = {
    "final_position_error_m": ("final position error, worst robot [m]", "max"),
    "rms_position_error_m": ("RMS position error after settling, worst robot [m]", "max"),
    "converge_time_s": ("time to converge, slowest robot [s]", "max"),
    "min_robot_distance_m": ("least distance between robots [m]", "min"),
    "stale_entered": ("STALE entered (all robots)", "max"),
}
FAULT_LEVEL = "pose_loss_nominal"


def _groups(rows: list[dict[str, Any]], x: str, axes: list[str]) -> dict[tuple[Any, ...], list[dict[str, Any]]]:
    """The rows by the values of every other grid key (and the file they came from)."""
    others = [a for a in axes if a != x]
    out: dict[tuple[Any, ...], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[tuple((a, r.get(a)) for a in others)].append(r)
    return dict(out)


def spread(values: Iterable[float], worst: str = "max") -> dict[str, float]:
    """Median, quartiles and the worst of finite ``values`` (NaN where none are)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return {"median": math.nan, "q1": math.nan, "q3": math.nan, "worst": math.nan, "n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3),
            "worst": float(v.max() if worst == "max" else v.min()), "n": int(v.size)}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a fraction k/n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def robustness(rows: list[dict[str, Any]], level: str = FAULT_LEVEL) -> dict[str, list[dict[str, float]]]:
    """For each controller (and fault model, when rows have several), per fault level: the
    fraction of runs converged without collision (a failed run counts as not), with its interval."""
    curves: dict[str, dict[float, list[bool]]] = defaultdict(lambda: defaultdict(list))
    models = {r.get("pose_loss_model") for r in rows if r.get("pose_loss_model") not in (None, "none")}
    for r in rows:
        x = r.get(level)
        if x is None or not math.isfinite(x):
            continue
        name = str(r.get("controller") or r.get("laws") or "?")  # the grid's law, else what the robots ran
        model = r.get("pose_loss_model")
        if len(models) > 1 and model not in (None, "none"):
            name = f"{name}, {model}"
        curves[name][round(float(x), 6)].append(r.get("status") == "ok" and bool(r.get("ok")))
    out: dict[str, list[dict[str, float]]] = {}
    for name, by_x in curves.items():
        pts = []
        for x in sorted(by_x):
            oks = by_x[x]
            lo, hi = wilson(sum(oks), len(oks))
            pts.append({"level": x, "fraction": sum(oks) / len(oks), "lo": lo, "hi": hi, "n": len(oks)})
        out[name] = pts
    return out


def write_report(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Every figure of the rows under ``out`` (PNG) and their numbers (``report.json``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    numbers: dict[str, Any] = {"figures": {}, "robustness": {}}
    axes = sorted({a for r in rows for a in r.get("axes", [])}, key=lambda a: (a != "controller", a))
    numeric = [a for a in axes if all(isinstance(r.get(a), int | float) for r in rows if r.get(a) is not None)
               and len({r.get(a) for r in rows} - {None}) > 1]
    for x in numeric:
        groups = _groups([r for r in rows if r.get(x) is not None], x, axes)  # the rows that have the key
        fig, panels = plt.subplots(len(FIGURES), 1, figsize=(7, 2.4 * len(FIGURES)), sharex=True, squeeze=False)
        numbers["figures"][x] = {}
        for ax, (metric, (label, worst)) in zip(panels[:, 0], FIGURES.items(), strict=True):
            for g, members in sorted(groups.items(), key=lambda kv: str(kv[0])):
                xs = sorted({r[x] for r in members if r.get(x) is not None})
                stats = [spread((r.get(metric) for r in members if r.get(x) == v and r.get("status") == "ok"),
                                worst) for v in xs]
                name = ", ".join(f"{k}={v}" for k, v in g) or "all"
                numbers["figures"][x].setdefault(metric, {})[name] = [{"x": v, **s} for v, s in
                                                                     zip(xs, stats, strict=True)]
                med = [s["median"] for s in stats]
                line = ax.plot(xs, med, marker="o", label=name)[0]
                ax.fill_between(xs, [s["q1"] for s in stats], [s["q3"] for s in stats], alpha=0.2,
                                color=line.get_color())
                ax.plot(xs, [s["worst"] for s in stats], ls=":", color=line.get_color())
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
        panels[0, 0].legend(fontsize=7, title="median, quartiles (band), worst (dotted)", title_fontsize=7)
        panels[-1, 0].set_xlabel(x)
        fig.tight_layout()
        f = out / f"vs_{_slug(x)}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    both = [r for r in rows if all(r.get(a) is not None for a in numeric)]
    if len(numeric) == 2 and both:
        files += _heatmaps(both, numeric, axes, out, plt)
    curves = robustness(rows)
    if curves and any(len(p) > 1 for p in curves.values()):
        numbers["robustness"] = curves
        fig, ax = plt.subplots(figsize=(8, 5.2))
        laws = sorted({name.split(", ")[0] for name in curves})
        styles = {"bernoulli": "-", "gilbert-elliott": "--"}
        for name, pts in sorted(curves.items()):
            law, _, model = name.partition(", ")
            xs = [100 * p["level"] for p in pts]
            color = f"C{laws.index(law)}"  # a colour a law, a line style a fault model
            ax.plot(xs, [p["fraction"] for p in pts], marker="o", color=color, ls=styles.get(model, "-"),
                    label=f"{name} (n={pts[0]['n']} a level)")
            ax.fill_between(xs, [p["lo"] for p in pts], [p["hi"] for p in pts], alpha=0.12, color=color)
        ax.set_xlabel("pose frames lost (stationary rate of the fault model) [%]")
        ax.set_ylabel("converged without collision")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="95 % Wilson interval (band)", title_fontsize=7, loc="upper center",
                  bbox_to_anchor=(0.5, -0.14), ncol=2)
        fig.tight_layout()
        f = out / "robustness.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    (out / "report.json").write_text(json.dumps(numbers, indent=1, default=float))
    files.append(out / "report.json")
    return files


def _heatmaps(rows: list[dict[str, Any]], numeric: list[str], axes: list[str], out: Path, plt: Any) -> list[Path]:
    """Two numeric keys: on their grid, the fraction of runs converged without collision and the
    median and worst final error over the seeds (one set of maps for each value of the other keys)."""
    a, b = numeric
    files = []
    for g, members in _groups(rows, "", [x for x in axes if x not in numeric]).items():
        xs = sorted({r[a] for r in members})
        ys = sorted({r[b] for r in members})
        fig, panels = plt.subplots(1, 3, figsize=(13, 3.8), squeeze=False)
        panes = (("ok", "fraction converged without collision"),
                 ("final_position_error_m", f"median {FIGURES['final_position_error_m'][0]}"),
                 ("final_position_error_m", f"worst {FIGURES['final_position_error_m'][0]}"))
        for k, (ax, (metric, title)) in enumerate(zip(panels[0], panes, strict=True)):
            grid = np.full((len(ys), len(xs)), np.nan)
            for i, yv in enumerate(ys):
                for j, xv in enumerate(xs):
                    cell = [r for r in members if r[a] == xv and r[b] == yv]
                    if metric == "ok":
                        grid[i, j] = sum(1 for r in cell if r.get("status") == "ok" and r.get("ok")) / len(cell)
                    else:
                        grid[i, j] = spread((r.get(metric) for r in cell if r.get("status") == "ok"),
                                            "max")["median" if k == 1 else "worst"]
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            ax.set_title(title, fontsize=8)
            for i in range(len(ys)):
                for j in range(len(xs)):
                    if math.isfinite(grid[i, j]):
                        ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize=6, color="w")
            fig.colorbar(im, ax=ax)
        name = "_".join(f"{_slug(key)}-{_slug(str(v))}" for key, v in g) or "all"
        fig.tight_layout()
        f = out / f"map_{_slug(a)}_{_slug(b)}_{name}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in s).strip("_")
