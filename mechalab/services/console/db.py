"""The lab's database (SQLAlchemy Core): SQLite file by default, any SQLAlchemy URL (PostgreSQL...).

Tables (every row carries ``run`` and the bus envelope's ``sender``/``seq``/``stamp`` where it
came from the bus; times are lab seconds):

=============  ================================================================================
runs           run, started (unix s), fleet, scenario (YAML text), info (JSON)
pose_frames    one per camera frame: frame, capture_time, period, processing_time, found
poses          one per robot found in a frame: frame, capture_time, robot, x, y, theta
not_found      one per robot missed in a frame: frame, capture_time, robot, misses
truth          ground truth: t, robot, x, y, theta, v, omega (evaluation only)
commands       cmd_id, action, targets (JSON), body (the command as JSON), stamp
acks           cmd_id, robot, ok, state, reason, stamp
telemetry      robot, stamp, state, mode, controller, pose (x, y, theta), pose_age, reference
               (x_ref, y_ref, theta_ref), e_pos, e_head, u_v, u_w (commanded), u_v_raw, u_w_raw (before
               the limits), apf (1: in an APF area), wheel speeds, torques,
               battery, ir_min, link kind and counters (tx, rx, rejected, crc_errors, seq_gaps, lost)
events         stamp, level, text, fields (JSON)
rig_states     rig (heli | pkm | manip), stamp, state (JSON; manip: one swarm member's ManipulatorState)
service_stats  one heartbeat (1 Hz) of a service: service, instance, cpu, rss, loops, counters (JSON)
gaps           the recorder was not recording: start, end (lab s), reason
sweeps         one per ``lab sweep``: sweep (its id), created, spec (JSON: scenario text, grid, seeds, mode)
sweep_runs     one per run of a sweep: run_key, sweep, scenario, mode, seed, params (JSON), status
               (ok | failed | timeout), error, figures (JSON: the row's metrics), finished
=============  ================================================================================

Indexes serve the usual queries: a robot's time series in a run, a frame by number, a command's
acks.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    Engine,
    Float,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    create_engine,
    event,
    inspect,
    text,
)

__all__ = ["STAMPS", "TABLES", "connect", "default_url", "metadata"]

metadata = MetaData()


def _env(*cols: Column) -> list[Column]:
    return [Column("run", String(64), nullable=False), Column("sender", String(64)), Column("seq", Integer),
            Column("stamp", Float), *cols]


runs = Table("runs", metadata, Column("run", String(64), primary_key=True), Column("started", Float),
             Column("fleet", String(64)), Column("scenario", Text), Column("info", JSON))
pose_frames = Table("pose_frames", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                    *_env(Column("frame", Integer), Column("capture_time", Float), Column("period", Float),
                          Column("processing_time", Float), Column("found", Integer)))
poses = Table("poses", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
              Column("run", String(64), nullable=False), Column("frame", Integer), Column("capture_time", Float),
              Column("robot", Integer), Column("x", Float), Column("y", Float), Column("theta", Float))
not_found = Table("not_found", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                  Column("run", String(64), nullable=False), Column("frame", Integer), Column("capture_time", Float),
                  Column("robot", Integer), Column("misses", Integer))
truth = Table("truth", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
              *_env(Column("t", Float), Column("robot", Integer), Column("x", Float), Column("y", Float),
                    Column("theta", Float), Column("v", Float), Column("omega", Float)))
commands = Table("commands", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                 *_env(Column("cmd_id", Integer), Column("action", String(16)), Column("targets", JSON),
                       Column("body", JSON)))
acks = Table("acks", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
             *_env(Column("cmd_id", Integer), Column("robot", Integer), Column("ok", Boolean),
                   Column("state", String(16)), Column("reason", Text)))
_TEL_COLS = ["x", "y", "theta", "pose_age", "x_ref", "y_ref", "theta_ref", "e_pos", "e_head", "u_v", "u_w",
             "u_v_raw", "u_w_raw", "apf", "wheel_l", "wheel_r", "torque_l", "torque_r", "battery", "ir_min"]
telemetry = Table("telemetry", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                  *_env(Column("robot", Integer), Column("state", String(16)), Column("mode", String(16)),
                        Column("controller", String(64)), *(Column(c, Float) for c in _TEL_COLS),
                        *(Column(f"link_{c}", Integer) for c in ("tx", "rx", "rejected", "crc_errors", "seq_gaps",
                                                                   "lost")),
                        Column("link_kind", String(8)), Column("cmd_id", Integer)))
events = Table("events", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
               *_env(Column("level", String(8)), Column("text", Text), Column("fields", JSON)))
rig_states = Table("rig_states", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                   *_env(Column("rig", String(8)), Column("state", JSON)))
service_stats = Table("service_stats", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
                      *_env(Column("service", String(32)), Column("instance", String(32)), Column("cpu", Float),
                            Column("rss_mb", Float), Column("loops", JSON), Column("counters", JSON)))
gaps = Table("gaps", metadata, Column("id", Integer, primary_key=True, autoincrement=True),
             Column("run", String(64), nullable=False), Column("start", Float), Column("end", Float),
             Column("reason", Text))
# sweeps (``lab sweep``): one row a sweep (what was asked), one row a run (its figures); a run is
# named by its key (a hash of its scenario, parameters, seed and mode), so sweeps share runs
sweeps = Table("sweeps", metadata, Column("sweep", String(32), primary_key=True), Column("created", Float),
               Column("spec", JSON))
sweep_runs = Table("sweep_runs", metadata, Column("run_key", String(40), primary_key=True),
                   Column("sweep", String(32)), Column("scenario", String(64)), Column("mode", String(8)),
                   Column("seed", Integer), Column("params", JSON), Column("status", String(16)),
                   Column("error", Text), Column("figures", JSON), Column("finished", Float))

Index("ix_pose_frames_run_frame", pose_frames.c.run, pose_frames.c.frame)
Index("ix_poses_run_robot_t", poses.c.run, poses.c.robot, poses.c.capture_time)
Index("ix_not_found_run_robot", not_found.c.run, not_found.c.robot)
Index("ix_truth_run_robot_t", truth.c.run, truth.c.robot, truth.c.t)
Index("ix_commands_run_cmd", commands.c.run, commands.c.cmd_id)
Index("ix_acks_run_cmd", acks.c.run, acks.c.cmd_id, acks.c.robot)
Index("ix_telemetry_run_robot_t", telemetry.c.run, telemetry.c.robot, telemetry.c.stamp)
Index("ix_events_run_t", events.c.run, events.c.stamp)
Index("ix_service_stats_run_svc_t", service_stats.c.run, service_stats.c.service, service_stats.c.instance,
      service_stats.c.stamp)
Index("ix_rig_states_run_rig_t", rig_states.c.run, rig_states.c.rig, rig_states.c.stamp)

TABLES = {t.name: t for t in metadata.sorted_tables if "run" in t.c}  # a run's tables (the sweeps' are not)
# the lab time each row of a run's table is stamped with (a frame's capture time, else its message's
# stamp): what the recorder's gaps are judged on — no row of any of these lies inside a gap
STAMPS = {name: t.c.get("capture_time", t.c.get("stamp")) for name, t in TABLES.items()
          if name != "gaps" and ("capture_time" in t.c or "stamp" in t.c)}


def default_url(run_dir: Path) -> str:
    return f"sqlite:///{(run_dir / 'lab.db').resolve()}"


def connect(url: str, create: bool = True) -> Engine:
    """An engine for ``url`` with the schema created; SQLite in WAL mode (readers don't block the
    recorder, and a killed recorder leaves only whole transactions)."""
    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, future=True)
    if engine.dialect.name == "sqlite":
        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record) -> None:  # noqa: ANN001
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()
    if create:
        metadata.create_all(engine)
    _add_missing_columns(engine)
    return engine


def _add_missing_columns(engine: Engine) -> None:
    """Columns added to the schema since a database was made (all nullable) are added to it, so
    recordings of earlier versions still load; their rows hold NULL there."""
    insp = inspect(engine)
    present = set(insp.get_table_names())
    with engine.begin() as conn:
        for table in metadata.sorted_tables:
            if table.name not in present:
                continue
            have = {c["name"] for c in insp.get_columns(table.name)}
            for col in table.columns:
                if col.name not in have and col.nullable:
                    kind = col.type.compile(dialect=engine.dialect)
                    conn.execute(text(f'ALTER TABLE {table.name} ADD COLUMN "{col.name}" {kind}'))
