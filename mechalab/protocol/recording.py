"""Start Rerun logging for a service, one recording id for the whole run.

Environment (set by the launcher for every service of a run):

* ``LAB_RUN_ID`` — the recording id shared by all services (default: a new ``run-<utc time>``);
* ``LAB_RERUN`` — ``save`` (default: ``recordings/<run>/<service>.rrd``, headless), ``connect``
  (stream to a viewer at ``LAB_RERUN_URL``, default rerun's local gRPC address), ``spawn`` (start a
  viewer), ``off``;
* ``LAB_RECORDINGS`` — the directory of runs (default ``recordings``);
* ``LAB_RERUN_VIA`` — ``direct`` (default: this process writes its recording with rerun-sdk) or
  ``bus`` (a live service: it logs into a :class:`~mechalab.protocol.rerun_bus.BusRecording` and
  the fleet's Rerun writer, ``mechalab.services.console.rerun_writer``, writes it; compose.yaml
  gives every service but the writer ``bus``).

``rerun`` is imported only here and only when this process writes a recording: it costs ~65 MB of
RSS (pyarrow and the native SDK), which a live service should not pay (issue 16: 150 MB a service).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.keys import chunk

if TYPE_CHECKING:
    import rerun as rr

    from mechalab.protocol.node import ServiceNode
    from mechalab.protocol.rerun_bus import BusRecording

__all__ = ["RecordingSettings", "archetypes", "new_run_id", "start_recording"]

APPLICATION_ID = "mechalab"


def new_run_id() -> str:
    return time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())


@dataclass(frozen=True)
class RecordingSettings:
    mode: Literal["save", "connect", "spawn", "off"]
    run_id: str
    directory: Path
    url: str | None = None
    via: Literal["direct", "bus"] = "direct"

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> RecordingSettings:
        env = dict(os.environ) if env is None else env
        mode = env.get("LAB_RERUN", "save").strip().lower() or "save"
        if mode not in ("save", "connect", "spawn", "off"):
            raise ConfigError(f"LAB_RERUN={mode!r} must be save, connect, spawn or off")
        run_id = chunk(env.get("LAB_RUN_ID") or new_run_id(), "LAB_RUN_ID")
        via = env.get("LAB_RERUN_VIA", "direct").strip().lower() or "direct"
        if via not in ("direct", "bus"):
            raise ConfigError(f"LAB_RERUN_VIA={via!r} must be direct or bus")
        return cls(mode, run_id, Path(env.get("LAB_RECORDINGS", "recordings")),  # type: ignore[arg-type]
                   env.get("LAB_RERUN_URL"), via)  # type: ignore[arg-type]

    def path_for(self, service: str) -> Path:
        return self.directory / self.run_id / f"{chunk(service, 'service')}.rrd"


SAVE_FLUSH_S = 1.0  # [s] how long a saving recording batches its rows into one chunk per entity


def start_recording(
    service: str, settings: RecordingSettings | None = None, blueprint: str | Callable[[], Any] | None = None,
    save_flush_s: float = SAVE_FLUSH_S, node: ServiceNode | None = None, footer: bool = True,
) -> rr.RecordingStream | BusRecording | None:
    """The recording of ``service``: None when ``LAB_RERUN=off``; a
    :class:`~mechalab.protocol.rerun_bus.BusRecording` on ``node``'s bus when ``LAB_RERUN_VIA=bus``
    (the Rerun writer saves it, batched for ``save_flush_s``); else a :class:`rerun.RecordingStream`
    of this process, a saved one batching its rows for ``save_flush_s`` (a service logging many
    entities asks for longer). ``blueprint`` — a name of ``rerun_log.BLUEPRINTS`` or a factory —
    makes the recording's default blueprint, only when there is a recording: a service that
    records nothing never imports rerun (0.6 s of CPU and ~40 MB at its start). ``footer``: a saved
    file ends with rerun's manifest of its chunks, which the process holds until then — the live
    writer, whose recordings last as long as the lab runs, goes without (see rerun_writer)."""
    settings = settings or RecordingSettings.from_env()
    if settings.mode == "off":
        return None
    if settings.via == "bus" and node is not None:
        import zenoh

        from mechalab.protocol import keys
        from mechalab.protocol.messages import RerunBatch
        from mechalab.protocol.rerun_bus import BusRecording

        if blueprint is not None and not isinstance(blueprint, str):
            raise ConfigError(f"{service}: a recording over the bus names its blueprint (rerun_log.BLUEPRINTS)")
        from mechalab.protocol.bus import Presence

        pub = node.publisher(keys.rerun(node.fleet, service), RerunBatch, express=False,
                             priority=zenoh.Priority.BACKGROUND)
        bus = BusRecording(pub, service, blueprint or "", save_flush_s, writer_up=False)
        bus.presence = Presence(node.session, keys.alive(node.fleet, "rerun"), on_change=bus.writer_seen)
        return bus
    import rerun as rr

    from mechalab.protocol.rerun_log import BLUEPRINTS

    bp = (BLUEPRINTS[blueprint] if isinstance(blueprint, str) else blueprint)() if blueprint is not None else None

    if settings.mode == "save":  # a file: batch for a second (5x fewer chunks than the 0.2 s default:
        # a chunk's schema outweighs the few rows a service logs in 0.2 s — 230 kB/s became the figure in
        # the README for four robots)
        from datetime import timedelta

        rec = rr.RecordingStream(APPLICATION_ID, recording_id=settings.run_id,
                                 batcher_config=rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=save_flush_s)))
    else:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=settings.run_id)
    if settings.mode == "save":
        path = settings.path_for(service)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path, default_blueprint=bp, write_footer=footer)
    elif settings.mode == "connect":
        rec.connect_grpc(settings.url, default_blueprint=bp) if settings.url else rec.connect_grpc(
            default_blueprint=bp
        )
    else:
        rec.spawn(default_blueprint=bp)
    rec.log(f"mechalab/services/{service}", rr.TextLog(f"{service} started", level=rr.TextLogLevel.INFO))
    return rec


def archetypes(rec: Any) -> Any:
    """What logging code calls ``rr``: rerun's archetypes for a recording of this process, the
    bus's stand-ins (:data:`~mechalab.protocol.rerun_bus.archetypes`) for a BusRecording."""
    bus = getattr(rec, "archetypes", None)
    if bus is not None:
        return bus
    import rerun

    return rerun
