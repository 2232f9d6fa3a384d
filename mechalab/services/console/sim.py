"""``lab sim``: a scenario offline, on a virtual clock, deterministic for a seed.

The console is where the services' numerical cores meet for an offline run (DESIGN: mode 2): the
robot agent's plant, firmware and controllers (``mechalab.services.robot_agent.sim``) and, with
``camera: rendered``, the localizer's renderer and detector.  No service node is involved.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mechalab.protocol.recording import APPLICATION_ID
from mechalab.protocol.scenario import Scenario, load_scenario
from mechalab.services.robot_agent.sim import FleetSim, SimResult

__all__ = ["run_scenario", "write_rrd"]


def make_camera(scenario: Scenario, camera: str | None, seed: int) -> Any:
    """The pose source for ``camera`` (None: the scenario's)."""
    kind = camera or scenario.camera
    if kind == "rendered":
        from mechalab.services.localizer.sim_camera import RenderedCamera

        return RenderedCamera(scenario, seed=seed)
    if kind == "noisy":
        from mechalab.services.robot_agent.camera_model import NoisyCamera

        return NoisyCamera(*scenario.pose_noise, seed=seed)
    from mechalab.services.robot_agent.camera_model import IdealCamera

    return IdealCamera()


def run_scenario(path: str | Path | Scenario, seed: int | None = None, duration: float | None = None,
                 camera: str | None = None, progress: Callable[[float], None] | None = None) -> SimResult:
    """One offline run of a fleet scenario; ``result.record`` holds it for figures and comparisons."""
    sc = path if isinstance(path, Scenario) else load_scenario(path)
    s = sc.seed if seed is None else seed
    sim = FleetSim(sc, seed=s, camera=make_camera(sc, camera, s))
    result = sim.run(duration, progress)
    result.metrics["camera"] = camera or sc.camera
    return result


def write_json(result: SimResult, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result.metrics, indent=2) + "\n")


def write_rrd(result: SimResult, scenario: Scenario, out: Path) -> None:
    """The run as a Rerun recording: world view with paths and robots, error and velocity plots."""
    import rerun as rr

    from mechalab.protocol.rerun_log import blueprint, log_scene, send_fleet_trace

    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"sim-{scenario.name}-{result.metrics['seed']}")
    rec.save(out, default_blueprint=blueprint(camera=False))
    obstacles = [[*o.center, o.radius] for o in scenario.obstacles]
    log_scene(rec, scenario.arena, obstacles, result.ids)
    a = result.trace.arrays()
    send_fleet_trace(rec, result.ids, a["t"], a["truth"], a["ref"], a["vel"], a["estimate"])
    rec.flush()
    rec.disconnect()
