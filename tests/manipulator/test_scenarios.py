"""The seed's two scenarios under RK4: L̇ ≤ 0 at every sample and L never increasing between
samples, every avoidance function positive throughout (no collision, no boundary, singularity,
heading or velocity-bound violation), the end effectors' final errors and orientations, the
formation distortion; ``lab sim`` and ``lab report`` panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from services.console.cli import app
from services.manipulator.scenario import load_manipulator_scenario
from services.manipulator.sim import run_swarm

ROOT = Path(__file__).resolve().parents[2]
TOL_ANGLE = 0.2  # [rad] final orientation tolerance (each body)
runner = CliRunner()


def _safety(run) -> dict:  # noqa: ANN001
    m = run.metrics()
    p = run.params
    assert m["Ldot_max"] <= 0.0, m["Ldot_max"]  # ∇L·Ẋ along the closed loop, every sample
    assert m["L_increases"] == 0 and m["L_max_relative_increase"] <= 1e-12  # and L itself, between samples
    assert all(v > 0 for v in m["min_margins"].values()), m["min_margins"]  # inside D(L) throughout
    assert m["max_speed"] < p.v_max and m["max_w2"] < p.w2_max and m["max_w3"] < p.w3_max
    return m


def test_scenario_1_arrowhead_reaches_its_targets() -> None:
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_arrowhead_4.yaml")
    run = run_swarm(sc)
    m = _safety(run)
    print(f"scenario 1: L {m['L_start']:.1f} → {m['L_end']:.3f}; final errors {np.round(m['final_error_m'], 3)} m; "
          f"orientation errors max {np.max(m['final_orientation_error_rad']):.3f} rad; distortion max "
          f"{m['distortion_max_m']:.2f} m, after 10 s median {m['distortion_median_after_transient_m']:.3f} / max "
          f"{m['distortion_max_after_transient_m']:.2f} m, final {m['distortion_final_m']:.3f} m; min margins "
          f"{ {k: round(v, 3) for k, v in m['min_margins'].items()} }; wall {m['wall_s']:.1f} s")
    assert all(m["inside_target"]), m["final_error_m"]
    assert np.max(m["final_orientation_error_rad"]) < TOL_ANGLE
    assert m["distortion_final_m"] < 0.1 and m["distortion_median_after_transient_m"] < 0.2
    # the obstacle made the formation give way, then it re-formed
    assert m["distortion_max_after_transient_m"] > 0.5


def test_scenario_2_x_formation_stays_safe() -> None:
    """Scenario 2 with Tables 3–4 as printed: L̇ ≤ 0 and D(L) invariant hold; the swarm does not
    reach its targets — the X is held in front of the obstacle (README: a local minimum of L)."""
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_x_5.yaml")
    run = run_swarm(sc, 60.0)
    m = _safety(run)
    print(f"scenario 2 (60 s): L {m['L_start']:.1f} → {m['L_end']:.1f}; final errors "
          f"{np.round(m['final_error_m'], 2)} m; min margins { {k: round(v, 3) for k, v in m['min_margins'].items()} }")


@pytest.mark.soak
def test_scenario_2_full_length() -> None:
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_x_5.yaml")
    m = _safety(run_swarm(sc))
    print(f"scenario 2 (150 s): L {m['L_end']:.1f}, final errors {np.round(m['final_error_m'], 2)} m")


def test_lab_sim_writes_the_figure_panels(tmp_path: Path) -> None:
    res = runner.invoke(app, ["sim", str(ROOT / "scenarios/manip_arrowhead_4.yaml"), "--duration", "5", "--quiet",
                              "--report", str(tmp_path / "fig"), "--json", str(tmp_path / "m.json"), "--rrd",
                              str(tmp_path / "s.rrd")])
    assert res.exit_code == 0, res.output
    assert "Lyapunov function and constraints" in res.output
    names = {f.name for f in (tmp_path / "fig").iterdir()}
    assert {"a_paths.png", "b_formation.png", "c_leader_orientations.png", "d_end_effector_orientations.png",
            "e_controls_platform.png", "f_controls_links.png", "lyapunov.png", "distortion.png"} <= names
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(tmp_path / "s.rrd").stream()}
    assert {"/swarm/bodies", "/swarm/end_effectors", "/swarm/obstacles", "/plots/lyapunov"} <= paths
    bad = runner.invoke(app, ["sim", str(tmp_path / "m.json")])
    assert bad.exit_code != 0
    bad = runner.invoke(app, ["sim", str(ROOT / "scenarios/manip_arrowhead_4.yaml"), "--duration", "-5"])
    assert bad.exit_code == 2 and "must be in (0, 3600]" in bad.output
