"""A recorded live fleet run as a :class:`~mechalab.services.robot_agent.record.FleetRecord`: the same arrays
``lab sim`` produces, from the run's database, so that ``lab report`` draws the same figures and
``lab compare`` computes the same metrics for both.

On a 10 Hz grid (the telemetry rate) over the span every robot reported: ground truth (50 Hz)
interpolated, the telemetry's followed reference, controls and APF flag held from the last sample;
the nominal reference evaluated from the scenario the run stored and the ``t0`` of its task
command; time counted from the reference's start.  Gains and limits are the scenario's (a
``lab params`` change during the run is not replayed here).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import Engine, select

from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.gains import CONTROLLER_GAINS, GAINS, LIMITS, defaults
from mechalab.protocol.scenario import Scenario, parse_scenario
from mechalab.services.console import db
from mechalab.services.console.analysis import Run
from mechalab.services.robot_agent.record import FleetRecord
from mechalab.services.robot_agent.references import make_reference

__all__ = ["GRID_DT", "fleet_record", "task_start"]

GRID_DT = 0.1  # [s] the telemetry period
MOVING = ("trajectory", "formation", "setpoint")


def task_start(engine: Engine, run: str) -> float | None:
    """Lab time at which the first moving task's reference starts (its ``t0``), from the commands."""
    c = db.commands
    with engine.connect() as conn:
        for (body,) in conn.execute(select(c.c.body).where(c.c.run == run, c.c.action == "task").order_by(c.c.stamp)):
            task = (body or {}).get("task") or {}
            ref = task.get("reference")
            if task.get("mode") in MOVING and ref:
                return float(ref.get("t0", 0.0))
    return None


def _hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The last sample at or before each ``t`` (the first one before it starts)."""
    idx = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 1)
    return values[idx]


def _per_robot(sc: Scenario) -> tuple[list[str], dict[str, np.ndarray], dict[str, np.ndarray]]:
    ctl = [r.controller_name for r in sc.robots]
    gains = _default_gains(ctl)
    for j, r in enumerate(sc.robots):
        for k, v in r.gains.items():
            gains[k][j] = v
    lim = {k: s.default for k, s in LIMITS.items()} | dict(sc.limits)
    return ctl, gains, {k: np.full(len(ctl), float(v)) for k, v in lim.items()}


def fleet_record(engine: Engine, run: Run) -> FleetRecord:
    """The :class:`FleetRecord` of a recorded fleet run.  With the run's scenario, the nominal
    reference is the scenario's from its task's ``t0``; a run without one (tasks sent by hand to
    ``lab up``) is evaluated against the reference the robots reported, time counted from its
    first moving task, with default gains and no obstacles."""
    sc: Scenario | None = None
    if run.scenario:
        try:
            sc = parse_scenario(run.scenario, f"run {run.run} scenario")
        except ScenarioError as exc:
            raise ConfigError(str(exc)) from None
    t0 = task_start(engine, run.run)
    if t0 is None:
        raise ConfigError(f"run {run.run} has no moving task (trajectory, formation or set-point) to evaluate")
    ids = [r.id for r in sc.robots] if sc is not None else sorted(run.robots)
    series = [run.robots.get(i) for i in ids]
    missing = [i for i, s in zip(ids, series, strict=True) if s is None or not s.t.size or not s.truth_t.size]
    if missing:
        raise ConfigError(f"run {run.run}: no telemetry or ground truth of robot(s) {missing}")
    start = t0 + (sc.start_time if sc is not None else 0.0)  # τ = 0 at the reference's start
    lo = max(max(s.t[0], s.truth_t[0]) for s in series if s is not None)
    hi = min(min(s.t[-1], s.truth_t[-1]) for s in series if s is not None)
    if hi - lo < 2 * GRID_DT:
        raise ConfigError(f"run {run.run}: the robots' records overlap for {max(hi - lo, 0):.2f} s only")
    k0 = np.ceil((lo - start) / GRID_DT)
    tau = (k0 + np.arange(int(np.floor((hi - start) / GRID_DT) - k0) + 1)) * GRID_DT
    lab_t = tau + start
    n, T = len(ids), tau.size
    truth, followed, u, u_raw, vel = (np.zeros((T, n, 3)), np.zeros((T, n, 3)), np.zeros((T, n, 2)),
                                      np.zeros((T, n, 2)), np.zeros((T, n, 2)))
    apf, running = np.zeros((T, n), bool), np.zeros((T, n), bool)
    raw_cols = _raw_controls(engine, run.run)
    for k, s in enumerate(series):
        assert s is not None
        truth[:, k] = s.truth_at(lab_t)
        vel[:, k] = np.column_stack([np.interp(lab_t, s.truth_t, s.truth_vel[:, j]) for j in range(2)])
        followed[:, k] = _hold(s.t, s.reference, lab_t)
        u[:, k] = _hold(s.t, s.u, lab_t)
        extra = raw_cols.get(ids[k])
        if extra is not None:
            u_raw[:, k] = _hold(extra[0], extra[1][:, :2], lab_t)
            apf[:, k] = _hold(extra[0], extra[1][:, 2], lab_t) > 0.5
        else:
            u_raw[:, k] = u[:, k]
        ok = np.array([m in MOVING and st == "RUN" for m, st in zip(s.mode, s.state, strict=True)])
        running[:, k] = _hold(s.t, ok, lab_t)
    if sc is None:  # the reported reference is all there is
        ctl = [s.controller for s in series if s is not None]
        gains = _default_gains(ctl)
        limits = {k: np.full(n, s.default) for k, s in LIMITS.items()}
        return FleetRecord(f"run {run.run}", "live", ids, tau, truth, followed.copy(), followed, u, u_raw, vel, apf,
                           running, ctl, gains, limits, run.obstacles, run.arena)
    ref = nominal_reference(sc, tau)
    followed = np.where(running[:, :, None], followed, ref)
    ctl, gains, limits = _per_robot(sc)
    obstacles = np.array([[*o.center, o.radius] for o in sc.obstacles]).reshape(-1, 3)
    return FleetRecord(sc.name, "live", ids, tau, truth, ref, followed, u, u_raw, vel, apf, running, ctl, gains,
                       limits, obstacles, list(sc.arena), sc.reference.kind == "setpoint")


def _default_gains(controllers: list[str]) -> dict[str, np.ndarray]:
    table = [{n: g.default for n, g in GAINS.items()} | (defaults(c) if c in CONTROLLER_GAINS else {})
             for c in controllers]  # a user's law: the built-ins' defaults stand in (figures only)
    return {k: np.array([g[k] for g in table]) for k in GAINS}


def nominal_reference(sc: Scenario, tau: np.ndarray) -> np.ndarray:
    """(T, N, 3) the scenario's reference at τ seconds after its start (θ: NaN where it stands still)."""
    ids = [r.id for r in sc.robots]
    refs = make_reference(sc.reference.kind, sc.reference.params)
    if sc.reference.kind == "setpoint":
        offs = np.array([sc.reference.targets[i] for i in ids], float)
    else:
        offs = np.array([sc.offset(i) for i in ids], float)
    q, dq, _, _ = refs.evaluate(tau + sc.start_time)
    th = np.where(np.sum(dq**2, axis=1) > 1e-12, np.arctan2(dq[:, 1], dq[:, 0]), np.nan)
    out = np.empty((tau.size, len(ids), 3))
    out[:, :, :2] = q[:, None, :] + offs[None, :, :]
    out[:, :, 2] = th[:, None]
    return out


def _raw_controls(engine: Engine, run: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per robot: telemetry stamps and (u_v_raw, u_w_raw, apf) where the run recorded them."""
    t = db.telemetry
    out: dict[int, Any] = {}
    with engine.connect() as conn:
        rows = conn.execute(select(t.c.robot, t.c.stamp, t.c.u_v_raw, t.c.u_w_raw, t.c.apf)
                            .where(t.c.run == run).order_by(t.c.robot, t.c.stamp)).all()
    for r in rows:
        if r.u_v_raw is None:
            continue
        out.setdefault(r.robot, ([], []))
        out[r.robot][0].append(r.stamp)
        out[r.robot][1].append((r.u_v_raw, r.u_w_raw, r.apf or 0.0))
    return {rid: (np.array(ts), np.array(vs)) for rid, (ts, vs) in out.items()}
