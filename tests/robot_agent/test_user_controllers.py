"""Users' own controllers, offline: the two examples reach what they are for in ``lab sim``; a law
that raises, returns NaN or the wrong thing, or takes longer than its period stops its own robot
only, with the reason; bad ``use:``/``params`` are refused before anything runs (exit 2); a
built-in through the protocol is the vectorized law for one robot, bit for bit."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from mechalab.protocol.errors import ScenarioError
from mechalab.protocol.robot_control import Observation, Target, controller_class, declared_params
from mechalab.protocol.scenario import load_scenario, parse_scenario
from mechalab.services.console.cli import app
from mechalab.services.console.sim import run_scenario
from mechalab.services.robot_agent.commands import SetParams
from mechalab.services.robot_agent.highlevel import HighLevel
from mechalab.services.robot_agent.laws import VFO, VFOApf
from mechalab.services.robot_agent.references import make_reference
from mechalab.services.robot_agent.vfo import ControlInput, Scene, Task, VFOLaw, VFOState

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples" / "controllers"
HELPERS = REPO / "tests" / "helpers"


def _fleet(laws: list[Any], duration: float = 12.0) -> dict[str, Any]:
    """Three robots going to three set-points, each with the controller given."""
    starts = [[-1.0, -0.8, 0.0], [-1.0, 0.0, 0.0], [-1.0, 0.8, 0.0]]
    return {"name": "user_laws", "duration": duration, "import_path": [str(HELPERS)],
            "robots": [{"id": i + 1, "pose": p, "controller": c} for i, (p, c) in enumerate(zip(starts, laws,
                                                                                              strict=True))],
            "reference": {"kind": "setpoint", "targets": {1: [0.8, -0.8], 2: [0.8, 0.0], 3: [0.8, 0.8]}}}


def test_the_go_to_goal_example_swaps_four_robots_past_each_other_and_the_obstacle() -> None:
    sc = load_scenario(EXAMPLES / "go_to_goal.yaml")
    m = run_scenario(sc).metrics
    safety = sc.robots[0].params["safety"]
    assert m["collisions"] == 0 and m["controller_stopped"] == {}
    assert m["min_robot_distance_m"] > safety - 0.01, m["min_robot_distance_m"]  # the certificates held
    assert all(r["final_position_error_m"] < 0.005 for r in m["robots"].values()), m["robots"]


def test_the_heading_pid_example_tracks_its_circle() -> None:
    m = run_scenario(load_scenario(EXAMPLES / "heading_pid.yaml")).metrics
    assert all(r["rms_position_error_m"] < 0.005 for r in m["robots"].values()), m["robots"]
    assert all(r["converge_time_s"] is not None for r in m["robots"].values()), m["robots"]


@pytest.mark.parametrize(("law", "needle"), [
    ("Raises", "Raises.step raised ZeroDivisionError: the user's bug"),
    ("ReturnsNaN", "not finite"),
    ("ReturnsTuple", "step returned tuple, not Velocity, Wheels or Torques"),
    ("TooSlow", "ms of CPU, more than its 20 ms period"),
])
def test_a_misbehaving_law_stops_its_robot_only_and_says_why(law: str, needle: str) -> None:
    good = {"use": "laws:Good"}
    sc = parse_scenario(_fleet([good, {"use": f"laws:{law}", "params": {"after": 25}}, good]))
    m = run_scenario(sc).metrics
    assert list(m["controller_stopped"]) == ["2"] and needle in m["controller_stopped"]["2"], m["controller_stopped"]
    assert m["robots"]["1"]["final_position_error_m"] < 0.01 and m["robots"]["3"]["final_position_error_m"] < 0.01
    assert m["robots"]["2"]["final_position_error_m"] > 1.0  # stopped early on: it stayed near its start


@pytest.mark.parametrize(("controller", "needle"), [
    ({"use": "no_such_module:Law"}, "module 'no_such_module' does not import (ModuleNotFoundError"),
    ({"use": "laws:Missing"}, "module 'laws' has no 'Missing'"),
    ({"use": "laws:NoStep"}, "NoStep lacks the controller protocol's step"),
    ({"use": "laws:Good", "params": {"zeta": 1.0}}, "Good has no parameter 'zeta' (it declares: k)"),
    ({"use": "laws:Good", "params": {"k": 9.0}}, "k=9.0 outside [0, 5] 1/s"),
    ("pid", "'pid' is not a registered controller"),
])
def test_a_controller_that_cannot_run_is_refused_naming_the_problem(controller: Any, needle: str,
                                                                   tmp_path: Path) -> None:
    data = _fleet([{"use": "laws:Good"}, controller, {"use": "laws:Good"}])
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert "robots[1].controller" in str(err.value) and needle in str(err.value), err.value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    for cmd in (["sim", str(path)], ["up", "--scenario", str(path), "--for", "5"]):
        res = CliRunner().invoke(app, cmd)
        assert res.exit_code == 2 and needle in " ".join(res.output.split()), (cmd, res.output)


def test_gains_are_for_the_builtins_and_params_for_a_users_law() -> None:
    with pytest.raises(ScenarioError, match="'gains' tune the built-in controllers; laws:Good takes 'params'"):
        parse_scenario(_fleet([{"use": "laws:Good"}, "vfo", "vfo"]) | {"robots": [
            {"id": 1, "pose": [0, 0, 0], "controller": {"use": "laws:Good"}, "gains": {"kp": 1.0}}]})


def test_lab_params_reaches_a_users_law_by_name_within_its_ranges() -> None:

    sc = parse_scenario(_fleet([{"use": "laws:Good"}, "vfo", "vfo"]))
    hl = HighLevel([1, 2, 3], sc.laws())
    ok, why = hl.on_command(0, 1, SetParams(gains={"k": 2.5}), 0.0)
    assert ok and hl.law_of[0].k == 2.5, why
    ok, why = hl.on_command(0, 2, SetParams(gains={"k": 7.0}), 0.0)
    assert not ok and "k=7.0 outside [0, 5]" in why and hl.law_of[0].k == 2.5
    ok, why = hl.on_command(0, 3, SetParams(gains={"kp": 1.0}), 0.0)
    assert not ok and "Good has no parameter 'kp'" in why
    ok, why = hl.on_command(1, 4, SetParams(gains={"k": 1.0}), 0.0)
    assert not ok and "unknown name 'k'" in why  # a built-in's gains are its own


def test_the_builtins_are_registered_like_anyones_and_declare_their_gains() -> None:
    assert controller_class("vfo") is VFO and controller_class("vfo_apf") is VFOApf
    assert set(declared_params(VFOApf)) == {"kp", "ka", "sigma", "r", "R", "ro", "Ro"}


@pytest.mark.parametrize("seed", range(5))
def test_a_builtin_through_the_protocol_is_the_vectorized_law_for_one_robot(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ref = make_reference("circle", {"radius": 0.8, "period": 30.0})
    law, vec, st = VFO(kp=1.3, ka=4.0), VFOLaw(), VFOState.new(1)
    state = law.init()
    for k in range(20):
        t = 0.02 * k
        pose, vel = rng.normal(0, 0.5, 3), rng.normal(0, 0.2, 2)
        out = vec.step(ControlInput(t, pose[None], vel[None]), Task(ref, np.array([[0.1, -0.2]]), 0.5), Scene(),
                       0.02, {"kp": np.array([1.3]), "ka": np.array([4.0]), **{g: np.array([v]) for g, v in
                                                                              _other_gains().items()}},
                       {"v_max": np.array([0.6]), "w_max": np.array([4.0]), "joint": np.array([1.0])}, st)
        obs = Observation(1, t, tuple(pose), tuple(vel), 0.0, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 3)),
                          1.0)
        target = Target("trajectory", (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), None, t - 0.5, ref, (0.1, -0.2), 0.5)
        state, cmd = law.step(state, obs, target, 0.02)
        assert (cmd.left, cmd.right) == (out.wheels[0, 0], out.wheels[0, 1]), k
    assert math.isfinite(cmd.left)


def _other_gains() -> dict[str, float]:
    from mechalab.protocol.gains import GAINS

    return {g: s.default for g, s in GAINS.items() if g not in ("kp", "ka")}


def test_a_law_registered_in_the_entry_point_group_is_named_like_a_builtin(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """A user's package that registers ``pursuit = "my_laws:Good"`` under ``mechalab.controllers``
    (here: its installed metadata, a dist-info on the path) is named ``controller: pursuit``."""
    import importlib

    dist = tmp_path / "my_laws-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-laws\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[mechalab.controllers]\npursuit = laws:Good\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(HELPERS))
    importlib.invalidate_caches()
    assert controller_class("pursuit").__name__ == "Good"
    data = _fleet(["pursuit", "pursuit", "pursuit"])
    data["robots"][0]["controller"] = {"use": "pursuit", "params": {"k": 2.0}}
    sc = parse_scenario(data)
    assert [r.controller_name for r in sc.robots] == ["Good"] * 3 and sc.laws()[0].k == 2.0  # as telemetry says
    m = run_scenario(sc.model_copy(update={"duration": 8.0})).metrics
    assert all(r["final_position_error_m"] < 0.02 for r in m["robots"].values()), m["robots"]
