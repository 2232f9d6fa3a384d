"""``lab sweep``: the grid checked before any run, the runs on Dask (a LocalCluster, and a scheduler
and workers started as processes of their own), deterministic rows, resumable, failures as rows,
the figures."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from typer.testing import CliRunner

from mechalab.protocol.errors import ConfigError
from mechalab.services.console.cli import app
from mechalab.services.console.launcher import free_port
from mechalab.services.console.sweep.engine import cluster, run_sweep
from mechalab.services.console.sweep.report import robustness, spread, wilson
from mechalab.services.console.sweep.runner import pose_loss_nominal, run_one
from mechalab.services.console.sweep.spec import SweepSpec, apply_param, parse_grid, parse_seeds

runner = CliRunner()


@pytest.fixture(scope="module")
def one_worker() -> Iterator[str]:
    """A local cluster of one worker for the module's sweeps (its address: started once)."""
    with cluster(workers=1) as client:
        yield str(client.scheduler.address)


@pytest.fixture(scope="module")
def two_workers() -> Iterator[str]:
    with cluster(workers=2) as client:
        yield str(client.scheduler.address)
SCENARIO = {
    "name": "sweep_t", "duration": 4.0, "seed": 0, "camera": "noisy", "plant": "kinematic",
    "robots": [{"id": 1, "pose": [-0.6, 0.0, 0.0], "controller": "vfo_apf"},
               {"id": 2, "pose": [0.6, 0.0, 3.14], "controller": "vfo_apf"}],
    "reference": {"kind": "setpoint", "targets": {1: [0.6, 0.3], 2: [-0.6, -0.3]}},
    "faults": {"rules": [{"key": "lab/*/poses", "loss": 0.0}]},
}


def _scenario(tmp_path: Path, **over: object) -> Path:
    path = tmp_path / "sweep_t.yaml"
    path.write_text(yaml.safe_dump({**SCENARIO, **over}))
    return path


def _rows(path: Path) -> list[dict[str, object]]:
    return pq.read_table(path).to_pylist()


def _same(a: list[dict[str, object]], b: list[dict[str, object]]) -> bool:
    """Equal rows (NaN equal to NaN)."""
    def norm(r: dict[str, object]) -> dict[str, object]:
        return {k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
    return [norm(r) for r in a] == [norm(r) for r in b]


@pytest.mark.parametrize(("grid", "seeds", "message"), [
    (["zeta=1,2"], "0", "unknown key (zeta is not in the scenario)"),
    (["faults.rules[3].loss=0.1"], "0", "unknown key (faults.rules[3] is not in the scenario)"),
    (["kp=0.5,99"], "0", "kp=99"),
    (["kp="], "0", "--grid kp: no values"),
    (["kp"], "0", "expected KEY=V1,V2"),
    (["kp=1,1"], "0", "a value repeats"),
    (["kp=1", "kp=2"], "0", "given twice"),
    (["faults.rules[0].loss=10%,150%"], "0", "outside [0, 1]"),
    (["controller=vfo_apf,warp"], "0", "warp"),
    (["kp=1"], "5-2", "--seeds 5-2: the range ends before it starts"),
    (["kp=1"], "x", "is not N or A-B"),
    (["seed=1,2"], "0", "the seeds are --seeds"),
])
def test_bad_input_is_refused_before_any_run(tmp_path: Path, grid: list[str], seeds: str, message: str) -> None:
    path = _scenario(tmp_path)
    out = tmp_path / "out"
    args = ["sweep", str(path), "--seeds", seeds, "--out", str(out), "--quiet"]
    for g in grid:
        args += ["--grid", g]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert message in " ".join(res.output.split()), res.output
    assert not out.exists()  # nothing ran, nothing was written


def test_an_unreachable_scheduler_is_refused_before_any_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(_scenario(tmp_path)), "--grid", "kp=1", "--out", str(out), "--quiet",
                              "--scheduler", f"tcp://127.0.0.1:{free_port()}"])
    assert res.exit_code == 2, res.output
    assert "unreachable" in res.output and not out.exists()


def test_grid_keys_reach_what_they_name() -> None:
    data = yaml.safe_load(yaml.safe_dump(SCENARIO))
    apply_param(data, "controller", "vfo_dyn")
    apply_param(data, "kp", 2.0)
    apply_param(data, "w_max", 3.0)
    apply_param(data, "faults.rules[0].loss", 0.3)
    apply_param(data, "robots[1].pose[0]", 0.7)
    assert [r["controller"] for r in data["robots"]] == ["vfo_dyn", "vfo_dyn"]
    assert [r["gains"]["kp"] for r in data["robots"]] == [2.0, 2.0]
    assert data["limits"] == {"w_max": 3.0} and data["faults"]["rules"][0]["loss"] == 0.3
    assert data["robots"][1]["pose"] == [0.7, 0.0, 3.14]
    assert parse_grid(["loss=0%,10%,2.5"])[0].values == (0.0, 0.1, 2.5)
    assert parse_seeds("0-3,7") == (0, 1, 2, 3, 7)
    with pytest.raises(ConfigError, match="no robot's law has the gain 'k2'"):
        apply_param(data, "k2", 1.0)  # vfo_dyn has no k2 (do's)


def test_the_nominal_loss_of_the_fault_models() -> None:
    assert pose_loss_nominal({}) == ("none", 0.0)
    assert pose_loss_nominal({"faults": {"rules": [{"key": "lab/*/poses", "loss": 0.0}]}}) == ("bernoulli", 0.0)
    model, rate = pose_loss_nominal({"faults": {"rules": [{"key": "lab/*/poses", "gemodel": {"p": 0.05, "r": 0.2}}]}})
    assert model == "gilbert-elliott" and rate == pytest.approx(0.05 / 0.25)  # π_B with 1-h = 1, 1-k = 0
    model, rate = pose_loss_nominal({"faults": {"rules": [{"key": "lab/*/commands/**", "loss": 0.5}]}})
    assert (model, rate) == ("none", 0.0)  # not the pose frames


def test_a_sweep_is_deterministic_on_one_worker_and_two_and_resumes(tmp_path: Path, one_worker: str,
                                                                    two_workers: str) -> None:
    """The same sweep twice, on 1 and on 2 local workers: the same rows; run again it runs nothing;
    given one more seed it runs only that seed's runs; each row is what run_one gives in-process."""
    spec = SweepSpec.build(_scenario(tmp_path), ["kp=0.5,2", "faults.rules[0].loss=0%,40%"], "0-1")
    one = run_sweep(spec, tmp_path / "one", scheduler=one_worker)
    two = run_sweep(spec, tmp_path / "two", scheduler=two_workers)
    assert (one.total, one.ran, one.skipped, one.failed, two.ran, two.workers) == (8, 8, 0, 0, 8, 2)
    a, b = _rows(one.results), _rows(two.results)
    assert len(a) == 8 and _same(a, b)
    assert {r["seed"] for r in a} == {0, 1} and {r["kp"] for r in a} == {0.5, 2.0}
    lossy = [r for r in a if r["faults.rules[0].loss"] == 0.4]
    frames = 4.0 * 25 * 2  # each of two robots' copy of every frame of the 4 s run
    tol = 5 * math.sqrt(0.4 * 0.6 / frames)  # 5 sigma of a binomial fraction (the realization is seeded)
    assert all(abs(r["pose_loss_measured"] - 0.4) < tol and r["pose_loss_nominal"] == 0.4 for r in lossy)
    assert all(r["pose_loss_measured"] == 0.0 for r in a if r["faults.rules[0].loss"] == 0.0)
    # the seed matters (noisy camera, the faults' realization): seeds 0 and 1 differ
    assert a[0]["final_position_error_m"] != a[1]["final_position_error_m"]
    # in-process, the same row
    direct = run_one(spec.runs()[3])
    assert {k: direct[k] for k in ("run_key", "final_position_error_m", "pose_loss_measured")} == \
        {k: a[3][k] for k in ("run_key", "final_position_error_m", "pose_loss_measured")}
    again = run_sweep(spec, tmp_path / "one", scheduler=one_worker)
    assert (again.ran, again.skipped) == (0, 8) and _same(_rows(again.results), a)
    more = run_sweep(SweepSpec.build(_scenario(tmp_path), ["kp=0.5,2", "faults.rules[0].loss=0%,40%"], "0-2"),
                     tmp_path / "one", scheduler=one_worker)
    assert (more.ran, more.skipped, more.total) == (4, 8, 12)


BAD_LAW = """
from dataclasses import dataclass


@dataclass(frozen=True)
class InitRaises:
    def init(self, p):
        raise RuntimeError("no state for you")

    def step(self, state, obs, ref, dt):
        raise AssertionError("never stepped")
"""


def test_a_run_that_fails_or_times_out_is_a_row_and_the_sweep_goes_on(tmp_path: Path, one_worker: str) -> None:
    """A law whose init raises (the robots refuse the task: the run fails) beside a built-in; then
    every run of an hour's scenario against a half-second limit (an hour of simulation takes
    tens of seconds: the limit always comes first)."""
    (tmp_path / "badlaw.py").write_text(BAD_LAW)
    spec = SweepSpec.build(_scenario(tmp_path), ["controller=vfo,badlaw:InitRaises"], "0")
    rows = _rows(run_sweep(spec, tmp_path / "f", scheduler=one_worker).results)
    assert [r["status"] for r in rows] == ["ok", "failed"], rows
    assert "InitRaises.init raised RuntimeError: no state for you" in str(rows[1]["error"])
    spec = SweepSpec.build(_scenario(tmp_path, duration=3600.0), ["kp=1,2"], "0", timeout=0.5)
    res = run_sweep(spec, tmp_path / "o", scheduler=one_worker)
    rows = _rows(res.results)
    assert [r["status"] for r in rows] == ["timeout", "timeout"] and res.failed == 2
    assert "more than 0.5 s of wall time" in str(rows[0]["error"])
    assert rows[0]["final_position_error_m"] is None or math.isnan(rows[0]["final_position_error_m"])
    assert run_sweep(spec, tmp_path / "o", scheduler=one_worker).ran == 0  # done is done, a failed row too
    assert run_sweep(spec, tmp_path / "o", scheduler=one_worker, retry_failed=True).ran == 2  # unless asked


def test_the_report_draws_spread_and_robustness(tmp_path: Path) -> None:
    s = spread([1.0, 2.0, 3.0, 4.0, float("nan")])
    assert (s["median"], s["q1"], s["q3"], s["worst"], s["n"]) == (2.5, 1.75, 3.25, 4.0, 4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)  # the textbook interval of 5/10
    rows = [{"controller": c, "pose_loss_nominal": x, "pose_loss_model": "bernoulli", "status": "ok",
             "ok": k < n_ok, "axes": ["controller"]}
            for c, x, n_ok in (("vfo_apf", 0.0, 4), ("vfo_apf", 0.3, 3), ("do", 0.0, 4), ("do", 0.3, 1))
            for k in range(4)]
    curves = robustness(rows)
    assert [p["fraction"] for p in curves["vfo_apf"]] == [1.0, 0.75]
    assert [p["fraction"] for p in curves["do"]] == [1.0, 0.25]
    res = runner.invoke(app, ["sweep", str(_scenario(tmp_path)), "--grid", "faults.rules[0].loss=0%,50%",
                              "--grid", "controller=vfo,vfo_apf", "--seeds", "0-1", "--workers", "1",
                              "--out", str(tmp_path / "s"), "--report", "--quiet"])
    assert res.exit_code == 0, res.output
    report = tmp_path / "s" / "report"
    assert {"vs_faults_rules_0__loss.png", "robustness.png", "report.json"} <= {f.name for f in report.iterdir()}
    res = runner.invoke(app, ["sweep-report", str(tmp_path / "s" / "results.parquet"), "--out", str(tmp_path / "r")])
    assert res.exit_code == 0 and (tmp_path / "r" / "robustness.png").is_file(), res.output


@pytest.mark.timeout(300)
def test_a_sweep_runs_on_a_dask_scheduler_and_workers_of_their_own(tmp_path: Path) -> None:
    """``dask scheduler`` and ``dask worker`` as processes of their own on loopback: the rows are
    those of the local cluster."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", "127.0.0.1:0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                       "--nworkers", "2", "--nthreads", "1", "--dashboard-address", "127.0.0.1:0",
                                       "--host", "127.0.0.1"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        spec = SweepSpec.build(_scenario(tmp_path), ["kp=0.5,2"], "0-1")
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)  # the workers joined: the condition, not a sleep
        remote = run_sweep(spec, tmp_path / "remote", scheduler=address)
        local = run_sweep(spec, tmp_path / "local", workers=1)
        assert remote.workers == 2 and remote.ran == 4
        assert _same(_rows(remote.results), _rows(local.results))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.live
@pytest.mark.timeout(240)
def test_a_live_sweep_runs_lab_chaos_on_a_fleet_of_its_own(tmp_path: Path) -> None:
    """``--mode live``: each run the live fleet (router, localizer, robots, recorder as processes,
    the scenario's faults on every service), its row from the recorder's database — the same
    figures as offline, within what the live timing changes."""
    path = _scenario(tmp_path, duration=8.0, camera="ideal", faults={"rules": [{"key": "lab/*/poses", "loss": 0.2}]})
    spec = SweepSpec.build(path, ["kp=1"], "0", mode="live")
    res = run_sweep(spec, tmp_path / "live", workers=1)
    (row,) = _rows(res.results)
    assert row["status"] == "ok", row["error"]
    assert row["robots"] == 2 and row["collisions"] == 0 and row["min_robot_distance_m"] > 0.17
    assert row["pose_loss_nominal"] == pytest.approx(0.2)
    offline = run_one(SweepSpec.build(path, ["kp=1"], "0").runs()[0])
    # the same task live and offline, judged by the same rule: both converge (offline at ~5 s of
    # the 8: the live fleet has 3 s more for a loaded machine's stale stops)
    assert row["converged"] and offline["converged"], (row, offline)
    frames = 8.0 * 25 * 2  # the two robots' copies of the frames of the run
    assert abs(row["pose_loss_measured"] - 0.2) < 5 * math.sqrt(0.2 * 0.8 / frames), row  # 5 sigma, binomial
