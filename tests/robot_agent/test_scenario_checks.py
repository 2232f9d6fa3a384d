"""A scenario that cannot work says so before it runs, naming the robots, the distance and the gain."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from mechalab.protocol.scenario import load_scenario, parse_scenario
from mechalab.services.console.cli import app
from mechalab.services.robot_agent.scenario_checks import check_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
BASE = {"name": "c", "duration": 20, "robots": [{"id": 1, "pose": [-1.0, 0.0, 0.0], "controller": "vfo_apf"},
                                                 {"id": 2, "pose": [1.0, 0.0, 0.0], "controller": "vfo_apf"}],
        "reference": {"kind": "circle", "radius": 0.5, "period": 30.0, "offsets": {1: [0.0, 0.2], 2: [0.0, -0.2]}}}


def findings(**update: object) -> list[str]:
    return [str(f) for f in check_scenario(parse_scenario({**BASE, **update}))]


@pytest.mark.parametrize(("update", "needles"), [
    ({}, ["error: robots 1 and 2: formation slots 0.400 m apart", "R = 0.45 m", "lower R below 0.40"]),
    ({"reference": {**BASE["reference"], "offsets": {1: [0.0, 0.5], 2: [0.0, -0.5]}, "radius": 1.45}},
     ["error: robot 1: its reference leaves the arena"]),
    ({"reference": {**BASE["reference"], "offsets": {1: [0.0, 0.5], 2: [0.0, -0.5]}, "period": 3.0}},
     ["error: the reference moves at up to 1.047 m/s, above the robots' v_max = 0.6"]),
    ({"reference": {**BASE["reference"], "offsets": {1: [0.0, 0.5], 2: [0.0, -0.5]}, "radius": 0.1, "period": 1.0}},
     ["turns at up to 6.28 rad/s, above the robots' w_max = 4"]),
    ({"reference": {**BASE["reference"], "offsets": {1: [0.0, 0.5], 2: [0.0, -0.5]}},
      "obstacles": [{"center": [0.5, 0.5], "radius": 0.1}]},
     ["error: robot 1: its reference runs into obstacle 0"]),
    ({"reference": {**BASE["reference"], "offsets": {1: [0.0, 0.5], 2: [0.0, -0.5]}},
      "obstacles": [{"center": [0.5, 1.15], "radius": 0.05}]},
     ["warning: robot 1: its reference passes", "inside its APF interaction radius"]),
    ({"robots": [{"id": 1, "pose": [-1.0, 0.0, 0.0], "controller": "do"}],
      "reference": {"kind": "setpoint", "targets": {1: [1.0, 0.0]}}},
     ["error: robot 1: controller do needs a moving reference"]),
])
def test_each_check_names_the_problem(update: dict, needles: list[str]) -> None:
    text = "\n".join(findings(**update))
    for needle in needles:
        assert needle in text, (needle, text)


def test_the_shipped_fleet_scenarios_pass_their_checks() -> None:
    for path in sorted(SCENARIOS.glob("*.yaml")):
        if "manip" in path.name:
            continue
        errors = [f for f in check_scenario(load_scenario(path)) if f.level == "error"]
        assert not errors, (path.name, errors)


def test_lab_sim_and_lab_up_refuse_a_scenario_with_an_error_before_starting(tmp_path: Path) -> None:
    import yaml

    bad = tmp_path / "slots.yaml"
    bad.write_text(yaml.safe_dump(BASE))
    for args in (["sim", str(bad), "--quiet"], ["up", "--scenario", str(bad), "--for", "1"],
                 ["compare", str(bad), "--for", "5"]):
        res = CliRunner(env={"COLUMNS": "200"}).invoke(app, args)
        assert res.exit_code == 2 and "formation slots 0.400 m apart" in res.output, (args, res.output)
    out = tmp_path / "out"
    res = CliRunner(env={"COLUMNS": "200"}).invoke(app, ["sim", str(SCENARIOS / "formation_4_obstacle.yaml"),
                                                         "--duration", "1", "--quiet", "--report", str(out)])
    assert res.exit_code == 0 and "warning:" in res.output and "deflected round it" in res.output
