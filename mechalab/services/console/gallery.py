"""``lab gallery``: the seed 000 experiments, reproduced offline, each with its figure set under
``docs/figures/<scenario>/`` and one Markdown table of their metrics (the README's gallery).

The experiments are the slides' — kinematic model with 2, 8 and 16 robots; the dynamic model with
3 robots, simple case and bypassing; Do against VFO on the same task — plus Do's adaptation with a
payload, and the special cases (saddle point with and without the perturbation, e_a = ±π/2, the
local minimum of overlapping fields).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mechalab.protocol.scenario import load_scenario
from mechalab.services.console.fleet_figures import write_fleet_figures
from mechalab.services.console.sim import run_scenario

__all__ = ["EXPERIMENTS", "Experiment", "gallery_table", "run_gallery"]

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"


@dataclass(frozen=True)
class Experiment:
    scenario: str
    what: str  # the seed's experiment it reproduces


EXPERIMENTS = (
    Experiment("kinematic_2", "kinematic model, 2 robots"),
    Experiment("kinematic_8", "kinematic model, 8 robots (paths cross the centre, an obstacle there)"),
    Experiment("kinematic_16", "kinematic model, 16 robots (antipodal slots, an obstacle at the centre)"),
    Experiment("dynamic_3_simple", "dynamic model, 3 robots, simple case"),
    Experiment("dynamic_3_bypass", "dynamic model, 3 robots, bypassing"),
    Experiment("do_3", "Do's algorithm (the Do vs VFO task)"),
    Experiment("vfo_3", "VFO with dynamics (the Do vs VFO task)"),
    Experiment("do_3_payload", "Do's adaptation, 0.8 kg payloads"),
    Experiment("do_3_payload_fixed", "Do without adaptation, 0.8 kg payloads"),
    Experiment("crossing", "saddle point: two robots head-on, with the perturbation"),
    Experiment("saddle_no_perturbation", "saddle point without the perturbation (sigma = 0)"),
    Experiment("special_ea_half_pi", "e_a = ±π/2 inside an APF area"),
    Experiment("special_local_minimum", "local minimum of overlapping fields"),
)


def run_gallery(out: Path, names: list[str] | None = None, progress: Any = None) -> dict[str, dict[str, Any]]:
    """Run the experiments (all, or ``names``), write their figures; metrics per scenario."""
    chosen = [e for e in EXPERIMENTS if names is None or e.scenario in names]
    results = {}
    for e in chosen:
        sc = load_scenario(SCENARIOS / f"{e.scenario}.yaml")
        res = run_scenario(sc)
        assert res.record is not None
        write_fleet_figures(res.record, out / e.scenario, res.metrics["evaluation"])
        results[e.scenario] = res.metrics
        if progress is not None:
            progress(e.scenario)
    return results


def _mm(v: float | None) -> str:
    return "–" if v is None else f"{v * 1e3:.1f}"


GALLERY_COLUMNS = ("scenario", "experiment", "converged (last at)", "RMS 2nd half, worst [mm]",
                   "final error, worst [mm]", "APF active per robot [s]", "least robot distance [m]",
                   "least obstacle clearance [m]", "collisions", "V_l bound radius, worst [mm]")


def gallery_rows(results: dict[str, dict[str, Any]]) -> list[list[str]]:
    """One row per experiment (``GALLERY_COLUMNS``): robots converged (error below 2 cm to the end)
    and when the last did, tracking RMS over the second half and final error (worst robot), APF
    time per robot (least–most), least distances, collisions, the V_l bound's radius (worst robot)."""
    what = {e.scenario: e.what for e in EXPERIMENTS}
    rows = []
    for name, m in results.items():
        ev = m["evaluation"]
        robots = list(m["robots"].values())
        conv = [r["converge_time_s"] for r in robots]
        done = [c for c in conv if c is not None]
        last = f" ({max(done):.1f} s)" if len(done) == len(conv) else ""
        rms = max(r["rms_position_error_m"] for r in robots)
        final = max(r["final_position_error_m"] for r in robots)
        apf = [r["apf_active_s"] for r in ev["robots"].values()]
        rad = [r["lyapunov"]["ultimate_radius_m"] for r in ev["robots"].values()]
        d, c = ev["min_robot_distance_m"], ev["min_obstacle_clearance_m"]
        rows.append([name, what.get(name, ""), f"{len(done)}/{len(conv)}{last}", _mm(rms), _mm(final),
                     f"{min(apf):.1f}–{max(apf):.1f}", "–" if d is None else f"{d:.3f}",
                     "–" if c is None else f"{c:.3f}", str(ev["collisions"]),
                     _mm(max((x for x in rad if x is not None), default=None))])
    return rows


def gallery_table(results: dict[str, dict[str, Any]]) -> str:
    """The rows as Markdown (the README's table; each scenario links its xy figure)."""
    lines = ["| " + " | ".join(GALLERY_COLUMNS) + " |", "|" + " --- |" * len(GALLERY_COLUMNS)]
    for row in gallery_rows(results):
        name = row[0]
        lines.append("| " + " | ".join([f"[`{name}`](docs/figures/{name}/xy.png)", *row[1:]]) + " |")
    return "\n".join(lines)
