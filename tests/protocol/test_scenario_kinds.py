"""One registry of scenario kinds (``mechalab.protocol.scenario.SCENARIO_KINDS``): every shipped file is
looked up once and loads with its kind's loader; what is not a known kind is the fleet loader's to
refuse, naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from mechalab.protocol.errors import ScenarioError
from mechalab.protocol.scenario import SCENARIO_KINDS, Scenario, scenario_kind
from mechalab.services.manipulator.scenario import ManipulatorScenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_loads_with_its_kind(path: Path) -> None:
    kind = scenario_kind(path)
    sc = kind.load(path)
    want = ManipulatorScenario if path.stem.startswith("manip_") else Scenario
    assert isinstance(sc, want), (path, kind.name)
    assert kind.camera == (want is Scenario)  # the localizer sees the fleet, not the swarm
    assert (kind.agent_service is None) == (want is Scenario)  # the swarm's robots: one agent process each


def test_an_unknown_kind_is_refused_by_the_fleet_loader_naming_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text((SCENARIOS / "circle_1.yaml").read_text() + "\nkind: hovercraft\n")
    kind = scenario_kind(bad)
    assert kind is SCENARIO_KINDS["mobile"]
    with pytest.raises(ScenarioError, match="kind"):
        kind.load(bad)


def test_an_unreadable_file_is_the_fleet_loaders_to_report(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="nope"):
        scenario_kind(tmp_path / "nope.yaml").load(tmp_path / "nope.yaml")
