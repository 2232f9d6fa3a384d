"""A recorded live swarm run from the run's database: the agents' ``ManipulatorState`` rows as the
arrays ``lab sim`` of the swarm produces, so ``lab report`` draws the same seed 001 panels
(``swarm_figures``) for both — the swarm's counterpart of ``fleet_run``."""

from __future__ import annotations

import numpy as np


def recorded_swarm(engine, run: str, scenario: dict) -> tuple:  # noqa: ANN001
    """(t, X, U, L, distortion, params) of a live swarm run from the database: the agents'
    ``ManipulatorState`` rows (rig 'manip'), aligned on the swarm step, the steps every member
    reported; ``scenario`` is the run's scenario (YAML as stored)."""
    from sqlalchemy import select

    from mechalab.services.console import db
    from mechalab.services.manipulator.scenario import parse_manipulator_scenario
    from mechalab.services.manipulator.swarm import terms

    sc = parse_manipulator_scenario(scenario, f"run {run}")
    p = sc.params_()
    ids = [r.id for r in sc.robots]
    q = select(db.rig_states.c.state).where(db.rig_states.c.run == run, db.rig_states.c.rig == "manip")
    by_step: dict[int, dict[int, tuple[list[float], list[float]]]] = {}
    with engine.connect() as conn:
        for (st,) in conn.execute(q):
            k = round(st["t"] / sc.dt)
            by_step.setdefault(k, {})[st["robot"]] = (st["state"], st["control"])
    steps = sorted(k for k, v in by_step.items() if len(v) == len(ids))
    if not steps:
        raise ValueError(f"run {run} has no step every member of the swarm reported")
    X = np.array([[by_step[k][r][0] for r in ids] for k in steps], float)
    U = np.array([[by_step[k][r][1] for r in ids] for k in steps], float)
    from mechalab.services.manipulator.swarm import lyapunov

    L = np.array([float(lyapunov(x, p)) for x in X])
    dist = np.array([float(np.linalg.norm(x[1:, :2] - terms(x, p).P[1:], axis=1).max()) if len(ids) > 1 else 0.0
                     for x in X])
    return np.array(steps) * sc.dt, X, U, L, dist, p
