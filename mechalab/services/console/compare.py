"""``lab compare SCENARIO``: the same scenario offline (``lab sim``) and on the live fleet (the
services as processes over Zenoh, the localizer's pixels with ``--camera rendered``), measured by
the same code (``mechalab.services.robot_agent.record.evaluate``) on the same window, so that what the
emulation adds — processes, the bus, real time, the real localizer — shows as a ratio.

Alignment: live, the console sends the scenario's task and its reference starts ``start_in``
seconds later; offline the run starts with the task and the reference is started ``start_in``
seconds late the same way (the scenario's ``start_time`` lowered by it), and both records are
counted from the reference's start.  Both are cut to [0, duration]; RMS is over [settle, duration]
against the nominal reference, where each robot ran its task.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console as RichConsole

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.scenario import Scenario, dump_scenario
from mechalab.services.console import db
from mechalab.services.console.analysis import load_run
from mechalab.services.console.demo import ROBOT_FLEET, Action, DemoOptions, run_live
from mechalab.services.console.fleet_run import fleet_record
from mechalab.services.console.sim import make_camera
from mechalab.services.robot_agent.record import FleetRecord, evaluate
from mechalab.services.robot_agent.sim import FleetSim

__all__ = ["Comparison", "compare"]

START_IN = 1.0  # [s] the reference starts this long after the task is sent (live and offline)


@dataclass
class Comparison:
    scenario: str
    camera: str
    link: str
    duration: float
    settle: float
    offline: dict[str, Any]
    live: dict[str, Any]
    run_id: str
    records: tuple[FleetRecord, FleetRecord]

    def summary(self) -> dict[str, Any]:
        """The JSON line: per robot both RMS and their ratio, least distances, the run."""
        robots = {}
        for rid, off in self.offline["robots"].items():
            liv = self.live["robots"].get(rid, {})
            o, v = off["rms_position_error_m"], liv.get("rms_position_error_m")
            robots[rid] = {"offline_rms_m": o, "live_rms_m": v, "ratio": (v / o) if o and v is not None else None,
                           "offline_min_distance_m": off["min_robot_distance_m"],
                           "live_min_distance_m": liv.get("min_robot_distance_m"),
                           "offline_final_m": off["final_position_error_m"],
                           "live_final_m": liv.get("final_position_error_m")}
        return {"scenario": self.scenario, "camera": self.camera, "link": self.link, "duration_s": self.duration,
                "settle_s": self.settle, "robots": robots, "run": self.run_id,
                "offline_min_robot_distance_m": self.offline["min_robot_distance_m"],
                "live_min_robot_distance_m": self.live["min_robot_distance_m"],
                "offline_collisions": self.offline["collisions"], "live_collisions": self.live["collisions"]}


def compare(sc: Scenario, camera: str, link: str, duration: float, recordings: Path, port: int = 0,
            settle: float | None = None, quiet_console: RichConsole | None = None,
            actions: list[Action] | None = None) -> Comparison:
    """Run ``sc`` for ``duration`` seconds of its reference offline and live (``actions`` done to
    the live fleet on the way, e.g. a test's commands); raise :class:`ConfigError` if the live
    run did not complete."""
    settle = min(10.0, duration / 2) if settle is None else settle
    # offline: the same camera kind and link, the reference started START_IN late
    off_sc = sc.model_copy(update={"link": link, "start_time": sc.start_time - START_IN,
                                   "duration": duration + START_IN})
    sim = FleetSim(off_sc, camera=make_camera(off_sc, camera, sc.seed))
    sim.run()
    off_rec = sim.record().shifted(START_IN).window(0.0, duration)
    off_rec.name = sc.name
    # live: the fleet of compose.yaml (no rigs), this scenario, this camera and link
    out = quiet_console or RichConsole(file=io.StringIO(), width=200)
    opts = DemoOptions(duration=duration + START_IN + 0.5, scenario=_scenario_file(sc, recordings), port=port,
                       rerun="off", recordings=recordings, live=False, camera=camera, link=link, start_in=START_IN,
                       only=ROBOT_FLEET)
    res = run_live(opts, sc, out, actions)
    if res.task is None or not res.task.ok or res.summary is None:
        raise ConfigError(f"the live run {res.run_id} did not complete (task acked: "
                          f"{res.task.ok if res.task else 'no'}; crashed: {res.crashed or 'none'})")
    engine = db.connect(res.db_url, create=False)
    try:
        live_rec = fleet_record(engine, load_run(engine, res.run_id)).window(0.0, duration)
    finally:
        engine.dispose()
    return Comparison(sc.name, camera, link, duration, settle, evaluate(off_rec, settle), evaluate(live_rec, settle),
                      res.run_id, (off_rec, live_rec))


def _scenario_file(sc: Scenario, recordings: Path) -> Path:
    """The scenario as the services read it (a file: they are separate processes)."""
    recordings.mkdir(parents=True, exist_ok=True)
    return dump_scenario(sc, recordings / f"compare-{sc.name}.yaml")
