"""The recorder: every pose frame, command, ack, telemetry sample, ground truth, event and heartbeat of a run,
into the lab's database — ``python -m mechalab.services.console.recorder`` (the ``recorder`` service of
compose.yaml) or ``lab record``.

Subscriptions are queues (nothing dropped for being old; exact duplicates dropped by sequence
number); a writer thread flushes them every 0.25 s in one transaction per batch, so a killed
recorder leaves whole batches only.  Counters per table — messages received, rows written, queue
overflows — are in the heartbeat; ``rows == received`` is the "nothing lost" check.  On a restart
into an existing run, the time it was not recording is written to ``gaps``.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, func, insert, select, update

from mechalab.protocol import keys
from mechalab.protocol.bus import MISS_HEARTBEAT_S
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.messages import (
    Ack,
    Event,
    GroundTruth,
    HeliState,
    ManipulatorState,
    PkmState,
    PoseFrame,
    RecorderCommand,
    RobotCommand,
    ServiceStats,
    Telemetry,
)
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals
from mechalab.protocol.recording import RecordingSettings
from mechalab.services.console import db
from mechalab.services.console.export import TextWriter

__all__ = ["Recorder", "main", "to_rows"]

log = logging.getLogger("mechalab.recorder")
FLUSH_S = 0.25  # [s wall]
GAP_SETTLE_S = 3 * MISS_HEARTBEAT_S  # [s lab] recovered frames come within a heartbeat and a query


def to_rows(run: str, table: str, envs: list[Any]) -> dict[str, list[dict[str, Any]]]:
    """Rows (per database table) of the envelopes one subscription received."""
    out: dict[str, list[dict[str, Any]]] = {}

    def base(e: Any) -> dict[str, Any]:
        return {"run": run, "sender": e.sender, "seq": e.seq, "stamp": e.stamp}

    if table == "pose_frames":
        out["pose_frames"] = [{**base(e), "frame": e.body.frame, "capture_time": e.body.capture_time,
                               "period": e.body.period, "processing_time": e.body.processing_time,
                               "found": len(e.body.poses)} for e in envs]
        out["poses"] = [{"run": run, "frame": e.body.frame, "capture_time": e.body.capture_time, "robot": p.id,
                         "x": p.x, "y": p.y, "theta": p.theta} for e in envs for p in e.body.poses]
        out["not_found"] = [{"run": run, "frame": e.body.frame, "capture_time": e.body.capture_time,
                             "robot": m.id, "misses": m.misses} for e in envs for m in e.body.not_found]
    elif table == "commands":
        out["commands"] = [{**base(e), "cmd_id": e.body.cmd_id, "action": e.body.action,
                            "targets": list(e.body.targets), "body": e.body.model_dump(mode="json")} for e in envs]
    elif table == "acks":
        out["acks"] = [{**base(e), "cmd_id": e.body.cmd_id, "robot": e.body.robot, "ok": e.body.ok,
                        "state": e.body.state, "reason": e.body.reason} for e in envs]
    elif table == "telemetry":
        out["telemetry"] = [telemetry_row(base(e), e.body) for e in envs]
    elif table == "truth":
        out["truth"] = [{**base(e), "t": e.body.t, "robot": b.robot, "x": b.x, "y": b.y, "theta": b.theta,
                         "v": b.v, "omega": b.omega} for e in envs for b in e.body.bodies]
    elif table == "events":
        out["events"] = [{**base(e), "level": e.body.level, "text": e.body.text, "fields": dict(e.body.fields)}
                         for e in envs]
    elif table == "service_stats":
        out["service_stats"] = [{**base(e), "service": e.body.service, "instance": e.body.instance,
                                 "cpu": e.body.cpu_percent, "rss_mb": e.body.rss_mb,
                                 "loops": [lp.model_dump(mode="json") for lp in e.body.loops],
                                 "counters": dict(e.body.counters)} for e in envs]
    elif table == "rig_states":
        out["rig_states"] = [{**base(e), "rig": "heli" if isinstance(e.body, HeliState) else "pkm",
                              "state": e.body.model_dump(mode="json")} for e in envs]
    elif table == "manip_states":  # the manipulator swarm, rig "manip" (one row per robot state)
        out["rig_states"] = [{**base(e), "rig": "manip", "state": e.body.model_dump(mode="json")} for e in envs]
    return out


def telemetry_row(row: dict[str, Any], b: Telemetry) -> dict[str, Any]:
    lk = b.link
    row.update({"robot": b.robot, "state": b.state, "mode": b.mode, "controller": b.controller,
                "x": b.pose[0], "y": b.pose[1], "theta": b.pose[2], "pose_age": b.pose_age,
                "x_ref": b.reference[0], "y_ref": b.reference[1], "theta_ref": b.reference[2],
                "e_pos": b.error_position, "e_head": b.error_heading, "u_v": b.u[0], "u_w": b.u[1],
                "u_v_raw": b.u_raw[0], "u_w_raw": b.u_raw[1], "apf": float(b.apf),
                "wheel_l": b.wheel_speed[0], "wheel_r": b.wheel_speed[1], "torque_l": b.torque[0],
                "torque_r": b.torque[1], "battery": b.battery, "ir_min": b.ir_min, "link_tx": lk.tx_frames,
                "link_rx": lk.rx_frames, "link_rejected": lk.rx_rejected, "link_crc_errors": lk.crc_errors,
                "link_seq_gaps": lk.seq_gaps, "link_lost": lk.lost, "link_kind": lk.kind,
                "cmd_id": b.cmd_id})
    if b.t is not None:  # the sample's own instant: compared with the ground truth and the reference by it
        row["stamp"] = b.t
    return row


RECENT_FRAMES_S = 60.0  # [s] of frames a restarted recorder checks against: several times the localizer's cache


class Recorder:
    def __init__(self, node: ServiceNode, engine: Engine, run: str, scenario_text: str = "") -> None:
        self.node = node
        self.engine = engine
        self.run = run
        self.rows: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self._lock = threading.Lock()
        fleet = node.fleet
        kw: dict[str, Any] = {"mode": "queue", "order": "dedupe", "maxlen": 200_000}
        self.subs = {
            "pose_frames": node.subscriber(keys.poses(fleet), PoseFrame, name="rec_poses", recover=True, **kw),
            "commands": node.subscriber(keys.robot_cmd(fleet, "*"), RobotCommand, name="rec_cmds", **kw),
            "acks": node.subscriber(keys.robot_ack(fleet, "*"), Ack, name="rec_acks", **kw),
            "telemetry": node.subscriber(keys.telemetry(fleet, "*"), Telemetry, name="rec_tel", **kw),
            "truth": node.subscriber(keys.truth(fleet), GroundTruth, name="rec_truth", **kw),
            "events": node.subscriber(keys.events(fleet), Event, name="rec_events", recover=True, **kw),
            "service_stats": node.subscriber(keys.stats(fleet), ServiceStats, name="rec_stats", **kw),
            "rig_states": node.subscriber(keys.rig_state(fleet, "*"), (HeliState, PkmState),  # type: ignore[arg-type]
                                          name="rec_rigs", **kw),
            "manip_states": node.subscriber(keys.manipulator(fleet, "*"), ManipulatorState, name="rec_manip", **kw),
        }
        self.cmds = node.subscriber(keys.recorder_cmd(fleet), RecorderCommand, mode="queue", order="dedupe",
                                    name="rec_cmd")
        self.acks = node.publisher(keys.recorder_ack(fleet), Ack)
        self.text: TextWriter | None = None  # the live "Write To File", when on
        self.last_stamp: float | None = None
        self._pending: dict[str, list[Any]] = {}  # table -> envelopes not yet written
        self._gap_open = self._previous_end()
        self._gap_end: float | None = None  # the earliest row stored since the restart
        self._resumed: float | None = None  # the newest stamp when recording resumed
        # start -> end of every gap row of the run, its predecessors' too: rows recovered late fall
        # inside one (see flush)
        self._gaps = self._recorded_gaps()
        # a restarted recorder recovers the frames it missed from the localizer's cache of recent
        # ones — with them, the ones its predecessor stored: those are skipped, not stored twice
        self._stored_frames = self._recent_frames()
        self.skipped_frames = 0
        self._register_run(scenario_text)
        node.add_stats_hook(self._stats)

    def _register_run(self, scenario_text: str) -> None:
        with self.engine.begin() as conn:
            if conn.execute(select(db.runs.c.run).where(db.runs.c.run == self.run)).first() is None:
                conn.execute(insert(db.runs), [{"run": self.run, "started": time.time(), "fleet": self.node.fleet,
                                                "scenario": scenario_text, "info": {"db": str(self.engine.url)}}])

    def _previous_end(self) -> float | None:
        """Lab time of the last thing this run recorded before (a restart), else None: the newest
        stamp of any table, as :meth:`flush` stamps rows (a frame's capture time, else the message's
        stamp) — a gap then holds no row of any table."""
        with self.engine.begin() as conn:
            ends = [conn.execute(select(func.max(col)).where(db.TABLES[name].c.run == self.run)).scalar()
                    for name, col in db.STAMPS.items()]
        ends = [e for e in ends if e is not None]
        return max(ends) if ends else None

    def _recorded_gaps(self) -> dict[float, float]:
        g = db.gaps
        with self.engine.begin() as conn:
            return {float(a): float(b) for a, b in conn.execute(select(g.c.start, g.c.end).where(g.c.run == self.run))}

    def _recent_frames(self, window: float = RECENT_FRAMES_S) -> set[tuple[int, float]]:
        """(frame, capture time) of the pose frames this run stored in its last ``window`` seconds
        before a restart (empty on a first start)."""
        if self._gap_open is None:
            return set()
        pf = db.pose_frames
        with self.engine.begin() as conn:
            rows = conn.execute(select(pf.c.frame, pf.c.capture_time).where(
                pf.c.run == self.run, pf.c.capture_time >= self._gap_open - window))
            return {(int(f), float(c)) for f, c in rows}

    def _stats(self) -> dict[str, int]:
        with self._lock:
            out = {f"rec.{k}.rows": v for k, v in self.rows.items()}
            out["rec.pose_frames.already_stored"] = self.skipped_frames
            out.update({f"rec.{k}.received": v for k, v in self.received.items()})
        return out

    def flush(self, final: bool = False) -> int:
        """Write everything queued, one transaction; returns the rows written.  What a failed
        transaction did not write stays pending for the next flush (nothing is dropped).
        ``final``: the last flush (an open gap is written now)."""
        got: Counter[str] = Counter()
        for table, sub in self.subs.items():
            envs = sub.drain()
            if envs:
                got[table] += len(envs)
                self._pending.setdefault(table, []).extend(envs)
                newest = max(e.stamp for e in envs)
                self.last_stamp = newest if self.last_stamp is None else max(self.last_stamp, newest)
        with self._lock:
            self.received.update(got)
        if self._stored_frames and "pose_frames" in self._pending:
            frames = self._pending.pop("pose_frames")
            new = [e for e in frames if (e.body.frame, e.body.capture_time) not in self._stored_frames]
            self.skipped_frames += len(frames) - len(new)
            if new:
                self._pending["pose_frames"] = new
        if not self._pending and not (final and self._gap_open is not None and self._gap_end is not None):
            return 0
        batches: dict[str, list[dict[str, Any]]] = {}
        for table, envs in self._pending.items():
            for name, rows in to_rows(self.run, table, envs).items():
                batches.setdefault(name, []).extend(rows)
        gap_written = False
        stamps = ([r.get("capture_time", r.get("stamp", self.last_stamp)) for rows in batches.values() for r in rows]
                  if self._gaps or self._gap_open is not None else [])  # no gap: not needed
        # rows recovered inside a gap already written end it at the earliest of them, in the same
        # transaction: frames this recorder's query found later than GAP_SETTLE_S (a loaded machine's
        # late answer), or frames a predecessor was not running for (it went live after they were
        # captured, and was killed before anyone recovered them: the localizer's cache still holds
        # them when this one asks)
        gap_shrunk: list[tuple[float, float]] = []
        for g0, g1 in self._gaps.items():
            inside = [t for t in stamps if g0 < t < g1]
            if inside:
                gap_shrunk.append((g0, min(inside)))
        if self._gap_open is not None and self.last_stamp is not None:
            # the gap ends at the earliest row stored since the restart: the frames recovered from the
            # localizer's cache may arrive a flush or more after the first (a heartbeat, then a query),
            # so the row is written once GAP_SETTLE_S of recorded time has passed, or at the end
            later = [t for t in stamps if t > self._gap_open]
            if later:
                self._gap_end = min(later) if self._gap_end is None else min(self._gap_end, min(later))
                self._resumed = self.last_stamp if self._resumed is None else self._resumed
            if self._gap_end is not None and (final or self.last_stamp - (self._resumed or 0.0) >= GAP_SETTLE_S):
                batches.setdefault("gaps", []).append({"run": self.run, "start": self._gap_open, "end": self._gap_end,
                                                       "reason": "recorder was not running"})
                gap_written = True
        n = 0
        with self.engine.begin() as conn:
            for name, rows in batches.items():
                if rows:
                    conn.execute(insert(db.TABLES[name]), rows)
                    n += len(rows)
            g = db.gaps
            for g0, g1 in gap_shrunk:
                conn.execute(update(g).where(g.c.run == self.run, g.c.start == g0).values(end=g1))
        self._pending.clear()
        for g0, g1 in gap_shrunk:
            self._gaps[g0] = g1
            log.info("gap from %.3f s now ends at %.3f s: rows recovered after it was written", g0, g1)
        if self.text is not None:
            try:
                self.text.write(batches)
            except OSError as exc:  # a full disk stops the text files, never the database
                log.error("Write To File stopped: %s", exc)
                self.node.event("error", f"recorder: Write To File stopped: {exc}")
                self.text.close()
                self.text = None
        if gap_written:
            assert self._gap_open is not None and self._gap_end is not None
            self._gaps[self._gap_open] = self._gap_end
            self._gap_open = self._gap_end = self._resumed = None
        with self._lock:
            for name, rows in batches.items():
                self.rows[name] += len(rows)
        return n

    def command(self, cmd: RecorderCommand) -> tuple[bool, str]:
        """Switch the live text files on (into ``cmd.directory``) or off; (ok, reason)."""
        if cmd.action == "text_off":
            if self.text is None:
                return True, "Write To File was off"
            path, rows = self.text.directory, self.text.rows
            self.text.close()
            self.text = None
            return True, f"Write To File off: {rows} rows in {path}"
        if self.text is not None:
            self.text.close()
        try:
            self.text = TextWriter(Path(cmd.directory or "."))
        except OSError as exc:
            self.text = None
            return False, f"cannot write to {cmd.directory}: {exc.strerror or exc}"
        return True, f"Write To File on: {self.text.directory.resolve()}"

    def _serve_commands(self) -> None:
        for env in self.cmds.drain():
            ok, reason = self.command(env.body)
            state = "text_on" if self.text is not None else "text_off"
            self.acks.put(Ack(cmd_id=env.body.cmd_id, ok=ok, state=state, reason=reason[:500]))
            self.node.event("info" if ok else "warning", f"recorder: {reason}")
            self.node.info["write_to_file"] = str(self.text.directory) if self.text is not None else "off"

    def run_forever(self) -> None:
        stop = self.node.stop_event
        while not stop.wait(FLUSH_S):
            try:
                self.flush()  # the rows of a switch-on are those written after it (this batch on)
                self._serve_commands()
            except Exception:  # a database hiccup must not lose what is queued: retry next round
                log.exception("flush failed; retrying")
        self.flush(final=True)
        if self.text is not None:
            self.text.close()


def resolve_url(url: str | None, rs: RecordingSettings, env: dict[str, str] | None = None) -> str:
    """``url``, else ``$LAB_DB``, else the run's own SQLite file next to its recordings."""
    env = dict(os.environ) if env is None else env
    return url or env.get("LAB_DB") or db.default_url(rs.directory / rs.run_id)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mechalab.services.console.recorder",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--db", help="SQLAlchemy URL (default: $LAB_DB or sqlite:///recordings/<run>/lab.db)")
    args = parser.parse_args(argv)
    setup_logging("recorder")
    stop = stop_on_signals(StopEvent(), "recorder")
    try:
        rs = RecordingSettings.from_env()
        run = rs.run_id
        url = resolve_url(args.db, rs)
        engine = db.connect(url)
        scenario = os.environ.get("LAB_SCENARIO", "")
        text = Path(scenario).read_text() if scenario and Path(scenario).is_file() else ""
        node = ServiceNode("recorder", stop_event=stop, announce=False)
    except (ConfigError, OSError) as exc:
        log.error("%s", exc)
        return 2
    with node:  # closed on every path out, an exception's too
        rec = Recorder(node, engine, run, text)
        node.announce()  # live = subscribed: what is published from now on is recorded
        node.info.update({"db": url, "run": run})
        log.info("recording run %s into %s", run, url)
        rec.run_forever()
    log.info("recorded %s", dict(rec.rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
