"""Offline fleet simulation on a virtual clock: the same plant, firmware and controllers as live.

Events on a 1 ms grid, as in the real system:

* every 1 ms the low-level boards and bodies (compiled, whole fleet);
* every 10 ms each board's report travels up the link (its true wire time) to its high level
  (cc2500, half duplex: one report in reply to each command instead);
* every 20 ms (50 Hz) the high level computes and its command travels down the link;
* every 40 ms (25 Hz) the camera captures the true poses; the frame reaches the robots
  ``pose_latency`` later (processing + bus).

The scenario's task reaches every robot as the :class:`~mechalab.services.robot_agent.commands.StartTask`
a live robot's node makes of the console's broadcast, through ``HighLevel.on_command`` — the path a
live command takes.  Metrics are computed against ground
truth and the *nominal* reference (what the operator asked for), never from the robots' own
estimates.  Deterministic for a seed.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.clock import VirtualClock
from mechalab.protocol.compiled import njit
from mechalab.protocol.scenario import ROBOT_RADIUS, Scenario
from mechalab.services.robot_agent.camera_model import IdealCamera, NoisyCamera, PoseSource
from mechalab.services.robot_agent.commands import StartTask
from mechalab.services.robot_agent.highlevel import HighLevel
from mechalab.services.robot_agent.link.timing import frame_wire_time
from mechalab.services.robot_agent.plant import FleetPlant
from mechalab.services.robot_agent.record import FleetRecord, evaluate
from mechalab.services.robot_agent.references import make_reference

__all__ = ["FleetSim", "SimResult", "Trace"]

CONTROL_PERIOD_MS = 20  # 50 Hz high-level loop
TELEMETRY_PERIOD_MS = 10  # 100 Hz low-level reports
CAMERA_PERIOD_MS = 40  # 25 Hz camera
# an encoded pose frame (envelope, CRC, msgpack) is FRAME_BYTES + POSE_BYTES per robot found
# (measured with mechalab.protocol.codec.encode: 137 + 42 k bytes for k = 0, 1, 4, 16)
FRAME_BYTES, POSE_BYTES = 137, 42
CONVERGE_THRESHOLD = 0.02  # [m] "converged": the position error stays below this


@dataclass
class Trace:
    """Time series at the camera rate, for plots and recordings."""

    t: list[float] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)  # (N, 3)
    ref: list[np.ndarray] = field(default_factory=list)  # (N, 3) nominal reference
    followed: list[np.ndarray] = field(default_factory=list)  # (N, 3) the reference each robot follows (frozen)
    estimate: list[np.ndarray] = field(default_factory=list)  # (N, 3) what the robots believed
    u: list[np.ndarray] = field(default_factory=list)  # (N, 2) commanded v, ω (after the limits)
    u_raw: list[np.ndarray] = field(default_factory=list)  # (N, 2) the controls before the limits
    vel: list[np.ndarray] = field(default_factory=list)  # (N, 2) true v, ω
    torque: list[np.ndarray] = field(default_factory=list)  # (N, 2)
    apf: list[np.ndarray] = field(default_factory=list)  # (N,) in an APF area
    frozen: list[np.ndarray] = field(default_factory=list)  # (N,) reference frozen
    saddle: list[np.ndarray] = field(default_factory=list)  # (N,) saddle perturbation acting
    kick: list[np.ndarray] = field(default_factory=list)  # (N,) e_a = ±π/2 perturbation acting
    e_a: list[np.ndarray] = field(default_factory=list)  # (N,) auxiliary orientation error
    theta_hat: list[np.ndarray] = field(default_factory=list)  # (N, 4) Do's parameter estimates
    states: list[list[str]] = field(default_factory=list)

    FIELDS = ("t", "truth", "ref", "followed", "estimate", "u", "u_raw", "vel", "torque", "apf", "frozen", "saddle",
              "kick", "e_a", "theta_hat")

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in self.FIELDS}


@dataclass
class SimResult:
    metrics: dict[str, Any]  # the sim's own, and under "evaluation" those shared with live runs (record.evaluate)
    trace: Trace
    ids: list[int]
    record: FleetRecord | None = None


class PoseFaults:
    """The scenario's ``faults:`` on the camera's pose frames, offline: every rule whose key meets
    the pose key (``lab/<fleet>/poses``) and whose receiver pattern a robot's agent matches
    (``robot_agent.<id>``) acts on that robot's own copy of each frame, with the live bus's fault
    chains (:mod:`mechalab.protocol.faults`, the same seeds, windows on the run's lab time): a frame
    lost (Bernoulli, Gilbert–Elliott), corrupted (its CRC fails: lost), duplicated, delayed,
    reordered. Rules on other keys (commands, the serial links) act live only."""

    FLEET = "lab"  # the fleet a scenario's rules name (``lab/*/poses`` meets it)

    def __init__(self, scenario: Scenario, ids: list[int], clock: Any) -> None:
        spec = scenario.fault_spec
        key = keys.poses(self.FLEET)
        self.chains = [spec.chain_for(key, f"robot_agent.{rid}", clock=clock) for rid in ids] if spec else []
        self._active = any(c is not None for c in self.chains)

    def __bool__(self) -> bool:
        return self._active

    def deliveries(self, found: int) -> tuple[np.ndarray, list[tuple[int, float]]]:
        """One frame of ``found`` poses: the robots that get it now, and (robot, delay [s]) of the later copies."""
        payload = bytes(FRAME_BYTES + POSE_BYTES * found)  # the encoded frame's size: what bit errors hit
        now: list[int] = []
        later: list[tuple[int, float]] = []
        for i, chain in enumerate(self.chains):
            if chain is None:
                now.append(i)
                continue
            for d in chain.process(payload):
                if d.payload != payload:
                    chain.counts["crc_rejected"] += 1  # the receiver's decoder refuses it
                elif d.delay > 0.0:
                    later.append((i, d.delay))
                elif i not in now:
                    now.append(i)
        return np.array(now, dtype=np.int64), later

    def counts(self) -> dict[str, int]:
        """What the chains did, summed over the robots (packets, dropped, delayed, ...)."""
        total: Counter[str] = Counter()
        for c in self.chains:
            if c is not None:
                total.update(c.counts)
        return dict(total)


class FleetSim:
    def __init__(self, scenario: Scenario, seed: int | None = None, camera: PoseSource | None = None,
                 pose_latency: float = 0.008) -> None:
        self.sc = scenario
        self.seed = scenario.seed if seed is None else seed
        self.ids = [r.id for r in scenario.robots]
        n = len(self.ids)
        poses = np.array([r.pose for r in scenario.robots], float)
        obstacles = np.array([[*o.center, o.radius] for o in scenario.obstacles]).reshape(-1, 3)
        self.obstacles = obstacles
        kinematic = scenario.plant == "kinematic"
        self.plant = FleetPlant(poses, tuple(scenario.arena), obstacles, seed=self.seed,  # type: ignore[arg-type]
                                kinematic=kinematic, payload=[r.payload for r in scenario.robots])
        self.hl = HighLevel(self.ids, scenario.laws(), [dict(r.gains) for r in scenario.robots],
                            dict(scenario.limits), obstacles, torque=not kinematic, period=CONTROL_PERIOD_MS * 1e-3)
        if camera is None:
            sx, sth = scenario.pose_noise
            camera = NoisyCamera(sx, sth, seed=self.seed) if scenario.camera == "noisy" else IdealCamera()
        self.camera = camera
        self.pose_latency = pose_latency
        link = scenario.link
        self.up_delay = frame_wire_time("telemetry", link)
        self.down_delay = frame_wire_time("command", link)
        self.reference = make_reference(scenario.reference.kind, scenario.reference.params)
        if scenario.reference.kind == "setpoint":
            self.offsets = np.array([scenario.reference.targets[i] for i in self.ids], float)
        else:
            self.offsets = np.array([scenario.offset(i) for i in self.ids], float)
        self.seq = np.zeros(n, dtype=np.int64)
        self.trace = Trace()
        self.clock = VirtualClock()  # the run's lab time, as the fault windows read it
        self.pose_faults = PoseFaults(scenario, self.ids, self.clock)

    # --- the task, as the console would send it -----------------------------------------------------
    def _send_task(self, t: float) -> None:
        """The scenario's task, to every robot, as the console's broadcast reaches each (the node
        translates the wire's ``RobotCommand`` to the same ``StartTask``)."""
        sc = self.sc
        setpoint = sc.reference.kind == "setpoint"
        mode = "setpoint" if setpoint else ("formation" if len(self.ids) > 1 else "trajectory")
        for i, rid in enumerate(self.ids):
            spec = sc.robots[i]
            task = StartTask(mode, spec.controller_name if spec.builtin else None, sc.reference.kind, self.reference,
                             (float(self.offsets[i, 0]), float(self.offsets[i, 1])),
                             (t - sc.start_time) or 1e-9)  # 0 would mean "now"
            ok, reason = self.hl.on_command(i, 1, task, t)
            if not ok:
                raise ValueError(f"robot {rid} refused the scenario's task: {reason}")

    def nominal_reference(self, t: float) -> np.ndarray:
        s = np.full(len(self.ids), t + self.sc.start_time)
        q, dq, _, _ = self.reference.evaluate(s)
        q = q + self.offsets
        th = np.where(np.sum(dq**2, axis=1) > 1e-12, np.arctan2(dq[:, 1], dq[:, 0]), np.nan)
        return np.column_stack([q, th])

    # --- the run ------------------------------------------------------------------------------------
    def run(self, duration: float | None = None, progress: Callable[[float], None] | None = None) -> SimResult:
        duration = self.sc.duration if duration is None else duration
        n = len(self.ids)
        plant, hl = self.plant, self.hl
        end_ms = round(duration * 1000)
        events: list[tuple[int, int, str, Any]] = []
        k = 0

        def push(at_ms: int, kind: str, data: Any = None) -> None:
            nonlocal k
            k += 1
            heapq.heappush(events, (at_ms, k, kind, data))

        polled = self.sc.link == "cc2500"  # half duplex: the board replies to each command, no free-running reports
        periodic = [("control", CONTROL_PERIOD_MS), ("camera", CAMERA_PERIOD_MS)]
        if not polled:
            periodic.append(("telemetry", TELEMETRY_PERIOD_MS))
        for kind, period in periodic:
            push(0 if kind != "control" else CONTROL_PERIOD_MS // 2, kind, period)
        self._send_task(0.0)
        now_ms = 0
        wall0 = time.perf_counter()
        min_pair = math.inf
        min_clear = math.inf
        in_contact = np.zeros((n, n), dtype=bool)
        collisions = 0
        errs: list[np.ndarray] = []
        herrs: list[np.ndarray] = []
        err_t: list[float] = []
        next_progress = 1.0
        everyone = np.arange(n)
        while events and events[0][0] <= end_ms:
            at, _, kind, data = heapq.heappop(events)
            if at > now_ms:
                plant.advance(at - now_ms)
                now_ms = at
            t = self.clock.t = now_ms * 1e-3
            if kind == "telemetry":
                push(now_ms + _ms(self.up_delay), "uplink", plant.sense())
                if data is not None:
                    push(now_ms + data, "telemetry", data)
            elif kind == "uplink":
                b = data
                hl.on_lowlevel(everyone, b.t, b.encoders, b.gyro, b.speed, b.status, b.battery, b.ir.min(axis=1),
                               b.torque)  # stamped when measured, as live (arrival less the wire time)
            elif kind == "control":
                out = hl.step(t, CONTROL_PERIOD_MS * 1e-3)
                self.seq = (self.seq + 1) % 65536
                push(now_ms + _ms(self.down_delay), "downlink", (self.seq.copy(), out.mode, out.wheels))
                push(now_ms + data, "control", data)
            elif kind == "downlink":
                seq, mode, wheels = data
                plant.fw.command(everyone, seq, mode, wheels[:, 0], wheels[:, 1], plant.t)
                if polled:
                    push(now_ms + 1, "telemetry", None)
            elif kind == "camera":
                truth = plant.poses
                cap = self.camera.capture(t, np.array(self.ids), truth, plant.body_velocity())
                push(now_ms + _ms(cap.processing_time + self.pose_latency), "poses", (t, cap))
                push(now_ms + data, "camera", data)
                # evaluation at the capture instants (25 Hz)
                ref = self.nominal_reference(t)
                e = np.linalg.norm(truth[:, :2] - ref[:, :2], axis=1)
                he = np.angle(np.exp(1j * (ref[:, 2] - truth[:, 2])))
                errs.append(e)
                herrs.append(he)
                err_t.append(t)
                if n > 1:
                    closest, begun = _contacts(truth, 2 * ROBOT_RADIUS, in_contact)
                    min_pair = min(min_pair, closest)
                    collisions += begun
                if self.obstacles.shape[0]:
                    dob = np.linalg.norm(truth[:, None, :2] - self.obstacles[None, :, :2], axis=2)
                    clear = dob - self.obstacles[None, :, 2] - ROBOT_RADIUS
                    min_clear = min(min_clear, float(clear.min()))
                self._record(t, truth, ref)
                if progress is not None and t >= next_progress:
                    progress(t)
                    next_progress += 1.0
            elif kind == "poses":
                t_cap, cap = data
                if not self.pose_faults:
                    hl.on_poses(everyone, t_cap, cap.ids, cap.poses)
                else:  # each robot's own subscription: lost, delayed, duplicated as the live bus would
                    now, later = self.pose_faults.deliveries(len(cap.ids))
                    if now.size:
                        hl.on_poses(now, t_cap, cap.ids, cap.poses)
                    for i, delay in later:
                        push(now_ms + _ms(delay), "pose_late", (i, t_cap, cap))
            elif kind == "pose_late":
                i, t_cap, cap = data
                hl.on_poses(np.array([i]), t_cap, cap.ids, cap.poses)
        wall = time.perf_counter() - wall0
        metrics = self._metrics(np.array(err_t), np.array(errs), np.array(herrs), min_pair, min_clear, collisions,
                                plant.effort.copy(), wall, duration)
        record = self.record()
        metrics["evaluation"] = evaluate(record, settle=min(10.0, duration / 2))
        for rid, ev in metrics["evaluation"]["robots"].items():
            metrics["robots"][rid]["apf_active_s"] = ev["apf_active_s"]
        metrics["controller_stopped"] = {str(rid): why for rid, why in hl.law_faults}  # a user's law that misbehaved
        if self.pose_faults:
            metrics["pose_faults"] = self.pose_faults.counts()
        return SimResult(metrics, self.trace, self.ids, record)

    def record(self) -> FleetRecord:
        """The run so far as a :class:`FleetRecord` (figures, the metrics shared with live runs)."""
        a = self.trace.arrays()
        hl = self.hl
        n = len(self.ids)
        running = np.array([[st == "RUN" for st in row] for row in self.trace.states], dtype=bool).reshape(-1, n)
        from mechalab.services.robot_agent.do import nominal_theta

        extra = {k: a[k] for k in ("e_a", "kick", "saddle", "frozen", "theta_hat")}
        extra["theta_true"] = np.array([nominal_theta(q) for q in self.plant.params])
        extra["theta_model"] = nominal_theta(hl.model)
        followed = np.where(running[:, :, None], a["followed"], a["ref"])  # not running: nothing frozen
        return FleetRecord(self.sc.name, "offline", list(self.ids), a["t"], a["truth"], a["ref"], followed, a["u"],
                           a["u_raw"], a["vel"], a["apf"].astype(bool), running, list(hl.controller),
                           {k: v.copy() for k, v in hl.gains.items()}, {k: v.copy() for k, v in hl.limits.items()},
                           self.obstacles, list(self.sc.arena), self.sc.reference.kind == "setpoint", extra)

    def _record(self, t: float, truth: np.ndarray, ref: np.ndarray) -> None:
        tr = self.trace
        tr.t.append(t)
        tr.truth.append(truth)
        tr.ref.append(ref)
        hl = self.hl
        tr.followed.append(hl.ref.copy())
        tr.estimate.append(hl.est.pose(t))
        tr.u.append(hl.u.copy())
        tr.u_raw.append(hl.u_raw.copy())
        tr.vel.append(self.plant.body_velocity())
        tr.torque.append(self.plant.tau.copy())
        tr.apf.append(hl.inside.copy())
        tr.frozen.append(hl.frozen.copy())
        tr.saddle.append(hl.saddle.copy())
        tr.kick.append(hl.kick.copy())
        tr.e_a.append(hl.e_a.copy())
        tr.theta_hat.append(hl.do_state.theta_hat.copy())
        tr.states.append(hl.last_states.tolist())

    def _metrics(self, t: np.ndarray, e: np.ndarray, he: np.ndarray, min_pair: float, min_clear: float,
                 collisions: int, effort: np.ndarray, wall: float, duration: float) -> dict[str, Any]:
        robots = {}
        half = t >= t[-1] / 2 if t.size else np.zeros(0, bool)
        setpoint = self.sc.reference.kind == "setpoint"
        for i, rid in enumerate(self.ids):
            ei = e[:, i]
            above = np.flatnonzero(ei >= CONVERGE_THRESHOLD)
            if above.size == 0:
                conv: float | None = 0.0
            elif above[-1] == ei.size - 1:
                conv = None  # not converged by the end
            else:
                conv = float(t[above[-1] + 1])
            robots[str(rid)] = {
                "rms_position_error_m": float(np.sqrt(np.mean(ei[half] ** 2))),
                "final_position_error_m": float(ei[-1]),
                "final_heading_error_rad": None if setpoint else float(abs(he[-1, i])),
                "converge_time_s": conv,
                "max_position_error_m": float(ei.max()),
                "control_effort_N2m2s": float(effort[i]),
            }
        return {
            "scenario": self.sc.name,
            "seed": self.seed,
            "robots": robots,
            "min_robot_distance_m": None if math.isinf(min_pair) else min_pair,
            "min_obstacle_clearance_m": None if math.isinf(min_clear) else min_clear,
            "collisions": collisions,
            "wall_time_s": wall,
            "real_time_factor": duration / wall if wall > 0 else None,
            "duration_s": duration,
            "converge_threshold_m": CONVERGE_THRESHOLD,
            "rms_window": "second half of the run",
        }


@njit(cache=True)
def _contacts(poses: np.ndarray, touch: float, in_contact: np.ndarray) -> tuple[float, int]:
    """The closest pair's distance, and how many pairs came into contact (closer than ``touch``)
    since the last call; ``in_contact`` (N, N) is updated."""
    closest = np.inf
    begun = 0
    n = poses.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1]
            d = np.sqrt(dx * dx + dy * dy)
            closest = min(closest, d)
            c = d < touch
            if c and not in_contact[i, j]:
                begun += 1
            in_contact[i, j] = c
    return closest, begun


def _ms(seconds: float) -> int:
    """Seconds to whole milliseconds, at least 1 (an event never arrives before it is sent)."""
    return max(1, math.ceil(seconds * 1000 - 1e-9))
