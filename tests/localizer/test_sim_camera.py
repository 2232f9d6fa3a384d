"""``lab sim`` with ``camera: rendered``: the robot agent's offline run fed by pixels."""

from __future__ import annotations

from pathlib import Path

from mechalab.protocol.scenario import load_scenario
from mechalab.services.console.sim import run_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_rendered_camera_in_lab_sim(calibration: object) -> None:
    sc = load_scenario(SCENARIOS / "kinematic_2.yaml").model_copy(update={"duration": 15.0})
    m = run_scenario(sc, camera="rendered").metrics
    assert m["camera"] == "rendered" and m["collisions"] == 0
    for r in m["robots"].values():
        assert r["converge_time_s"] is not None and r["final_position_error_m"] < 0.005
