"""The ``lab`` CLI: help, and a clear error for every bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mechalab.services.console.cli import app
from tests.conftest import free_port

runner = CliRunner(env={"COLUMNS": "200", "TERMINAL_WIDTH": "200"})


def test_help_lists_the_commands() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in ("up", "status", "demo"):
        assert cmd in res.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["up", "--robots", "0"], "must be in [1, 254]"),
        (["up", "--robots", "x-y"], "is not N or N-M"),
        (["up", "--scenario", "/nonexistent.yaml"], "no such scenario file"),
        (["up", "--only", "teleporter", "--port", "0"], "unknown service(s) ['teleporter']"),
        (["up", "--time-scale", "nope"], "Invalid value for '--time-scale'"),
    ],
)
def test_up_bad_input(args: list[str], needle: str) -> None:
    res = runner.invoke(app, args)
    assert res.exit_code != 0
    assert needle in res.output


def test_status_without_a_router_is_a_clear_error() -> None:
    res = runner.invoke(app, ["status", "--router", f"tcp/127.0.0.1:{free_port()}"])
    assert res.exit_code == 2
    assert "cannot open a Zenoh client session" in res.output


def test_help_lists_every_command() -> None:
    res = runner.invoke(app, ["--help"])
    for cmd in ("up", "status", "demo", "task", "params", "stop", "joystick", "record", "export", "report", "replay",
                "sim"):
        assert cmd in res.output, cmd
    for group, subs in (("task", ("formation", "trajectory", "setpoint", "joystick", "idle")),
                        ("params", ("vehicle", "reference", "list"))):
        res = runner.invoke(app, [group, "--help"])
        assert res.exit_code == 0
        for sub in subs:
            assert sub in res.output, (group, sub)


def test_params_list_shows_every_name_with_its_range() -> None:
    res = runner.invoke(app, ["params", "list"])
    assert res.exit_code == 0
    for name in ("k1", "k2", "k3", "ka", "kp", "sigma", "v_max", "w_max", "radius", "period"):
        assert name in res.output, name


# Every one of these is refused before the console touches the bus (the router given does not exist).
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["task", "formation", "--shape", "hexagon"], "'hexagon' is not one of 'square', 'line', 'column', 'wedge'"),
        (["task", "formation", "--controller", "pid"], "'pid' is not one of 'vfo', 'vfo_apf', 'vfo_dyn', 'do'"),
        (["task", "formation", "--spacing", "9"], "spacing 9.0 m outside [0.2, 3.0]"),
        (["task", "formation", "--param", "a"], "expected NAME=VALUE"),
        (["task", "formation", "--param", "a=x"], "'x' is not a number"),
        (["task", "formation", "--param", "a=nan"], "value must be finite"),
        (["task", "formation", "--offset", "0.3,0.2"], "--offset: a formation needs one offset per robot"),
        (["task", "formation", "--offset", "1=0.3"], "expected X,Y in metres"),
        (["task", "formation", "--offset", "300=0.3,0"], "not a robot id in [1, 254]"),
        (["task", "trajectory", "--offset", "0,0", "--offset", "1=0,0"], "not both"),
        (["task", "setpoint"], "Missing option '--target'"),
        (["task", "setpoint", "--target", "1=a,b"], "expected X,Y in metres"),
        (["params", "vehicle"], "Missing option '--set'"),
        (["params", "vehicle", "--set", "v_max=5"], "v_max=5.0 outside [0, 1]"),
        (["params", "vehicle", "--set", "kp"], "expected NAME=VALUE"),
        (["params", "reference", "--kind", "spiral"], "'spiral' unknown"),
        (["params", "reference", "--kind", "circle", "-p", "radius=-1"], "radius"),
        (["params", "reference", "--kind", "circle", "-p", "amplitude=1"], "circle has no parameter 'amplitude'"),
        (["stop", "--timeout", "0"], "must be in (0, 60] s"),
        (["joystick", "--robot", "0"], "must be in [1, 254]"),
        (["demo", "--for", "0"], "must be in [1, 3600] s"),
        (["demo", "--rerun", "tape"], "'tape' is not one of 'save', 'connect', 'spawn', 'off'"),
        (["demo", "--scenario", "/nonexistent.yaml"], "no such scenario file"),
        (["sim", "scenarios/circle_1.yaml", "--camera", "pinhole"],
         "'pinhole' is not one of 'ideal', 'noisy', 'rendered'"),
        (["sim", "/nonexistent.yaml"], "/nonexistent.yaml"),
        # an option that does not apply to what it is given with is an error, never ignored
        (["sim", "scenarios/manip_x_5.yaml", "--seed", "3"], "--seed: does not apply to the manipulator scenario"),
        (["sim", "scenarios/kinematic_2.yaml", "--law", "printed"], "--law: does not apply to the fleet scenario"),
        (["sim", "scenarios/manip_x_5.yaml", "--law", "sketched"], "'sketched' is not one of 'gradient', 'printed'"),
        (["sim", "scenarios/manip_x_5.yaml", "--camera", "ideal"], "a manipulator swarm has no camera"),
        (["heli", "start", "--torque", "0.2"], "--torque: does not apply to 'start' (it is for: gust)"),
        (["heli", "adapt", "--elevation", "0.1"], "--elevation: does not apply to 'adapt'"),
        (["heli", "reference", "--kind", "step", "--period", "10"], "--period: does not apply to --kind step"),
        (["pkm", "serve", "--path", "--count", "3"], "--count: does not apply to 'serve --path'"),
        (["pkm", "serve", "--speed", "1"], "--speed: does not apply to 'serve' (it is for: serve --path)"),
        (["pkm", "track", "--velocity", "0", "0", "1"], "--velocity: does not apply to 'track' (it is for: hit)"),
        (["pkm", "hit", "--target", "0", "0", "0.3"], "--target: does not apply to 'hit' (it is for: track)"),
        (["pkm", "serve", "--estimator", "linear"], "--estimator: does not apply to 'serve' (it is for: track, hit)"),
        (["pkm", "track", "--estimator", "ekf"], "'ekf' is not one of 'kalman', 'linear'"),
        (["task", "formation", "--offset", "1=0,0", "--offset", "2=0.7,0", "--shape", "line"],
         "--shape: does not apply with explicit --offset"),
        (["task", "setpoint", "--target", "0.5,0.5", "--controller", "do"], "needs a moving reference"),
        (["params", "reference", "--kind", "setpoint"], "a set-point is a task of its own"),
        (["up", "--scenario", "scenarios/circle_1.yaml", "--robots", "3"], "--robots: does not apply with --scenario"),
        (["up", "--rerun", "tape"], "'tape' is not one of 'save', 'connect', 'spawn', 'off'"),
        (["demo", "--scenario", "scenarios/manip_arrowhead_4.yaml"], "lab demo runs fleet scenarios"),
        (["chaos", "scenarios/manip_arrowhead_4.yaml", "--faults", "rules: []"], "lab chaos runs fleet scenarios"),
        (["joystick", "--robot", "1", "--option", "3"], "--option 3: 1 (v, ω) or 2 (speed, heading)"),
        (["write-to-file"], "give a DIRECTORY to switch it on, or --off"),
        (["write-to-file", "/tmp/x", "--off"], "give a DIRECTORY to switch it on, or --off"),
        (["gallery", "--only", "nope"], "--only nope: not an experiment"),
        # what the rigs cannot do, refused before anything is sent
        (["heli", "reference", "--kind", "setpoint", "--elevation", "3"], "elevation 3.000 rad (171.9°) outside the "
                                                                          "rig's range [-25.5°, 34.0°]"),
        (["heli", "reference", "--kind", "sine", "--elevation", "0.3", "--amplitude", "0.4", "0"],
         "reaches -0.100 … 0.700 rad, outside the rig's range"),
        (["heli", "reference", "--kind", "ramp", "--rate", "0.1", "0"], "an elevation ramp (rate 0.1 rad/s) leaves"),
        (["heli", "reference", "--kind", "sine", "--amplitude", "0", "2", "--period", "5"],
         "asks for 3.16 rad/s² of travel acceleration, above the 0.71 rad/s²"),
        (["pkm", "track", "--target", "0", "0", "1.2"], "target depth z = 1.200 m outside the camera's working range"),
        (["pkm", "track", "--target", "0.3", "0", "0.35"], "|x| ≤ 0.264 m"),
        (["pkm", "track", "--n", "0.5"], "n = 0.5 outside [1, 100] periods"),
        (["pkm", "hit", "--velocity", "0", "0", "4"], "relative velocity 4.00 m/s above the planner's MVS = 3 m/s"),
        (["pkm", "serve", "--count", "0"], "count = 0 outside [1, 1000]"),
        (["pkm", "serve", "--path", "--radius", "0.4"], "radius = 0.4 outside [0, 0.25] m"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(args: list[str], needle: str) -> None:
    res = runner.invoke(app, [*args, *(["--router", f"tcp/127.0.0.1:{free_port()}"] if args[0] in (
        "task", "params") and args[1] != "list" else [])])
    assert res.exit_code == 2, res.output
    assert needle in " ".join(res.output.split()), res.output


@pytest.mark.parametrize("args", [["task", "idle"], ["params", "vehicle", "--set", "kp=1"], ["stop"],
                                  ["joystick", "--robot", "1"], ["record", "--for", "1"]])
def test_commands_without_a_router_fail_clearly(args: list[str], tmp_path) -> None:  # noqa: ANN001
    res = runner.invoke(app, [*args, "--router", f"tcp/127.0.0.1:{free_port()}",
                              *(["--recordings", str(tmp_path)] if args[0] == "record" else [])])
    assert res.exit_code == 2, res.output
    assert "cannot open a Zenoh client session" in " ".join(res.output.split())


@pytest.mark.parametrize("cmd", ["export", "report", "replay"])
def test_offline_commands_without_a_database_fail_clearly(cmd: str, tmp_path) -> None:  # noqa: ANN001
    res = runner.invoke(app, [cmd, "--recordings", str(tmp_path)])
    assert res.exit_code == 2
    assert f"no recorded runs under {tmp_path}" in " ".join(res.output.split())
    res = runner.invoke(app, [cmd, "run-x", "--recordings", str(tmp_path)])
    assert res.exit_code == 2
    assert "no database for run 'run-x'" in " ".join(res.output.split())


def test_offline_commands_name_the_runs_a_database_has(tmp_path) -> None:  # noqa: ANN001
    from mechalab.services.console import db

    url = f"sqlite:///{tmp_path / 'lab.db'}"
    engine = db.connect(url)
    with engine.begin() as conn:
        conn.execute(db.runs.insert(), [{"run": "run-a", "started": 1.0, "fleet": "lab", "scenario": "", "info": {}}])
    engine.dispose()
    res = runner.invoke(app, ["report", "run-b", "--db", url])
    assert res.exit_code == 2
    assert "run 'run-b' is not in" in res.output and "recorded runs: run-a" in " ".join(res.output.split())
    res = runner.invoke(app, ["report", "run-a", "--db", str(tmp_path / "lab.db")])
    assert res.exit_code == 1 and "has no robot data" in res.output


# --- lab chaos -------------------------------------------------------------------------------------
CHAOS_SCENARIO = "scenarios/faults_3_circle.yaml"


@pytest.mark.parametrize("args, needle", [
    (["chaos", "nope.yaml", "--faults", "rules: []"], "no such scenario file"),
    (["chaos", CHAOS_SCENARIO], "Missing option '--faults'"),
    (["chaos", CHAOS_SCENARIO, "--faults", "rules: [{key: 'lab/*/poses', loss: 2}]"], "loss"),
    (["chaos", CHAOS_SCENARIO, "--faults", "rules: [unclosed"], "--faults: not valid YAML"),
    (["chaos", CHAOS_SCENARIO, "--faults", "rules: []", "--camera", "fisheye"],
     "'fisheye' is not one of 'rendered', 'ideal'"),
    (["chaos", CHAOS_SCENARIO, "--faults", "rules: []", "--link", "wifi"], "'wifi' is not one of 'rs232', 'cc2500'"),
    (["chaos", CHAOS_SCENARIO, "--faults", "rules: []", "--for", "0"], "must be in [1, 3600]"),
])
def test_chaos_refuses_bad_input_before_starting_anything(args: list[str], needle: str) -> None:
    res = runner.invoke(app, args)
    assert res.exit_code != 0
    assert needle in " ".join(res.output.split()), res.output


@pytest.mark.live
@pytest.mark.timeout(120)
def test_chaos_runs_a_scenario_under_faults_and_prints_and_writes_the_figures(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    spec = "{seed: 3, rules: [{key: 'lab/*/poses', receiver: 'robot_agent.*', loss: 0.1}]}"
    res = runner.invoke(app, ["chaos", CHAOS_SCENARIO, "--faults", spec, "--for", "6", "--no-live",
                              "--recordings", str(tmp_path), "--json", str(out), "--camera", "ideal"])
    text = " ".join(res.output.split())
    assert res.exit_code == 0, res.output[-3000:]
    summary = json.loads(out.read_text())
    assert summary["frames_lost"] == 0 and not summary["collision"]
    c = summary["counters"]
    assert 0.03 < c["poses.fault.loss.dropped"] / c["poses.fault.packets"] < 0.2, c  # the 10 % asked for
    assert "min distance between robot centres" in text and "pose frames recorded / published" in text, text[-2000:]


def test_joystick_options_map_the_arrows() -> None:
    from mechalab.services.console.joystick import Teleop

    pad = Teleop()
    pad.feed(b"\x1b[A\x1b[A\x1b[D")
    assert pad.command == [0.1, 0.3]
    pad = Teleop(mode="heading", heading=3.0)
    pad.feed(b"\x1b[A\x1b[B\x1b[B\x1b[A\x1b[D\x1b[D")  # speed never below 0; heading +30°, wrapped
    assert pad.command[0] == pytest.approx(0.05)
    assert pad.command[1] == pytest.approx(math.remainder(3.0 + math.radians(30), 2 * math.pi))
    pad.feed(b" ")
    assert pad.command[0] == 0.0


@pytest.mark.parametrize("name", ["do_3_payload", "special_ea_half_pi"])
def test_lab_sim_report_writes_the_figure_set_for_a_fleet_scenario(name: str, tmp_path: Path) -> None:
    from mechalab.services.console.fleet_figures import FIGURES

    out = tmp_path / name
    res = runner.invoke(app, ["sim", f"scenarios/{name}.yaml", "--duration", "4", "--quiet", "--report", str(out)])
    assert res.exit_code == 0, res.output
    names = {p.name for p in out.iterdir()}
    assert {f"{n}.png" for n in FIGURES} | {"metrics.json"} <= names
    assert ("adaptation.png" in names) == (name == "do_3_payload")
    assert all(p.stat().st_size > 10_000 for p in out.glob("*.png"))
