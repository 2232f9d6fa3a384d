"""Runs of the live fleet under faults, and what the run's database says about them.

A run is ``lab chaos`` in-process, built from its parts (:class:`~mechalab.services.console.demo.LiveRun`):
router, localizer, three robot agents, recorder as separate processes on loopback, the scenario ``faults_3_circle``,
a fault spec in every service's ``LAB_FAULTS``, timed actions (kill, restart, cut a link) during
the run.  Measurements come from the recorder's database: state transitions (events, stamped at
the control tick), ground truth, telemetry, heartbeats' counters; no figures are drawn (~2 s a
run; ``lab chaos`` and ``lab demo`` test theirs).
"""

from __future__ import annotations

import inspect
import io
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rich.console import Console as RichConsole
from sqlalchemy import Engine, select

from mechalab.protocol.scenario import load_scenario
from mechalab.services.console import db
from mechalab.services.console.analysis import Run, load_run
from mechalab.services.console.demo import (
    ROBOT_FLEET,
    Action,
    DemoOptions,
    DemoResult,
    LiveContext,
    LiveRun,
    Schedule,
    fleet_for,
    say_to,
    summarize_run,
)
from mechalab.services.console.launcher import Fleet
from mechalab.services.robot_agent.highlevel import HighLevel

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "faults_3_circle.yaml"
IDS = (1, 2, 3)
RESULTS = Path(__file__).resolve().parent / "results"  # measured figures, one JSON per test (git-ignored)
STALE_LIMIT_S = inspect.signature(HighLevel).parameters["stale_after"].default  # [s] 0.18
POSE_PERIOD_S = 1 / 25  # [s] the camera's frame period


@dataclass
class ChaosRun:
    result: DemoResult
    output: str
    engine: Engine
    run: Run

    @property
    def summary(self) -> dict[str, Any]:
        assert self.result.summary is not None, self.output[-3000:]
        return self.result.summary

    def transitions(self) -> list[tuple[float, int, str, str]]:
        """(lab time, robot, old state, new state), in time order."""
        ev = db.events
        with self.engine.connect() as conn:
            rows = conn.execute(select(ev.c.fields).where(ev.c.run == self.run.run, ev.c.text.like("robot %: % -> %"))
                                .order_by(ev.c.stamp)).all()
        return [(float(f["t"]), int(f["robot"]), str(f["old"]), str(f["new"])) for (f,) in rows]

    def entered(self, robot: int, state: str, after: float = -np.inf) -> float | None:
        """Lab time ``robot`` first entered ``state`` at or after ``after``."""
        for t, r, _old, new in self.transitions():
            if r == robot and new == state and t >= after:
                return t
        return None

    def stale_entries(self, robot: int, after: float = -np.inf) -> list[float]:
        """Lab times ``robot`` entered STALE at or after ``after``."""
        return [t for t, r, _old, new in self.transitions() if r == robot and new == "STALE" and t >= after]

    def unexplained_stale(self, robot: int, after: float = -np.inf) -> list[tuple[float, float]]:
        """STALE entries of ``robot`` (lab time, the stall reported around it in s) that no stall
        of the machine accounts for. A robot must stop when its poses are older than the stale
        limit; the machine holding the poses back that long -- the robot's own process or the
        localizer stalled past the limit less a pose period (the freshest pose is up to one old
        at a punctual tick) -- is the safe stop working, not a fault of what a test did. The
        heartbeats report a stall (``late_max_ms``) within the second after it."""
        out = []
        for t in self.stale_entries(robot, after):
            held = max(self.loop_lag_s("robot_agent", (str(robot),), t - 0.5, t + 1.5),
                       self.loop_lag_s("localizer", ("0",), t - 0.5, t + 1.5))
            if held < STALE_LIMIT_S - POSE_PERIOD_S:
                out.append((t, held))
        return out

    def spells(self, robot: int, state: str, after: float = -np.inf) -> list[float]:
        """Durations (s) of each stay of ``robot`` in ``state`` that began at or after ``after``;
        a stay still open at the end of the run counts up to the last transition seen."""
        out: list[float] = []
        began: float | None = None
        trans = [tr for tr in self.transitions() if tr[1] == robot]
        for t, _r, old, new in trans:
            if new == state and t >= after:
                began = t
            elif old == state and began is not None:
                out.append(t - began)
                began = None
        if began is not None:
            out.append(trans[-1][0] - began)
        return out

    def stopped_at(self, robot: int, after: float, speed: float = 0.01) -> float | None:
        """First ground-truth time at or after ``after`` when ``robot`` moves slower than ``speed``
        (linear, m/s) and turns slower than 10 speed (rad/s)."""
        s = self.run.robots[robot]
        ok = (s.truth_t >= after) & (np.abs(s.truth_vel[:, 0]) < speed) & (np.abs(s.truth_vel[:, 1]) < 10 * speed)
        idx = np.flatnonzero(ok)
        return float(s.truth_t[idx[0]]) if idx.size else None

    def counters(self) -> dict[str, int]:
        return dict(self.summary["counters"])

    def instance_counters(self, service: str, instance: str) -> dict[str, int]:
        """The last heartbeat counters of one service instance (e.g. ``robot_agent``, ``"2"``)."""
        st = db.service_stats
        with self.engine.connect() as conn:
            row = conn.execute(select(st.c.counters).where(st.c.run == self.run.run, st.c.service == service,
                                                           st.c.instance == instance)
                               .order_by(st.c.stamp.desc())).first()
        return dict(row[0]) if row else {}

    def loop_lag_s(self, service: str, instances: tuple[str, ...], after: float, until: float = np.inf) -> float:
        """The longest any loop of these service instances went past a due time without running
        (``late_max_ms`` of the heartbeats stamped in lab time [``after``, ``until``]), in s: how
        long the machine stalled them, which no controller can act through."""
        st = db.service_stats
        with self.engine.connect() as conn:
            rows = conn.execute(select(st.c.loops).where(st.c.run == self.run.run, st.c.service == service,
                                                         st.c.instance.in_(instances), st.c.stamp >= after,
                                                         st.c.stamp <= until)).all()
        return max((float(lp.get("late_max_ms", 0.0)) for (loops,) in rows for lp in loops or []), default=0.0) / 1e3

    def action_time(self, name: str) -> float:
        """Lab time of the first action whose name starts with ``name``."""
        for t, what in self.result.log:
            if what.startswith(name):
                return t
        raise KeyError(name)


def heartbeat_after(ctx: LiveContext, service: str, instances: list[str], t_lab: float,
                    timeout: float = 3.0) -> dict[str, dict[str, int]]:
    """The counters of the first heartbeat of each instance stamped after lab time ``t_lab``."""
    deadline = time.monotonic() + timeout
    got: dict[str, dict[str, int]] = {}
    version = 0
    while len(got) < len(instances) and time.monotonic() < deadline:
        for env in ctx.monitor.stats.latest_per_key().values():
            b = env.body
            if b.service == service and b.instance in instances and env.stamp > t_lab and b.instance not in got:
                got[b.instance] = dict(b.counters)
        version = ctx.monitor.stats.wait_newer(version, 0.2)
    assert len(got) == len(instances), f"no heartbeat after {t_lab} from {set(instances) - set(got)}"
    return got


def chaos(tmp_path: Path, faults: dict[str, Any] | None = None, duration: float = 12.0,
          actions: list[Action] | None = None, after_start: Callable[[Fleet], None] | None = None,
          **kw: Any) -> ChaosRun:
    """``lab chaos``'s run built from its parts, with what a test does to it: ``after_start``
    once the fleet is live (e.g. a robot agent on another host), ``actions`` on their schedule;
    no figures (the database is what is measured)."""
    out = RichConsole(file=io.StringIO(), width=160, force_terminal=False)
    opts = DemoOptions(duration=duration, scenario=kw.pop("scenario", SCENARIO), port=kw.pop("port", 0), rerun="off",
                       recordings=tmp_path, live=False, settle=kw.pop("settle", 4.0),
                       faults=yaml.safe_dump(faults) if faults else "", camera=kw.pop("camera", "ideal"),
                       only=kw.pop("only", ROBOT_FLEET), **kw)
    sc = load_scenario(opts.scenario)
    fleet = fleet_for(opts, sc, say_to(out))
    res = DemoResult(code=1, run_id=fleet.run_id)
    with LiveRun(opts, sc, fleet, out, res) as run:
        run.start()
        if after_start is not None:
            after_start(fleet)
        ctx = run.send_task()
        run.watch(opts.duration, Schedule(list(actions or []), ctx, run.say))
        run.estop()
    res = summarize_run(opts, fleet, out, res, figures=False)
    text = out.file.getvalue()  # type: ignore[attr-defined]
    assert res.db_url, text[-3000:]
    engine = db.connect(res.db_url, create=False)
    return ChaosRun(res, text, engine, load_run(engine, res.run_id))


def report(name: str, figures: dict[str, Any]) -> None:
    """Keep the measured figures of a test (printed with ``-s``, and written to tests/faults/results)."""
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(figures, indent=1, default=float))
    print(f"\n[{name}] " + json.dumps(figures, default=float))
