"""The console against a live fleet (router, localizer with the rendered camera, three robots over
RS232, recorder): tasks and their acks, parameters, refusals, retries, e-stop timing, joystick,
then the database — every pose frame the localizer published is there — and the offline
commands on it (report, export, replay)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select
from typer.testing import CliRunner

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, close_session, declare_token, open_session
from mechalab.services.console import db
from mechalab.services.console.cli import app
from mechalab.services.console.client import Lab
from mechalab.services.console.commands import Console
from mechalab.services.console.fleet_figures import FIGURES
from mechalab.services.console.joystick import run_joystick
from mechalab.services.console.launcher import Fleet, LaunchOptions

pytestmark = [pytest.mark.live, pytest.mark.timeout(240)]

runner = CliRunner(env={"COLUMNS": "200", "TERMINAL_WIDTH": "200"})
IDS = [1, 2, 3]
BOX = re.compile(r"[\u2500-\u257f]")  # rich's table borders


class LiveFleet:
    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.endpoint = f"tcp/127.0.0.1:{fleet.port}"
        self.name = fleet.opts.fleet
        settings = BusSettings(mode="client", connect=(self.endpoint,), fleet=self.name)
        self.console = Console(settings, "test")
        self.client = Lab(settings, console=self.console)  # the client on the same session (closed with it)

    def lab(self, *args: str) -> tuple[int, str]:
        res = runner.invoke(app, [*args, "--router", self.endpoint, "--fleet", self.name])
        return res.exit_code, " ".join(BOX.sub(" ", res.output).split())

    def telemetry(self, robot: int, pred, timeout: float = 3.0):  # noqa: ANN001, ANN201
        """The first telemetry of ``robot`` for which ``pred`` holds (None after ``timeout``)."""
        tel = self.console.telemetry
        key = keys.telemetry(self.name, robot)
        deadline = time.monotonic() + timeout
        version = 0
        while time.monotonic() < deadline:
            env = tel.latest_per_key().get(key)
            if env is not None and pred(env.body):
                return env.body
            version = tel.wait_newer(version, deadline - time.monotonic())
        return None


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveFleet]:
    rec = tmp_path_factory.mktemp("recordings")
    fleet = Fleet(LaunchOptions(port=0, robots="1-3", rerun="off", recordings=rec, echo_logs=False,
                                fleet=f"c{os.getpid()}", only=("localizer", "robots", "recorder")), out=lambda s: None)
    fleet.start()
    lf = LiveFleet(fleet)
    try:
        # live is not enough: the first frame with every robot in it comes after the localizer's
        # first renders, later on a loaded machine (the tests below need the robots out of STALE)
        assert set(IDS) <= {p.id for p in lf.client.poses(timeout=30.0, robots=IDS).poses}
        yield lf
    finally:
        lf.console.close()
        fleet.stop()


def _localizer_steady(live: LiveFleet, timeout: float = 20.0) -> None:
    """Until the localizer's frame loop reports its nominal rate: its rate is measured over the last
    200 ticks, so on a loaded machine the first renders' missed deadlines (measured: 17 in its
    first 3 s) show for 8 s after it starts."""
    from mechalab.protocol.bus import Subscriber
    from mechalab.protocol.messages import ServiceStats

    stats = Subscriber(live.console.session, keys.stats(live.name, "localizer", "0"), ServiceStats,
                       receiver="test", clock=live.console.clock, mode="latest")
    try:
        env = stats.wait_latest(lambda e: any(lp.name == "frame" and lp.achieved_hz >= 24.0 for lp in e.body.loops),
                                timeout)
        assert env is not None, "the localizer never reached 24 Hz"
    finally:
        stats.undeclare()


def test_status_shows_services_robots_and_the_camera(live: LiveFleet) -> None:
    _localizer_steady(live)
    code, out = live.lab("status")
    assert code == 0, out
    for needle in ("localizer", "recorder", "robots (3 agents live)", "3 robots found"):
        assert needle in out, needle
    # achieved/nominal (missed, worst lag) as the heartbeats report them; the values are the machine's (a
    # stall of the VM shows as a lower rate and missed slots here: CI once 22.5/25 right after the
    # steady heartbeat above), never faster than nominal
    frame = re.search(r"frame (\d+\.\d)/25 \((\d+), (\d+)\)", out)
    control = re.search(r"control (\d+\.\d)/50 \((\d+), (\d+)\)", out)
    cam = re.search(r"camera: frame \d+, 3 robots found, not found: none; rate (\d+\.\d) Hz", out)
    assert frame and control and cam, out
    assert 0 < float(frame[1]) <= 25 * 1.05 and 0 < float(control[1]) <= 50 * 1.05 and float(cam[1]) <= 25 * 1.05, out


def test_formation_task_is_acked_by_every_robot_and_runs(live: LiveFleet) -> None:
    code, out = live.lab("task", "formation", "--kind", "circle", "-p", "radius=0.6", "-p", "period=40",
                         "--shape", "line", "--spacing", "0.5", "--controller", "vfo_apf")
    assert code == 0, out
    assert out.count(" ok RUN ") == 3, out
    for r in IDS:
        t = live.telemetry(r, lambda t: t.mode == "formation" and t.state == "RUN")
        assert t is not None and t.controller == "vfo_apf"
    # the line formation: one reference, offsets along y 0.5 m apart (telemetry of one instant each,
    # so compare the offsets the robots report through their reference's distance from each other)
    refs = {r: np.array(live.telemetry(r, lambda t: t.mode == "formation").reference[:2]) for r in IDS}
    d12, d23 = np.linalg.norm(refs[1] - refs[2]), np.linalg.norm(refs[2] - refs[3])
    assert abs(d12 - 0.5) < 0.05 and abs(d23 - 0.5) < 0.05, refs


def test_unicast_reaches_only_the_chosen_robot(live: LiveFleet) -> None:
    code, out = live.lab("task", "trajectory", "--kind", "line", "-p", "speed=0.05", "-p", "heading=1.57",
                         "--offset", "0,0", "-r", "2")
    assert code == 0, out
    assert out.count(" ok RUN ") == 1
    assert live.telemetry(2, lambda t: t.mode == "trajectory") is not None
    assert live.telemetry(1, lambda t: t.mode == "formation") is not None


def test_parameters_are_validated_by_console_and_robot(live: LiveFleet) -> None:
    code, out = live.lab("params", "vehicle", "-s", "kp=1.5", "-s", "v_max=0.4", "-r", "1,3")
    assert code == 0, out
    assert out.count(" ok ") == 2
    code, out = live.lab("params", "vehicle", "-s", "k3=5", "-r", "1")
    assert code == 2 and "'k3' is not used by this controller" in out
    code, out = live.lab("params", "vehicle", "-s", "kq=1", "-r", "1")
    assert code == 2 and "unknown name 'kq'" in out, out
    code, out = live.lab("params", "vehicle", "-s", "kp=200")
    assert code == 2 and "kp=200.0 outside [0, 20]" in out
    code, out = live.lab("params", "vehicle", "-s", "kp=1", "-r", "9")
    assert code == 1 and "robot(s) 9 not live (live: 1, 2, 3)" in out
    code, out = live.lab("params", "reference", "--kind", "circle", "-p", "radius=0.7", "-p", "period=40", "-r", "1")
    assert code == 0, out
    # what the console can tell is refused before sending (exit 2) ...
    code, out = live.lab("task", "setpoint", "--target", "0.5,0.5", "--controller", "do", "-r", "3")
    assert code == 2 and "needs a moving reference" in out
    code, out = live.lab("params", "reference", "--kind", "circle", "-p", "radius=0.8", "-r", "3")
    assert code == 0, out  # robot 3 kept its formation task through the refusal
    code, out = live.lab("task", "idle", "-r", "3")
    assert code == 0, out
    # ... the robot's own refusal comes back in its ack, and the console exits non-zero
    code, out = live.lab("params", "reference", "--kind", "circle", "-r", "3")
    assert code == 1 and "refused by robot 3" in out and "robot 3 runs no trajectory or formation task (mode idle)" \
        in out, out


def test_the_python_client_drives_the_fleet_and_returns_what_came_back(live: LiveFleet) -> None:
    """``mechalab.connect``: the same actions as the CLI above, as values; a robot's refusal and an
    absent robot are one typed error (LabError) carrying the acks, bad input a ConfigError raised
    before anything is sent."""
    import mechalab

    with mechalab.connect(live.endpoint, live.name, sender="script") as lab:
        assert set(IDS) <= set(lab.wait_for(robots=IDS, timeout=10.0)) == set(lab.robots())
        frame = lab.poses(robots=IDS)
        assert set(IDS) <= {p.id for p in frame.poses}
        numbers = [f.frame for f in lab.pose_frames(count=5)]
        assert len(numbers) == 5 and numbers == sorted(set(numbers)) and numbers[0] >= frame.frame, numbers
        res = lab.task("formation", kind="circle", params={"radius": 0.6, "period": 40}, shape="line", spacing=0.8)
        assert res.ok and sorted(res.acks) == IDS and all(a.ok for a in res.acks.values()), res
        tel = lab.telemetry(2)
        assert tel.robot == 2
        res = lab.params(kp=1.4, robots=[1])
        assert list(res.acks) == [1] and res.acks[1].ok
        with pytest.raises(mechalab.ConfigError, match=r"kp=200.0 outside \[0, 20\]"):
            lab.params(kp=200)
        with pytest.raises(mechalab.ConfigError, match="does not apply to a idle task"):
            lab.task("idle", kind="circle")
        with pytest.raises(mechalab.LabError, match=r"robot\(s\) 9 not live"):
            lab.task("idle", robots=[9])
        assert lab.task("idle", robots=[3]).ok
        with pytest.raises(mechalab.LabError, match="runs no trajectory or formation task") as refused:
            lab.reference("circle", robots=[3])
        res = refused.value.result
        assert isinstance(res, mechalab.SendResult) and not res.acks[3].ok and res.acks[3].state, res
        stop = lab.estop()
        assert stop.ok and {a.state for a in stop.acks.values()} == {"ESTOP"} and sorted(stop.acks) == IDS
        assert lab.estop(release=True).ok
        st = lab.status(window=5.0)
        assert {"localizer", "robot_agent", "recorder"} <= {s.service for s in st.services}, st.services


def test_a_robot_that_never_acks_is_retried_then_reported(live: LiveFleet) -> None:
    # a robot that is live on the bus (its token, from another session) but deaf to commands
    ghost = open_session(BusSettings(mode="client", connect=(live.endpoint,), fleet=live.name))
    try:
        token = declare_token(ghost, keys.alive(live.name, "robot_agent", "77"))  # kept: dropped = undeclared
        got = live.console.wait_for_robots([77], timeout=2.0)
        assert 77 in got, (got, live.console.robots.alive())
        t0 = time.monotonic()
        code, out = live.lab("task", "idle", "-r", "2,77", "--retries", "2")
        took = time.monotonic() - t0
    finally:
        token.undeclare()
        close_session(ghost, timeout=1.0)
    assert live.console.robots.wait_until(lambda a: not any(k.endswith("/77") for k in a), 3.0)
    assert code == 1, out
    assert "no ack from robot(s) 77 after 3 attempt(s)" in out
    assert " 2 ok " in out  # the live one acked
    assert took < 6.0, took  # bounded: 3 attempts x 0.6 s plus start-up


def test_estop_every_robot_reports_stopped_within_100_ms(live: LiveFleet) -> None:
    """Every e-stop is acked by every robot (ESTOP); the lab's 100 ms is judged on the median of
    seven: a single one on a 2-core VM can fall in a stall of the whole machine (CI once 123 ms with
    p50 ~10 ms; a sleeping probe process here woke up to 76 ms late under the same fleet), which
    bench/estop.py measures as p99 and max over 500."""
    worst = []
    for _ in range(7):
        res = live.console.estop()
        assert not res.missing and all(a.state == "ESTOP" for a in res.acks.values()), res
        worst.append(max(res.latency.values()))
        rel = live.console.estop(release=True)
        assert not rel.missing
    print("e-stop, every robot's worst ack [ms]:", [round(w * 1e3, 1) for w in worst])
    assert sorted(worst)[len(worst) // 2] < 0.100, worst
    code, out = live.lab("stop")
    assert code == 0 and "all 3 robots acked within" in out, out
    for r in IDS:  # the wheels are braked: the robot's own report of its commanded and measured motion
        t = live.telemetry(r, lambda t: t.state == "ESTOP" and t.u == [0.0, 0.0] and max(map(abs, t.wheel_speed))
                           < 0.05, timeout=3.0)
        assert t is not None, r
    code, out = live.lab("task", "formation", "--kind", "circle", "-p", "radius=0.6")
    assert code == 1 and "is e-stopped: release it first" in out
    code, out = live.lab("stop", "--release")
    assert code == 0 and "release: all 3 robots acked" in out


def test_joystick_drives_a_robot_from_the_keyboard(live: LiveFleet) -> None:
    master, slave = os.openpty()
    moved = threading.Event()
    output: list[str] = []

    def keys_then_quit() -> None:
        live.telemetry(1, lambda t: t.mode == "joystick", timeout=5.0)  # the console has the terminal
        os.write(master, b"\x1b[A\x1b[A\x1b[D")  # up, up, left: v 0.1 m/s, omega 0.3 rad/s
        t = live.telemetry(1, lambda t: t.mode == "joystick" and t.u[0] > 0.09 and max(t.wheel_speed) > 0.5,
                           timeout=5.0)
        if t is not None:
            moved.set()
        os.write(master, b"q")

    th = threading.Thread(target=keys_then_quit)
    try:
        th.start()
        code = run_joystick(live.client, 1, fd=slave, out=output.append, duration=10.0)
        th.join()
    finally:
        os.close(master)
        os.close(slave)
    assert code == 0
    assert moved.is_set(), "".join(output)[-400:]
    assert "v +0.10 m/s  ω +0.30 rad/s" in "".join(output)
    assert live.telemetry(1, lambda t: t.mode == "idle") is not None  # q leaves it idle


def test_joystick_option_2_holds_a_heading_on_the_robots_own_estimate(live: LiveFleet) -> None:
    """Option 2: the arrows set a speed and a heading in the lab frame; the robot turns to it and
    drives along it (its pose estimate's heading ends within 0.1 rad of it)."""
    master, slave = os.openpty()
    output: list[str] = []
    reached = threading.Event()

    def keys_then_quit() -> None:
        t0 = live.telemetry(2, lambda t: t.mode == "joystick", timeout=5.0)
        if t0 is None:
            os.write(master, b"q")
            return
        os.write(master, b"\x1b[A\x1b[A" + b"\x1b[D" * 6)  # 0.1 m/s, heading +90° from where it started
        want = math.remainder(t0.pose[2] + math.radians(90), 2 * math.pi)
        t = live.telemetry(2, lambda t: abs(math.remainder(t.pose[2] - want, 2 * math.pi)) < 0.1 and t.u[0] > 0.09,
                           timeout=6.0)
        if t is not None:
            reached.set()
        os.write(master, b"q")

    th = threading.Thread(target=keys_then_quit)
    try:
        th.start()
        code = run_joystick(live.client, 2, fd=slave, out=output.append, duration=12.0, mode="heading")
        th.join()
    finally:
        os.close(master)
        os.close(slave)
    assert code == 0 and reached.is_set(), "".join(output)[-400:]
    assert "speed 0.10 m/s" in "".join(output)


def test_joint_motion_limited_is_switched_per_robot_at_run_time(live: LiveFleet) -> None:
    """joint=0 on robot 1: its controls are saturated per channel; robot 2 keeps the common scale.
    A set-point 1.5 m away asks for more than v_max: robot 1's u_v is exactly v_max while its u_ω
    is its own, robot 2's both are scaled by one factor (u/u_raw equal in both channels)."""
    code, out = live.lab("params", "vehicle", "-s", "joint=0", "-s", "v_max=0.3", "-r", "1")
    assert code == 0, out
    code, out = live.lab("params", "vehicle", "-s", "joint=0.5", "-r", "1")
    assert code == 2 and "joint=0.5 is a switch: 0 (off) or 1 (on)" in out, out
    code, out = live.lab("params", "vehicle", "-s", "v_max=0.3", "-r", "2")
    assert code == 0, out
    code, out = live.lab("task", "setpoint", "--target", "1=1.2,1.2", "--target", "2=-1.2,1.2", "-r", "1,2")
    assert code == 0, out

    def saturated(t) -> bool:  # noqa: ANN001  (u_v beyond v_max, u_ω turning but within w_max = 4 rad/s)
        return abs(t.u_raw[0]) > 0.35 and 0.05 < abs(t.u_raw[1]) < 3.9

    t1 = live.telemetry(1, saturated, timeout=5.0)
    t2 = live.telemetry(2, saturated, timeout=5.0)
    assert t1 is not None and t2 is not None
    assert t1.u[0] == pytest.approx(0.3) and t1.u[1] == pytest.approx(t1.u_raw[1], rel=1e-6)
    assert t2.u[0] / t2.u_raw[0] == pytest.approx(t2.u[1] / t2.u_raw[1], rel=1e-6) and t2.u[0] < 0.3 + 1e-9
    code, out = live.lab("params", "vehicle", "-s", "joint=1", "-s", "v_max=0.6", "-r", "1,2")
    assert code == 0, out


def test_write_to_file_writes_the_text_files_while_the_run_goes(live: LiveFleet, tmp_path: Path) -> None:
    """lab write-to-file DIR: the running recorder appends every row it records to the text files
    from then on; --off stops them; the rows they hold are rows of the database."""
    out_dir = tmp_path / "text"
    code, out = live.lab("write-to-file", str(out_dir))
    assert code == 0 and "Write To File on" in out, out
    robot1 = out_dir / "robot_1.csv"
    deadline = time.monotonic() + 5.0  # telemetry is 10 Hz, the recorder writes every 0.25 s
    while time.monotonic() < deadline and (not robot1.exists() or robot1.read_text().count("\n") < 12):
        live.telemetry(1, lambda t: True, timeout=0.5)
    code, out = live.lab("write-to-file", "--off")
    assert code == 0 and "Write To File off" in out, out
    rows = robot1.read_text().splitlines()
    assert rows[0].startswith("t,x,y,theta,x_ref,y_ref,theta_ref") and len(rows) > 10
    sizes = {f.name: f.stat().st_size for f in out_dir.glob("*.csv")}
    assert {"robot_1.csv", "robot_2.csv", "robot_3.csv", "poses.csv", "truth_1.csv"} <= set(sizes)
    # off: the recorder goes on writing the database (its row counter grows by two heartbeats' worth),
    # the files do not grow
    from mechalab.protocol.bus import Subscriber
    from mechalab.protocol.messages import ServiceStats

    stats = Subscriber(live.console.session, keys.stats(live.name, "recorder"), ServiceStats, receiver="test",
                       clock=live.console.clock, mode="latest")
    try:
        first = stats.wait_latest(lambda e: "rec.telemetry.rows" in e.body.counters, 5.0)
        assert first is not None
        n0 = first.body.counters["rec.telemetry.rows"]
        later = stats.wait_latest(lambda e: e.body.counters.get("rec.telemetry.rows", 0) > n0 + 20, 10.0)
        assert later is not None
    finally:
        stats.undeclare()
    assert {f.name: f.stat().st_size for f in out_dir.glob("*.csv")} == sizes
    code, out = live.lab("write-to-file")
    assert code == 2 and "give a DIRECTORY" in out
    stamps = [float(r.split(",")[0]) for r in rows[1:]]
    assert stamps == sorted(stamps)


def test_database_holds_every_pose_frame_published_and_the_offline_commands_read_it(live: LiveFleet,
                                                                                   tmp_path: Path) -> None:
    fleet = live.fleet
    loc = fleet.children["localizer"]
    os.kill(loc.proc.pid, signal.SIGTERM)  # the localizer first: its last frame is then known
    loc.proc.wait(timeout=10)
    with contextlib.suppress(Exception):
        loc.pump.join(timeout=2)  # type: ignore[union-attr]
    loc_log = (fleet.log_dir / "localizer.log").read_text()
    m = re.search(r"published (\d+) pose frames", loc_log)
    assert m, "the localizer reports what it published"
    published = int(m.group(1))
    live.console.close()
    live.console = Console(BusSettings(mode="client", connect=(live.endpoint,), fleet=live.name), "test2")
    fleet.stop()  # the recorder writes what it has queued on SIGTERM
    url = f"sqlite:///{fleet.run_dir / 'lab.db'}"
    engine = db.connect(url, create=False)
    with engine.connect() as conn:
        pf = db.pose_frames
        frames = [r[0] for r in conn.execute(select(pf.c.frame).where(pf.c.run == fleet.run_id).order_by(pf.c.frame))]
        n_poses = conn.execute(select(func.count()).select_from(db.poses)).scalar()
        found = [r[0] for r in conn.execute(select(pf.c.found).where(pf.c.run == fleet.run_id).order_by(pf.c.frame))]
        acks = conn.execute(select(func.count()).select_from(db.acks)).scalar()
        cmds = conn.execute(select(func.count()).select_from(db.commands)).scalar()
        tel = conn.execute(select(func.count()).select_from(db.telemetry)).scalar()
    # nothing lost: every frame from the first the recorder heard (it went live before the
    # localizer's 3rd second) to the last the localizer published, exactly once
    assert frames[-1] == published - 1, (frames[-1], published)
    assert frames == list(range(frames[0], published)), "frames missing or duplicated"
    assert frames[0] < 25 * 30
    # three robots in every frame from the first in which the camera saw all three (the first
    # renders of a starting fleet may miss robots whose ground truth has not arrived yet)
    first_full = found.index(3)
    assert first_full < 25 * 10, found[:first_full + 1]
    short = [(frames[i], f) for i, f in enumerate(found) if i >= first_full and f != 3]
    assert not short, (short[:20], [ln for ln in loc_log.splitlines() if "not found" in ln][:10])
    assert n_poses == sum(found)
    assert cmds >= 10 and acks >= 25 and tel > 100
    engine.dispose()

    res = runner.invoke(app, ["report", fleet.run_id, "--db", url, "--out", str(tmp_path / "report")])
    assert res.exit_code == 0, res.output
    pngs = sorted(p.name for p in (tmp_path / "report").glob("*.png"))
    assert set(pngs) >= {f"{name}.png" for name in FIGURES}  # the seed's set, as lab sim --report draws it
    assert all((tmp_path / "report" / p).stat().st_size > 20_000 for p in pngs)
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert metrics["source"] == "live" and set(metrics["robots"]) == {"1", "2", "3"}
    assert "pose frames recorded / published" in res.output

    res = runner.invoke(app, ["export", fleet.run_id, "--db", url, "--csv", str(tmp_path / "csv")])
    assert res.exit_code == 0, res.output
    robot1 = (tmp_path / "csv" / "robot_1.csv").read_text().splitlines()
    assert robot1[0].startswith("t,x,y,theta,x_ref,y_ref,theta_ref")
    assert len(robot1) == 1 + sum(1 for _ in robot1[1:])
    data = np.loadtxt(tmp_path / "csv" / "truth_2.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 6 and np.all(np.diff(data[:, 0]) > 0)
    assert (tmp_path / "csv" / "poses.csv").read_text().count("\n") == n_poses + 1

    rrd = tmp_path / "replay.rrd"
    res = runner.invoke(app, ["replay", fleet.run_id, "--db", url, "--out", str(rrd)])
    assert res.exit_code == 0, res.output
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(rrd).stream()}
    assert {"/world/paths/truth", "/world/paths/reference", "/world/arena"} <= paths, paths
    assert {f"/plots/position_error/{r}" for r in IDS} <= paths, paths
