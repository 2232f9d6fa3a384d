"""Offline runs of the shipped scenarios: the seed's cases reproduced, safety over many seeds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mechalab.protocol.errors import ScenarioError
from mechalab.protocol.scenario import ROBOT_RADIUS, load_scenario, parse_scenario
from mechalab.services.console.cli import app
from mechalab.services.robot_agent.sim import FleetSim

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def run(name: str, **update: object) -> dict:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    if update:
        sc = sc.model_copy(update=update)
    return FleetSim(sc).run().metrics


def test_one_robot_tracks_a_circle_to_a_millimetre() -> None:
    m = run("circle_1")
    r = m["robots"]["1"]
    assert r["rms_position_error_m"] < 2e-3 and r["final_heading_error_rad"] < 5e-3
    assert r["converge_time_s"] is not None and r["converge_time_s"] < 10


def test_demo_formation_passes_the_obstacle_and_rejoins() -> None:
    m = run("formation_4_obstacle", duration=65.0)
    assert m["collisions"] == 0
    assert m["min_obstacle_clearance_m"] > 0.0
    assert max(r["final_position_error_m"] for r in m["robots"].values()) < 0.02  # back in formation


def test_the_run_is_deterministic_for_a_seed() -> None:
    sc = load_scenario(SCENARIOS / "kinematic_2.yaml").model_copy(update={"duration": 8.0, "camera": "noisy"})
    a = FleetSim(sc, seed=3).run().metrics
    b = FleetSim(sc, seed=3).run().metrics
    c = FleetSim(sc, seed=4).run().metrics
    strip = lambda m: {k: v for k, v in m.items() if k not in ("wall_time_s", "real_time_factor")}  # noqa: E731
    assert strip(a) == strip(b)
    assert strip(a) != strip(c)


def test_crossing_head_on_never_collides_and_the_robots_pass() -> None:
    """20 perturbed head-on swaps (start offsets ±15 cm, headings ±0.5 rad, noisy camera, a new
    seed each): never a collision, the robots always get past each other, and nearly always
    settle within 2 cm in 25 s (the unperturbed swap settles in 8 s; APF avoidance can dither
    before a symmetric pass: we measure it)."""
    sc = load_scenario(SCENARIOS / "crossing.yaml").model_copy(update={"duration": 25.0})
    rng = np.random.default_rng(2024)
    settled = []
    for k in range(20):
        dy1, dy2 = (0.0, 0.0) if k < 3 else rng.uniform(-0.15, 0.15, 2)
        dth = 0.0 if k < 3 else rng.uniform(-0.5, 0.5)
        robots = [sc.robots[0].model_copy(update={"pose": [-1.4, float(dy1), float(dth)]}),
                  sc.robots[1].model_copy(update={"pose": [1.4, float(dy2), math.pi + float(dth)]})]
        sim = FleetSim(sc.model_copy(update={"robots": robots, "camera": "noisy"}), seed=int(rng.integers(10_000)))
        m = sim.run().metrics
        assert m["collisions"] == 0 and m["min_robot_distance_m"] > 2 * ROBOT_RADIUS, k
        end = sim.trace.truth[-1]
        assert end[0, 0] > 0.5 and end[1, 0] < -0.5, (k, end[:, :2])  # past each other
        settled.append(all(r["final_position_error_m"] < 0.02 for r in m["robots"].values()))
    assert sum(settled) >= 18, sum(settled)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000))
def test_sixteen_robots_never_collide(seed: int) -> None:
    """Random scatter around the slots (each seed), noisy camera, 30 s."""
    sc = load_scenario(SCENARIOS / "kinematic_16.yaml")
    rng = np.random.default_rng(seed)
    robots = []
    for r in sc.robots:
        off = sc.offset(r.id)
        a, d = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 0.25)
        robots.append(r.model_copy(update={"pose": [off[0] + 0.25 + d * np.cos(a), off[1] + d * np.sin(a),
                                                    rng.uniform(-np.pi, np.pi)]}))
    m = FleetSim(sc.model_copy(update={"robots": robots, "camera": "noisy", "duration": 30.0}), seed=seed).run().metrics
    assert m["collisions"] == 0 and m["min_robot_distance_m"] > 2 * ROBOT_RADIUS


@pytest.mark.soak
@pytest.mark.parametrize("seed", range(50))
def test_soak_sixteen_robots_many_seeds(seed: int) -> None:
    test_sixteen_robots_never_collide.hypothesis.inner_test(seed)  # type: ignore[attr-defined]


def test_dynamic_velocities_converge_exponentially_to_the_vfo_controls() -> None:
    """VFO with dynamics on the exact model (no Coulomb friction): |η − u| decays at ~k_ω."""
    sc = load_scenario(SCENARIOS / "dynamic_3_simple.yaml").model_copy(update={"duration": 6.0})
    sim = FleetSim(sc)
    from dataclasses import replace

    from mechalab.services.robot_agent.dynamics import pack

    sim.plant.fw.P[:] = pack(replace(sim.plant.p, coulomb=0.0))
    res = sim.run()
    a = res.trace.arrays()
    err = np.linalg.norm(a["vel"] - a["u"], axis=2).max(axis=1)
    t = a["t"]
    late = err[(t > 4.0)]
    assert late.max() < 0.02 * max(err[(t > 0.2) & (t < 0.5)].max(), 1e-3) + 5e-3


def test_scenario_errors_name_the_key(tmp_path: Path) -> None:
    base = {"name": "x", "duration": 5, "robots": [{"id": 1, "pose": [0, 0, 0]}], "reference": {"kind": "circle"}}
    cases = [
        ({**base, "colour": "red"}, "colour: unknown key"),
        ({**base, "robots": [{"id": 1, "pose": [0, 0]}]}, "robots[0].pose"),
        ({**base, "robots": [{"id": 1, "pose": [0, 0, 0], "controller": "pid"}]}, "robots[0].controller"),
        ({**base, "robots": [{"id": 1, "pose": [0, 0, 0], "gains": {"kp": -1}}]}, "kp=-1.0 outside"),
        ({**base, "robots": [{"id": 1, "pose": [5, 0, 0]}]}, "not inside the arena"),
        ({**base, "robots": [{"id": 1, "pose": [0, 0, 0]}, {"id": 2, "pose": [0.1, 0, 0]}]}, "they overlap"),
        ({**base, "reference": {"kind": "circle", "radius": -1}}, "reference.radius"),
        ({**base, "reference": {"kind": "circle", "speed": 1}}, "no parameter 'speed'"),
        ({**base, "reference": {"kind": "setpoint"}}, "needs a target for robot(s) [1]"),
        ({**base, "reference": {"kind": "circle", "offsets": {7: [0, 0]}}}, "[7] not in robots"),
        ({**base, "faults": {"rules": [{"key": "lab/*/poses", "loss": 2}]}}, "faults.rules[0].loss"),
        ({**base, "duration": 0}, "duration"),
    ]
    for data, needle in cases:
        with pytest.raises(ScenarioError) as ei:
            parse_scenario(data)
        assert needle in str(ei.value), (needle, str(ei.value))
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)


def test_lab_sim_cli_writes_the_metrics_contract_and_a_recording(tmp_path: Path) -> None:
    out, rrd = tmp_path / "m.json", tmp_path / "r.rrd"
    res = CliRunner(env={"COLUMNS": "200"}).invoke(app, ["sim", str(SCENARIOS / "kinematic_2.yaml"), "--seed", "5",
                                                         "--json", str(out), "--rrd", str(rrd), "--duration", "10",
                                                         "--quiet"])
    assert res.exit_code == 0, res.output
    m = json.loads(out.read_text())
    assert set(m) >= {"scenario", "seed", "robots", "min_robot_distance_m", "min_obstacle_clearance_m", "collisions",
                      "wall_time_s", "real_time_factor"}
    assert m["seed"] == 5 and set(m["robots"]) == {"1", "2"}
    for r in m["robots"].values():
        assert set(r) >= {"rms_position_error_m", "final_position_error_m", "final_heading_error_rad",
                          "converge_time_s"}
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(rrd).stream()}
    assert {"/world/robots/truth", "/plots/position_error/1", "/world/paths/truth"} <= entities
    assert RrdReader(rrd).blueprints()


@pytest.mark.parametrize(("args", "needle"), [
    (["sim", "/nope.yaml"], "no such scenario file"),
    (["sim", str(SCENARIOS / "crossing.yaml"), "--camera", "fisheye"],
     "'fisheye' is not one of 'ideal', 'noisy', 'rendered'"),
    (["sim", str(SCENARIOS / "crossing.yaml"), "--duration", "-1"], "must be in (0, 3600]"),
])
def test_lab_sim_bad_input(args: list[str], needle: str) -> None:
    res = CliRunner(env={"COLUMNS": "200"}).invoke(app, args)
    assert res.exit_code == 2 and needle in res.output
