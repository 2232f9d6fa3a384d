"""Robot agent process: ``python -m mechalab.services.robot_agent --robots 1-4 [--link rs232|cc2500]``.

Hosts one or more robots.  Each robot has its own bus identity (a client session and liveliness
token ``robot_agent/<id>``), its own RS232 pty (or cc2500 radio channel) between its high-level
and low-level halves, its own pose subscription and command queue.  The numerical work of the
hosted robots is vectorized — one compiled plant + firmware call per 10 ms tick, one high-level
step per 20 ms — but every robot's inputs are its own: what its link carried and what its
subscriptions received.

Loops (each reports its achieved rate and misses in the heartbeat):

* ``board``   100 Hz: commands off each link -> firmware; 10 x 1 ms plant substeps; each board's
              report onto its link (RS232, full duplex: every tick; cc2500, half duplex: one
              reply per command heard, so the two radios never talk at once); ground truth (for
              the localizer and evaluation) at 50 Hz;
* ``control``  50 Hz: reports off each link -> estimator; newest pose frame -> estimator and
              neighbour views; commands -> execute + ack; high-level step -> command onto each
              link; telemetry to the console at 10 Hz.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import threading
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.errors import ConfigError, LinkError
from mechalab.protocol.faults import faults_from_env
from mechalab.protocol.messages import Ack, Body, GroundTruth, LinkStats, PoseFrame, RobotCommand, Telemetry
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals, wait_for_stop
from mechalab.protocol.recording import SAVE_FLUSH_S, archetypes, start_recording
from mechalab.protocol.rerun_log import log_scene
from mechalab.protocol.scenario import Scenario, load_scenario
from mechalab.services.robot_agent.commands import from_wire, pose_arrays
from mechalab.services.robot_agent.firmware import Mode
from mechalab.services.robot_agent.highlevel import HighLevel
from mechalab.services.robot_agent.link.frames import (
    CommandFrame,
    FrameError,
    TelemetryFrame,
    pack_telemetry_batch,
    unpack_payload,
)
from mechalab.services.robot_agent.link.radio import RadioLink
from mechalab.services.robot_agent.link.rs232 import Rs232Link
from mechalab.services.robot_agent.link.timing import frame_wire_time
from mechalab.services.robot_agent.params import MTV3
from mechalab.services.robot_agent.plant import FleetPlant

__all__ = ["RobotHost", "main"]

log = logging.getLogger("mechalab.robot_agent")

BOARD_HZ = 100.0  # [Hz] low-level tick (10 x 1 ms substeps)
CONTROL_HZ = 50.0  # [Hz] high-level loop
URGENT = ("estop", "release")  # commands run on arrival, not at the next control tick
TELEMETRY_EVERY = 5  # control ticks per telemetry message (10 Hz)
TRUTH_EVERY = 2  # board ticks per ground-truth message (50 Hz)
DEFAULT_ARENA = (-2.0, -1.6, 2.0, 1.6)
RERUN_ROBOTS_PER_FLUSH_S = 16  # robots whose Rerun rows a saved recording batches for SAVE_FLUSH_S


def rerun_flush_s(n_robots: int) -> float:
    """How long a saved recording of ``n_robots`` batches its rows into one chunk per entity: a
    chunk's schema, not its rows, is most of a file (~1.3 kB a chunk; 16 robots at 10 Hz flushed
    every second: 111 kB/s, 64: 399 kB/s), so the flush tick grows with the robots (64: 4 s,
    171 kB/s) to keep every ``.rrd`` under issue 16's 200 kB/s. A saved file has no viewer waiting
    for it; a kill loses at most this much of it."""
    return SAVE_FLUSH_S * max(1, -(-n_robots // RERUN_ROBOTS_PER_FLUSH_S))


def default_pose(rid: int) -> list[float]:
    """Robots without a scenario pose park on a grid (0.5 m pitch) in the lower half of the arena."""
    k = rid % 32
    return [-1.75 + 0.5 * (k % 8), -1.35 + 0.5 * (k // 8), math.pi / 2]


@dataclass
class Agent:
    rid: int
    index: int
    node: ServiceNode
    link: Rs232Link | RadioLink
    poses: Subscriber[PoseFrame]
    cmds: list[Subscriber[RobotCommand]]
    ack: Any
    telemetry: Any
    pose_version: int = 0
    cmd_seq: int = 0
    last_tel_seq: int = -1
    counts: dict[str, int] = field(default_factory=lambda: {"seq_gaps": 0, "frame_errors": 0})
    board_offset: float = math.inf  # [s] lab time − board time, the least seen (see _receive_lowlevel)
    last_state: str = "START"


class RobotHost:
    def __init__(self, ids: list[int], link: str = "rs232", scenario: Scenario | None = None,
                 stop: threading.Event | None = None, env: dict[str, str] | None = None) -> None:
        env = dict(os.environ) if env is None else env
        self.ids = ids
        self.stop = stop or threading.Event()
        self.clock = clock_from_env(env)
        base = BusSettings.from_env(env)
        mode = env.get("LAB_AGENT_ZENOH_MODE", "client")
        # hosted robots are clients of the router: 64 peers in one process would mesh with everyone
        self.agent_settings = replace(base, mode=mode) if mode in ("client", "peer") else base
        self.faults = faults_from_env(env)
        sc = scenario
        spec = {r.id: r for r in sc.robots} if sc else {}
        poses = np.array([spec[i].pose if i in spec else default_pose(i) for i in ids], float)
        obstacles = (np.array([[*o.center, o.radius] for o in sc.obstacles]).reshape(-1, 3) if sc
                     else np.zeros((0, 3)))
        arena = tuple(sc.arena) if sc else DEFAULT_ARENA
        seed = (sc.seed if sc else 0) + ids[0]
        kinematic = sc is not None and sc.plant == "kinematic"
        self.plant = FleetPlant(poses, arena, obstacles, seed=seed, kinematic=kinematic,  # type: ignore[arg-type]
                                payload=[spec[i].payload if i in spec else 0.0 for i in ids])
        laws = [sc.law(i) if i in spec else "vfo" for i in ids] if sc else None  # type: ignore[union-attr]
        self.hl = HighLevel(ids, laws, [dict(spec[i].gains) if i in spec else {} for i in ids],
                            dict(sc.limits) if sc else None, obstacles, torque=not kinematic, period=1.0 / CONTROL_HZ)
        self.link_kind = link
        self.agents: list[Agent] = []
        self._hl_lock = threading.Lock()  # the high level: the control tick or an urgent command
        self.host: ServiceNode | None = None
        self.rec: Any = None
        self._threads: list[threading.Thread] = []

    # --- bring-up ---------------------------------------------------------------------------------
    def open(self, host_instance: str) -> None:
        self.hl.warm_up()  # compiled kernels ready before the loops start keeping time
        self.plant.advance(0)
        for i, rid in enumerate(self.ids):
            node = ServiceNode("robot_agent", str(rid), settings=self.agent_settings, clock=self.clock,
                               faults=self.faults, stop_event=self.stop, announce=False)
            fleet = node.fleet
            if self.link_kind == "rs232":
                link: Rs232Link | RadioLink = Rs232Link(
                    rid, self.clock, self.faults.chain_for(keys.serial_link(fleet, rid, "down"), node.sender),
                    self.faults.chain_for(keys.serial_link(fleet, rid, "up"), node.sender))
            else:
                link = RadioLink(rid, node, self.clock)
            agent = Agent(
                rid, i, node, link,
                poses=node.subscriber(keys.poses(fleet), PoseFrame, mode="latest", order="newest", name="poses"),
                cmds=[node.subscriber(keys.robot_cmd(fleet, rid), RobotCommand, mode="queue", order="dedupe",
                                      name="cmd", on_message=lambda env, i=i: self._urgent(i, env.body)),
                      node.subscriber(keys.robot_cmd(fleet, "all"), RobotCommand, mode="queue", order="dedupe",
                                      name="cmd_all", on_message=lambda env, i=i: self._urgent(i, env.body))],
                ack=node.publisher(keys.robot_ack(fleet, rid), Ack),
                # not latency critical: let Zenoh batch them (express sends one write per message)
                telemetry=node.publisher(keys.telemetry(fleet, rid), Telemetry, express=False),
            )
            node.info.update({"link": self.link_kind, "device": getattr(link, "device", f"cc2500 ch {rid}"),
                              "plant": "kinematic" if self.plant.kinematic else "dynamic"})
            node.add_stats_hook(lambda a=agent: self._agent_counters(a))
            self.agents.append(agent)
        self.host = ServiceNode("robots", host_instance, clock=self.clock, faults=self.faults, stop_event=self.stop,
                                announce=False)
        self.host.info.update({"robots": ",".join(map(str, self.ids)), "link": self.link_kind})
        self.host.add_stats_hook(self._host_counters)
        self.truth = self.host.publisher(keys.truth(self.host.fleet, host_instance), GroundTruth, express=False)
        self.others = self.host.subscriber(keys.truth(self.host.fleet), GroundTruth, mode="latest_per_key",
                                           name="truth")
        self.rec = start_recording(f"robots-{host_instance}", blueprint="fleet",
                                   save_flush_s=rerun_flush_s(len(self.ids)), node=self.host)
        if self.rec is not None:
            log_scene(self.rec, list(self.plant.arena), self.plant.obstacles, self.ids)
        self.board_loop = self.host.rate_loop("board", BOARD_HZ)
        self.control_loop = self.host.rate_loop("control", CONTROL_HZ)
        for a in self.agents:  # each robot reports the shared loops too
            a.node._loops.extend([self.board_loop, self.control_loop])
        # live = subscribed to its commands and ready to run them (host session, recording, loops
        # built: 2-3 s on a loaded 2-core machine, which a console's retries would otherwise fall in);
        # the process node last: when it is live, every hosted robot is
        for a in self.agents:
            a.node.announce()
        self.host.announce()

    def _agent_counters(self, a: Agent) -> dict[str, int]:
        c = {f"link.{k}": v for k, v in a.link.counters().items()}
        c.update({f"link.{k}": v for k, v in a.counts.items()})
        c["fw.watchdog_trips"] = int(self.plant.fw.watchdog_trips[a.index])
        c["fw.stale_commands"] = int(self.plant.fw.stale[a.index])
        c["est.camera_used"] = int(self.hl.est.camera_used[a.index])
        c["est.older_ignored"] = int(self.hl.est.older_ignored[a.index])
        for k, arr in self.hl.cmd_counts.items():
            c[f"cmd.{k}"] = int(arr[a.index])
        return c

    def _host_counters(self) -> dict[str, int]:
        n = max(len(self.agents), 1)
        if self.host is not None:  # per hosted robot: shares of the process (measured by the heartbeat)
            self.host.info["rss_mb_per_robot"] = f"{self.host.last_rss_mb / n:.1f}"
            self.host.info["cpu_percent_per_robot"] = f"{self.host.last_cpu_percent / n:.1f}"
        return {}

    # --- the low-level side -----------------------------------------------------------------------
    def _board(self) -> None:
        fw, plant = self.plant.fw, self.plant
        ids = np.array(self.ids)
        dt = plant.dt
        t_start = self.clock.now()
        done = 0  # substeps simulated since t_start
        tick = 0
        seq = np.zeros(len(self.agents), dtype=np.int64)
        radio = np.array([a.link.kind == "cc2500" for a in self.agents])
        for _k, _t in self.board_loop:
            now = self.clock.now()
            polled = np.zeros(len(self.agents), dtype=bool)
            self._update_others(now, ids)
            # the plant keeps lab time even when a tick starts late or is missed: simulate every
            # millisecond that has passed (at most 1 s at once, after a stall) ...
            target = int((now - t_start) / dt)
            done = max(done, target - 1000)
            # ... and act on each command from the millisecond its last bit arrived, as the 1 kHz
            # firmware does (applying it at the tick would add up to a tick, 10 ms, of latency)
            arrivals = []
            for a in self.agents:
                for at, payload in a.link.low_receive_timed():
                    try:
                        frame = unpack_payload(payload)
                    except FrameError:
                        a.counts["frame_errors"] += 1
                        continue
                    if isinstance(frame, CommandFrame):
                        ms = min(max(math.ceil((at - t_start) / dt - 1e-9), done), target)
                        arrivals.append((ms, a.index, frame))
            for ms, index, frame in sorted(arrivals, key=lambda x: x[0]):
                plant.advance(ms - done)
                done = ms
                fw.command(index, frame.seq, frame.mode, frame.a, frame.b, plant.t)
                polled[index] = True
            plant.advance(target - done)
            done = target
            b = plant.sense()
            send = ~radio | polled  # cc2500, half duplex: a board answers each command it hears, only then
            seq = np.where(send, (seq + 1) & 0xFFFF, seq)
            frames = pack_telemetry_batch(seq, int(plant.t * 1000), b.encoders, b.gyro, b.accel, b.compass,
                                          np.round(b.ir * 1000), b.battery * 1000, b.status, b.mode, b.last_seq,
                                          b.speed, b.torque)
            for a in self.agents:
                if send[a.index]:
                    a.link.low_send(frames[a.index])
            tick += 1
            if tick % TRUTH_EVERY == 0:
                self._publish_truth(t_start + done * dt)

    def _update_others(self, now: float, hosted: np.ndarray) -> None:
        """Bodies simulated by other processes, for the IR sensors (the world is shared)."""
        rows = []
        for env in self.others.latest_per_key().values():
            if now - env.body.t > 0.5:
                continue
            rows.extend((b.x, b.y, b.radius) for b in env.body.bodies if b.robot not in self.hl.index)
        self.plant.others = np.array(rows).reshape(-1, 3)

    def _publish_truth(self, t_state: float) -> None:
        """The bodies' true state, stamped with the lab time it describes (the plant has simulated
        every millisecond up to ``t_state``), not the later instant it is sent at: the localizer
        moves it to its capture instants and the evaluation compares it with the reference by
        this stamp."""
        x = self.plant.x
        vw = self.plant.body_velocity()
        th = np.angle(np.exp(1j * x[:, 2]))
        try:
            self.truth.put(GroundTruth(t=t_state, bodies=[
                Body(robot=a.rid, x=float(x[a.index, 0]), y=float(x[a.index, 1]), theta=float(th[a.index]),
                     v=float(vw[a.index, 0]), omega=float(vw[a.index, 1]), radius=MTV3.body_radius)
                for a in self.agents]))
        except Exception as exc:  # a bad value must not stop the plant
            log.warning("truth not published: %s", exc)

    # --- the high-level side ----------------------------------------------------------------------
    def _control(self) -> None:
        loop = self.control_loop
        t_last: float | None = None
        for k, _t in loop:
            with self._hl_lock:  # e-stop runs on arrival, between ticks (_urgent)
                t, out = self._control_tick(t_last)
            t_last = t
            # a telemetry slot among those this tick stands for (outside the lock: an e-stop
            # need not wait for these)
            if k % TELEMETRY_EVERY < loop.slots:
                for a in self.agents:
                    self._publish_telemetry(a, t, out.state[a.index])
                if self.rec is not None:
                    self._log_rerun(t)

    def _control_tick(self, t_last: float | None) -> tuple[float, Any]:
        """One high-level tick (with the high level's lock held): reports, poses, commands, the
        controllers, the command frames down the links; (its lab time, the controllers' output).
        The laws advance their clocks (VFO's reference time, Do's adaptation) by the lab time since
        the last tick (``t_last``), not by one period: a loop that came late or skipped slots on a
        stalled machine otherwise let its reference fall behind lab time (25 mm in a formation
        whose loops missed a tenth of their slots). All of it, however long: a cap here (once
        0.2 s) put the reference behind lab time after every longer stall, to be caught up over
        seconds; what must not take one long step (Do's adaptation) bounds its own."""
        hl = self.hl
        t = self.clock.now()
        dt = 1.0 / CONTROL_HZ if t_last is None else max(t - t_last, 0.0)  # a law bounds its own integration
        reports: list[list[tuple[int, float, TelemetryFrame]]] = []  # [rank] -> (robot index, sent, report)
        frames: dict[tuple[str, int, int], tuple[list[int], PoseFrame]] = {}
        for a in self.agents:
            for rank, (t_sent, tel) in enumerate(self._receive_lowlevel(a)):
                if rank == len(reports):
                    reports.append([])
                reports[rank].append((a.index, t_sent, tel))
            env = a.poses.latest()
            if env is not None and a.poses.version != a.pose_version:
                a.pose_version = a.poses.version
                # robots that received the same frame are updated together (each only from its own)
                frames.setdefault((env.sender, env.incarnation, env.seq), ([], env.body))[0].append(a.index)
            for sub in a.cmds:
                for cmd_env in sub.drain():
                    if cmd_env.body.action not in URGENT:  # those ran on arrival (_urgent)
                        self._command(a, cmd_env.body, t)
        for batch in reports:  # oldest reports of every robot first, then the next ones
            self._apply_reports(batch)
        for egos, frame in frames.values():
            hl.on_poses(np.array(egos), *pose_arrays(frame))
        out = hl.step(t, dt)
        while hl.law_faults:  # a user's law stopped: its robot idles, everyone hears why
            rid, why = hl.law_faults.pop(0)
            agent = next(a for a in self.agents if a.rid == rid)
            log.error("robot %d: controller stopped: %s", rid, why)
            agent.node.event("error", f"robot {rid}: controller stopped: {why}", robot=rid, t=t)
        for a in self.agents:
            st = str(out.state[a.index])
            if st != a.last_state:  # every transition is an event (recorded, timed to the tick)
                a.node.event("info", f"robot {a.rid}: {a.last_state} -> {st}", robot=a.rid,
                             old=a.last_state, new=st, t=t)
                a.last_state = st
        for a in self.agents:
            i = a.index
            a.cmd_seq = (a.cmd_seq + 1) & 0xFFFF
            mode = int(out.mode[i])
            frame_out = CommandFrame(a.cmd_seq, mode if mode in (Mode.VELOCITY, Mode.TORQUE) else Mode.BRAKE,
                                     float(out.wheels[i, 0]), float(out.wheels[i, 1]))
            try:
                a.link.high_send(frame_out.pack())
            except LinkError as exc:
                log.warning("robot %d: %s", a.rid, exc)
        return t, out

    def _receive_lowlevel(self, a: Agent) -> list[tuple[float, TelemetryFrame]]:
        """The reports off ``a``'s link, each with the lab time the board measured it: its board
        time stamp (``t_ms``) plus the board clock's offset, estimated as the least (arrival − wire
        time − board time) seen — the one-way clock synchronisation of a sampled link, exact once
        one frame crossed without queueing.  (Arrival less wire time alone is late by however long
        the board's thread waited before it sent: 0-5 ms depending on the loops' phases, measured
        as a 0-7 ms tracking lag that changed from run to run.)"""
        out = []
        wire = frame_wire_time("telemetry", a.link.kind)
        for at, payload in a.link.high_receive_timed():
            try:
                tel = unpack_payload(payload)
            except FrameError:
                a.counts["frame_errors"] += 1
                continue
            if not isinstance(tel, TelemetryFrame):
                continue
            if a.last_tel_seq >= 0:
                gap = (tel.seq - a.last_tel_seq - 1) & 0xFFFF
                if gap < 0x8000:
                    a.counts["seq_gaps"] += gap
            a.last_tel_seq = tel.seq
            board = tel.t_ms * 1e-3
            a.board_offset = min(a.board_offset, at - wire - board)
            out.append((board + a.board_offset, tel))
        return out

    def _apply_reports(self, batch: list[tuple[int, float, TelemetryFrame]]) -> None:
        idx = np.array([i for i, _, _ in batch])
        times = np.array([t for _, t, _ in batch])
        tels = [tel for _, _, tel in batch]
        self.hl.on_lowlevel(idx, times, np.array([x.encoders for x in tels]), np.array([x.gyro for x in tels]),
                            np.array([x.speed for x in tels]), np.array([x.status for x in tels]),
                            np.array([x.battery_mv for x in tels]) / 1000.0,
                            np.array([min(x.ir_mm) for x in tels]) / 1000.0, np.array([x.torque for x in tels]))

    def _urgent(self, i: int, cmd: RobotCommand) -> None:
        """E-stop and its release, on arrival (the subscriber's own thread), not at the next control
        tick: latched, the board sent a BRAKE frame at once, acked. Waiting for the tick cost up to a
        period (20 ms) plus however late the loop ran: measured (``bench/estop.py``, full fleet, a
        ``lab`` command every 2 s) p99 152 ms, max 304 ms. Both go this way so that their order is
        the order they arrived in; the control loop skips them when it drains the queue."""
        if cmd.action not in URGENT or not self.agents or i >= len(self.agents):
            return
        a = self.agents[i]
        with self._hl_lock:
            self._command(a, cmd, self.clock.now())
            if cmd.action == "estop" and (not cmd.targets or a.rid in cmd.targets):
                a.cmd_seq = (a.cmd_seq + 1) & 0xFFFF
                try:
                    a.link.high_send(CommandFrame(a.cmd_seq, Mode.BRAKE, 0.0, 0.0).pack())
                except LinkError as exc:
                    log.warning("robot %d: %s", a.rid, exc)

    def _command(self, a: Agent, cmd: RobotCommand, t: float) -> None:
        if cmd.targets and a.rid not in cmd.targets:
            return  # a broadcast for others
        ok, reason = self.hl.on_command(a.index, cmd.cmd_id, from_wire(cmd, a.rid), t)  # the core's own type
        state = self.hl.states(t)[a.index]
        try:
            a.ack.put(Ack(cmd_id=cmd.cmd_id, robot=a.rid, ok=ok, state=state, reason=reason[:500]))
        except Exception as exc:
            log.warning("robot %d: ack not sent: %s", a.rid, exc)
        if not ok:
            log.info("robot %d refused command %d: %s", a.rid, cmd.cmd_id, reason)

    def _publish_telemetry(self, a: Agent, t: float, state: str) -> None:
        hl, i = self.hl, a.index
        pose = hl.est.pose(t)[i]  # the estimate at the telemetry instant
        age = float(hl.est.age(t)[i])
        c = a.link.counters()
        try:
            a.telemetry.put(Telemetry(
                robot=a.rid, state=state, mode=str(hl.mode[i]), controller=hl.controller[i],  # type: ignore[arg-type]
                pose=[float(pose[0]), float(pose[1]), float(np.angle(np.exp(1j * pose[2])))],
                pose_age=age if math.isfinite(age) else -1.0,
                reference=[float(v) for v in hl.ref[i]], error_position=float(hl.e_pos[i]),
                error_heading=float(hl.e_heading[i]), u=[float(v) for v in hl.u[i]],
                u_raw=[float(np.clip(v, -1e9, 1e9)) for v in hl.u_raw[i]], apf=bool(hl.inside[i]),
                wheel_speed=[float(v) for v in hl.wheel_speed[i]], torque=[float(v) for v in hl.torque[i]],
                battery=float(np.clip(hl.battery[i], 0.0, 30.0)), ir_min=float(np.clip(hl.ir_min[i], 0.0, 10.0)),
                link=LinkStats(kind=self.link_kind, tx_frames=c["tx_frames"], rx_frames=c["rx_frames"],  # type: ignore[arg-type]
                               rx_rejected=c["rx_rejected"], crc_errors=c["crc_errors"],
                               seq_gaps=a.counts["seq_gaps"], lost=c["lost"]),
                cmd_id=int(hl.cmd_id[i]), t=t))
        except Exception as exc:
            log.warning("robot %d: telemetry not sent: %s", a.rid, exc)

    def _log_rerun(self, t: float) -> None:
        """World view and error plots of the hosted robots, at the telemetry rate (10 Hz)."""
        rr = archetypes(self.rec)

        from mechalab.protocol.rerun_log import log_fleet_frame

        rec, hl = self.rec, self.hl
        assert rec is not None
        try:
            log_fleet_frame(rec, t, self.ids, truth=self.plant.poses, estimate=hl.est.pose(t), reference=hl.ref)
            for i, rid in enumerate(self.ids):
                rec.log(f"plots/position_error/{rid}", rr.Scalars(float(hl.e_pos[i])))
                rec.log(f"plots/heading_error/{rid}", rr.Scalars(float(hl.e_heading[i])))
                rec.log(f"plots/v/{rid}", rr.Scalars(float(hl.est.vel[i, 0])))
                rec.log(f"plots/omega/{rid}", rr.Scalars(float(hl.est.vel[i, 1])))
        except Exception as exc:  # the recording must never stop the robots
            log.warning("rerun logging failed: %s", exc)
            self.rec = None

    # --- run ----------------------------------------------------------------------------------------
    def run(self) -> None:
        self._threads = [threading.Thread(target=self._guard, args=(self._board,), name="board", daemon=True),
                         threading.Thread(target=self._guard, args=(self._control,), name="control", daemon=True)]
        for th in self._threads:
            th.start()
        wait_for_stop(self.stop)  # not stop.wait(): a SIGTERM another thread received must still stop us
        for th in self._threads:
            th.join(timeout=2.0)

    def _guard(self, fn: Any) -> None:
        try:
            fn()
        except Exception:
            log.exception("%s loop crashed; stopping the agent", threading.current_thread().name)
            self.stop.set()

    def __enter__(self) -> RobotHost:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.stop.set()
        for a in self.agents:
            a.link.close()
            a.node.close(timeout=2.0)
        if self.host is not None:
            self.host.close(timeout=2.0)
        if self.rec is not None:
            self.rec.flush(timeout_sec=2.0)


def ranges(ids: list[int]) -> str:
    """[1, 2, 3, 7] -> '1-3_7' (an instance name; parse_id_ranges reads it back with '_' -> ',')."""
    return keys.format_id_ranges(ids, "_")


def main(argv: list[str] | None = None) -> int:
    """Host the robots given, in this one process: how a fleet is spread over processes is the
    launcher's (``lab up``: LAB_ROBOTS_PER_PROCESS a process) or compose's (one service each)."""
    parser = argparse.ArgumentParser(prog="python -m mechalab.services.robot_agent",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=os.environ.get("LAB_ROBOTS", "1"), help="ids hosted, e.g. 1-4,7")
    parser.add_argument("--link", choices=("rs232", "cc2500"), default=os.environ.get("LAB_LINK", "rs232"))
    parser.add_argument("--scenario", default=os.environ.get("LAB_SCENARIO") or None,
                        help="scenario YAML: poses, controllers, gains, obstacles, arena")
    args = parser.parse_args(argv)
    setup_logging("robots")
    from mechalab.protocol.scenario import scenario_kind

    kind = scenario_kind(args.scenario) if args.scenario else None
    if kind is not None and kind.agent_service is not None:  # a kind with robots of its own (the swarm)
        log.error("%s is a %s scenario: its robots are the '%s' service, one process per robot "
                  "(lab up starts them)", args.scenario, kind.name, kind.agent_service)
        return 2
    stop = stop_on_signals(StopEvent(), "robots")
    sys.setswitchinterval(0.001)  # [s] the loop threads get the GIL back within a millisecond
    host: RobotHost | None = None
    try:
        ids = keys.parse_id_ranges(args.robots.replace("_", ","))
        scenario = load_scenario(args.scenario) if args.scenario else None
        host = RobotHost(ids, args.link, scenario, stop)
        host.open(ranges(ids))
    except ConfigError as exc:
        log.error("%s", exc)
        if host is not None:
            host.close()
        return 2
    log.info("hosting robots %s over %s", ids, args.link)
    with host:  # closed on every path out, an exception's too
        host.run()
    return 0
