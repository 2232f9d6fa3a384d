"""Users' own controllers on the live fleet, measured against ``lab sim`` by ``lab compare``'s
code: the two examples (go-to-goal with barrier certificates, the PID heading tracker) and a
user's law that raises after a second, side by side. Live as offline, the examples reach their
set-points and the broken law stops its own robot only, with the reason (an event in the run's
database); ``lab params`` reaches a law's parameters by name, and what it does not declare is
refused by the robot."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select
from typer.testing import CliRunner

from mechalab.protocol.scenario import parse_scenario
from mechalab.services.console import db
from mechalab.services.console.cli import app
from mechalab.services.console.compare import compare
from mechalab.services.console.demo import Action, LiveContext

REPO = Path(__file__).resolve().parents[2]
DURATION = 16.0  # [s] of the task: the set-points are reached in ~8 s (offline)


@pytest.mark.live
@pytest.mark.timeout(240)
def test_users_laws_run_live_as_offline(tmp_path: Path) -> None:
    sc = parse_scenario({
        "name": "user_laws_live", "duration": DURATION,
        "import_path": [str(REPO / "examples" / "controllers"), str(REPO / "tests" / "helpers")],
        "robots": [{"id": 1, "pose": [-1.0, -0.7, 0.0], "controller": {"use": "go_to_goal:GoToGoal"}},
                   {"id": 2, "pose": [-1.0, 0.0, 0.0], "controller": {"use": "laws:Raises", "params": {"after": 50}}},
                   {"id": 3, "pose": [-1.0, 0.7, 0.0], "controller": {"use": "heading_pid:HeadingPID"}}],
        "reference": {"kind": "setpoint", "targets": {1: [0.8, -0.7], 2: [0.8, 0.0], 3: [0.8, 0.7]}}})
    said: dict[str, tuple[int, str]] = {}

    def params_by_name(ctx: LiveContext) -> None:
        runner = CliRunner(env={"COLUMNS": "200"})
        where = ["--router", f"tcp/127.0.0.1:{ctx.fleet.port}", "--fleet", ctx.fleet.opts.fleet]
        for name, args in (("declared", ["-s", "k=1.0", "-r", "1"]), ("undeclared", ["-s", "zeta=1", "-r", "1"])):
            res = runner.invoke(app, ["params", "vehicle", *args, *where])
            said[name] = (res.exit_code, " ".join(res.output.split()))

    cmp = compare(sc, "ideal", "rs232", DURATION, tmp_path, actions=[Action(3.0, "lab params by name",
                                                                             params_by_name)])
    off, live = cmp.offline["robots"], cmp.live["robots"]
    print({r: (round(off[r]["final_position_error_m"], 4), round(live[r]["final_position_error_m"], 4)) for r in off})
    for rid in ("1", "3"):  # the examples: at their set-points, offline and live alike
        assert off[rid]["final_position_error_m"] < 0.01 and live[rid]["final_position_error_m"] < 0.02, (off, live)
    # the broken law: stopped after its 50 steps in both, its robot left near its start
    assert off["2"]["final_position_error_m"] > 1.0 and live["2"]["final_position_error_m"] > 1.0, (off, live)
    assert abs(off["2"]["final_position_error_m"] - live["2"]["final_position_error_m"]) < 0.05
    engine = db.connect(f"sqlite:///{tmp_path / cmp.run_id / 'lab.db'}", create=False)
    with engine.connect() as conn:
        texts = [r[0] for r in conn.execute(select(db.events.c.text))]
    engine.dispose()
    stopped = [t for t in texts if "controller stopped" in t]
    assert stopped == ["robot 2: controller stopped: Raises.step raised ZeroDivisionError: the user's bug"], stopped
    assert said["declared"][0] == 0 and " ok " in said["declared"][1], said
    assert said["undeclared"][0] == 1 and "GoToGoal has no parameter 'zeta'" in said["undeclared"][1], said
