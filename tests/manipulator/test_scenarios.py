"""The seed's two scenarios under RK4: L̇ ≤ 0 at every sample and L never increasing between
samples, every avoidance function positive throughout (no collision, no boundary, singularity,
heading or velocity-bound violation), the end effectors' final errors and orientations, the
formation distortion; ``lab sim`` and ``lab report`` panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mechalab.services.console.cli import app
from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm
from mechalab.services.manipulator.stall import rest_forces, turning_terms
from mechalab.services.manipulator.swarm import contributions, terms, top_contributions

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
    # at rest inside the targets: not a stall — but L = 1.64, not 0 (README "Scenario 1's end")
    assert m["stall"] is None and abs(run.X[-1][:, 5:]).max() < 1e-3
    assert 1.0 < m["L_end"] < 2.5
    X = run.X[-1]
    top = top_contributions(terms(X, run.params), run.params, 5)
    walls = sum(v for k, v in contributions(terms(X, run.params), run.params).items() if "ζ/LS" in k)
    assert top[0][0].startswith("F·ζ/LS") and walls > 0.5 * m["L_end"], top
    inputs, lateral = rest_forces(X, run.params)
    # what holds it: nothing along the inputs, a force across the platforms no input can answer
    assert np.abs(inputs).max() < 1e-2 and np.abs(lateral).min() > 0.5, (inputs, lateral)


def test_scenario_2_x_formation_stays_safe_and_stalls() -> None:
    """Scenario 2 with Tables 3–4 as printed: L̇ ≤ 0 and D(L) invariant hold; the swarm does not
    reach its targets — the X is held in front of the obstacle, reported as a stall with the
    figures of the README (L = 1134, the leader 25 m short)."""
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_x_5.yaml")
    run = run_swarm(sc, 110.0)
    m = _safety(run)
    margins = {k: round(v, 3) for k, v in m["min_margins"].items()}
    print(f"scenario 2 (110 s): L {m['L_start']:.1f} → {m['L_end']:.1f}; final errors "
          f"{np.round(m['final_error_m'], 2)} m; min margins {margins}; stall {m['stall']}")
    st = m["stall"]
    assert st is not None and 0 in st["outside"]
    assert st["L"] == pytest.approx(1134, rel=0.01) and m["final_error_m"][0] == pytest.approx(25.3, abs=0.3)
    assert {k for k, _ in st["held_by"][:4]} >= {"F·ξ/S A0", "V A0", "F·φ/MO A0"}


def test_scenario_2_turns_left_by_the_leaders_distance_bounds_not_its_initial_rate() -> None:
    """README "the cause of the lift": ω1 = 0.3 rad/s is reversed within 0.1 s; what turns the
    leader over the next seconds is F_0·ψ/R_0j — its maximum-distance bounds to the rear
    followers, weighted by its large target error — against the heading coupling σ/Q."""
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_x_5.yaml")
    run = run_swarm(sc, 2.0)
    k01 = int(np.searchsorted(run.t, 0.1))
    assert run.X[k01, 0, 6] < 0.0  # the initial rate is gone, reversed
    X = run.X[int(np.searchsorted(run.t, 1.0))]
    assert X[0, 2] > 0.05  # the leader turns left (θ1 grows)
    fam = turning_terms(X, run.params, 0)
    assert min(fam, key=fam.get) == "F·ψ/R A0", fam  # the largest push towards +ω1
    assert fam["F·ψ/R A0"] < -20.0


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
