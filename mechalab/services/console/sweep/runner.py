"""One run of a sweep, on whichever worker it lands: the scenario run as ``lab sim`` runs it (or,
``mode: live``, as ``lab chaos`` runs it on a fleet of its own), and its figures as one row.

A run that raises, or outlasts its time limit, is a row with its status (``failed``, ``timeout``)
and error, never the end of the sweep. The row depends only on the run (its scenario, parameters,
seed, mode): no wall time is in it.
"""

from __future__ import annotations

import fnmatch
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from mechalab.services.console.sweep.spec import Run

__all__ = ["METRICS", "RunTimeoutError", "failed_row", "pose_loss_nominal", "run_one"]

CONVERGED_M = 0.02  # [m] converged: every robot's position error stays below this to the end (lab sim's rule)
POSE_KEY = "lab/lab/poses"  # the pose frames' key (fleet "lab"), what the rules of a sweep's faults are matched to

# the row's figures and their kinds (Parquet's schema; a failed run's are empty)
METRICS: dict[str, str] = {
    "robots": "int", "laws": "str",  # the laws the robots ran (the grid's "controller" is a column of its own)
    "converged": "bool", "converged_robots": "int", "converge_time_s": "float",
    "collisions": "int", "collision_free": "bool", "ok": "bool",
    "min_robot_distance_m": "float", "min_obstacle_clearance_m": "float",
    "rms_position_error_m": "float", "final_position_error_m": "float", "max_position_error_m": "float",
    "stale_entered": "int", "controller_stopped": "int",
    "pose_loss_model": "str", "pose_loss_nominal": "float", "pose_loss_measured": "float",
}


class RunTimeoutError(Exception):
    """The run outlasted its time limit."""


def run_one(run: Run) -> dict[str, Any]:
    """The row of ``run`` (what a Dask worker computes)."""
    try:
        figures = _sim(run) if run.mode == "sim" else _live(run)
        return {**identity(run), "status": "ok", "error": None, **figures}
    except RunTimeoutError as exc:
        return failed_row(run, "timeout", str(exc))
    except Exception as exc:  # a run's failure is its row
        return failed_row(run, "failed", f"{type(exc).__name__}: {exc}"[:2000])


def identity(run: Run) -> dict[str, Any]:
    return {"run_key": run.key, "scenario": str(run.scenario.get("name", "")), "mode": run.mode, "seed": run.seed,
            "params": dict(run.params)}


def failed_row(run: Run, status: str, error: str) -> dict[str, Any]:
    row = {**identity(run), "status": status, "error": error}
    row.update({k: None for k in METRICS})
    model, nominal = pose_loss_nominal(run.scenario)
    row.update(pose_loss_model=model, pose_loss_nominal=nominal)
    return row


def _sim(run: Run) -> dict[str, Any]:
    from mechalab.protocol.scenario import parse_scenario
    from mechalab.services.console.sim import run_scenario

    sc = parse_scenario(run.scenario, f"run {run.key}", Path(run.base))
    deadline = time.monotonic() + run.timeout

    def progress(t: float) -> None:  # called every simulated second
        if time.monotonic() > deadline:
            raise RunTimeoutError(f"more than {run.timeout:g} s of wall time (at {t:.0f} s of the run)")

    result = run_scenario(sc, seed=run.seed, duration=run.duration, progress=progress)
    m = result.metrics
    states = np.array(result.trace.states)  # (T, N) state names at the camera's instants
    stale = int(((states[1:] == "STALE") & (states[:-1] != "STALE")).sum())
    pf = m.get("pose_faults") or {}
    lost = pf.get("packets", 0) - pf.get("delivered", 0) + pf.get("crc_rejected", 0)
    measured = lost / pf["packets"] if pf.get("packets") else float("nan")
    return _figures(run, result.record, m["evaluation"], stale, len(m.get("controller_stopped", {})), measured)


def _live(run: Run) -> dict[str, Any]:
    """``lab chaos`` on a fleet of its own (free ports, its own run id), the scenario's faults on every
    service, no Rerun; the same figures from the recorder's database."""
    import io
    import tempfile

    import yaml
    from rich.console import Console as RichConsole

    from mechalab.protocol.scenario import parse_scenario
    from mechalab.services.console import db
    from mechalab.services.console.analysis import load_run
    from mechalab.services.console.demo import ROBOT_FLEET, DemoOptions, run_live
    from mechalab.services.console.fleet_run import fleet_record
    from mechalab.services.robot_agent.record import evaluate

    base = Path(run.base)
    sc = parse_scenario(run.scenario, f"run {run.key}", base)
    with tempfile.TemporaryDirectory(prefix=f"sweep-{run.key}-") as tmp:
        path = Path(tmp) / f"{sc.name}.yaml"
        data = dict(run.scenario)
        data["import_path"] = [str((base / d).resolve()) for d in data.get("import_path", [])] + [str(base)]
        path.write_text(yaml.safe_dump(data))
        duration = run.duration or sc.duration
        settle = min(10.0, duration / 2)  # lab sim's evaluation window
        out = RichConsole(file=io.StringIO(), width=160)
        opts = DemoOptions(duration=duration, scenario=path, rerun="off", recordings=Path(tmp), live=False,
                           faults=yaml.safe_dump(sc.faults) if sc.faults else "", only=ROBOT_FLEET, settle=settle)
        res = run_live(opts, sc, out)
        if res.summary is None:
            raise RuntimeError(f"the live run did not complete: {out.file.getvalue()[-500:]}")  # type: ignore[attr-defined]
        engine = db.connect(res.db_url, create=False)
        try:
            rec = fleet_record(engine, load_run(engine, res.run_id)).window(0.0, duration)
        finally:
            engine.dispose()
        summary = res.summary
        stale = sum(int(m.get("entered", {}).get("STALE", 0)) for m in summary["robots"].values())
        c = summary.get("counters", {})
        packets = sum(v for k, v in c.items() if k.startswith("poses.fault.packets"))
        delivered = sum(v for k, v in c.items() if k.startswith("poses.fault.delivered"))
        measured = (packets - delivered) / packets if packets else float("nan")
        return _figures(run, rec, evaluate(rec, settle=settle), stale, 0, measured)


def _figures(run: Run, rec: Any, ev: dict[str, Any], stale: int, stopped: int, measured: float) -> dict[str, Any]:
    """The row's figures from the run's record (ground truth against the nominal reference) and its
    evaluation — the same for a run offline and live."""
    e = np.linalg.norm(rec.truth[:, :, :2] - rec.ref[:, :, :2], axis=2)  # (T, N)
    times = []
    for k in range(e.shape[1]):
        above = np.flatnonzero(~(e[:, k] < CONVERGED_M))
        if above.size == 0:
            times.append(0.0)
        elif above[-1] == e.shape[0] - 1:
            times.append(None)  # not below the threshold at the end
        else:
            times.append(float(rec.t[above[-1] + 1]))
    robots = list(ev["robots"].values())
    conv = [t for t in times if t is not None]
    converged = len(conv) == len(times)
    collisions = int(ev["collisions"])

    def worst(name: str) -> float:
        vals = [r[name] for r in robots if r.get(name) is not None]
        return float(max(vals)) if vals else float("nan")

    model, nominal = pose_loss_nominal(run.scenario)
    return {
        "robots": len(times), "laws": ",".join(sorted(set(rec.controllers))),
        "converged": converged, "converged_robots": len(conv),
        "converge_time_s": max(conv) if converged else float("nan"),
        "collisions": collisions, "collision_free": collisions == 0, "ok": converged and collisions == 0,
        "min_robot_distance_m": _num(ev["min_robot_distance_m"]),
        "min_obstacle_clearance_m": _num(ev["min_obstacle_clearance_m"]),
        "rms_position_error_m": worst("rms_position_error_m"),
        "final_position_error_m": worst("final_position_error_m"),
        "max_position_error_m": worst("max_position_error_m"),
        "stale_entered": stale, "controller_stopped": stopped,
        "pose_loss_model": model, "pose_loss_nominal": nominal, "pose_loss_measured": float(measured),
    }


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def pose_loss_nominal(scenario: dict[str, Any]) -> tuple[str, float]:
    """The fault model on the pose frames and its stationary loss rate, from the scenario's rules
    (what a robot's agent receives: rules on ``lab/*/poses`` for ``robot_agent.*``): a Bernoulli
    ``loss``, a Gilbert–Elliott ``gemodel`` (π_B (1−h) + π_G (1−k)), several combined as independent.
    The x axis of a robustness curve; ``("none", 0.0)`` without such a rule."""
    from mechalab.protocol.faults import FaultSpec
    from mechalab.protocol.faults.gilbert_elliott import GilbertElliott

    faults = scenario.get("faults")
    if not faults:
        return "none", 0.0
    import zenoh

    spec = FaultSpec.from_dict(faults, "faults")
    pose = zenoh.KeyExpr.autocanonize(POSE_KEY)
    models: list[str] = []
    keep = 1.0
    raw = faults.get("rules", []) if isinstance(faults, dict) else faults
    for rule, given in zip(spec.rules, raw, strict=True):  # the model is what the rule names, even at 0
        if rule.receiver and not any(fnmatch.fnmatchcase("robot_agent.1", p) for p in rule.receiver):
            continue
        if not zenoh.KeyExpr.autocanonize(rule.key).intersects(pose):
            continue
        if "loss" in given:
            models.append("bernoulli")
            keep *= 1.0 - rule.loss
        if rule.gemodel is not None:
            models.append("gilbert-elliott")
            keep *= 1.0 - GilbertElliott(*rule.gemodel).loss_rate
    name = "+".join(dict.fromkeys(models)) or "none"
    return name, 0.0 if math.isclose(keep, 1.0) else 1.0 - keep
