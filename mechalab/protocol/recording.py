"""Start Rerun logging for a service, one recording id for the whole run.

Environment (set by the launcher for every service of a run):

* ``LAB_RUN_ID`` — the recording id shared by all services (default: a new ``run-<utc time>``);
* ``LAB_RERUN`` — ``save`` (default: ``recordings/<run>/<service>.rrd``, headless), ``connect``
  (stream to a viewer at ``LAB_RERUN_URL``, default rerun's local gRPC address), ``spawn`` (start a
  viewer), ``off``;
* ``LAB_RECORDINGS`` — the directory of runs (default ``recordings``).

``rerun`` is imported only here and only when recording is on: it costs ~60 MB of RSS (pyarrow and
the native SDK), which services that do not record should not pay.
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

__all__ = ["RecordingSettings", "new_run_id", "start_recording"]

APPLICATION_ID = "mechalab"


def new_run_id() -> str:
    return time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())


@dataclass(frozen=True)
class RecordingSettings:
    mode: Literal["save", "connect", "spawn", "off"]
    run_id: str
    directory: Path
    url: str | None = None

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> RecordingSettings:
        env = dict(os.environ) if env is None else env
        mode = env.get("LAB_RERUN", "save").strip().lower() or "save"
        if mode not in ("save", "connect", "spawn", "off"):
            raise ConfigError(f"LAB_RERUN={mode!r} must be save, connect, spawn or off")
        run_id = chunk(env.get("LAB_RUN_ID") or new_run_id(), "LAB_RUN_ID")
        return cls(mode, run_id, Path(env.get("LAB_RECORDINGS", "recordings")), env.get("LAB_RERUN_URL"))  # type: ignore[arg-type]

    def path_for(self, service: str) -> Path:
        return self.directory / self.run_id / f"{chunk(service, 'service')}.rrd"


SAVE_FLUSH_S = 1.0  # [s] how long a saving recording batches its rows into one chunk per entity


def start_recording(
    service: str, settings: RecordingSettings | None = None, blueprint: Callable[[], Any] | None = None,
    save_flush_s: float = SAVE_FLUSH_S,
) -> rr.RecordingStream | None:
    """A :class:`rerun.RecordingStream` for ``service`` (None when ``LAB_RERUN=off``); a saved one
    batches its rows for ``save_flush_s`` (a service logging many entities asks for longer).
    ``blueprint`` makes the recording's default blueprint: called only when there is a recording,
    so a service that records nothing never imports rerun (0.6 s of CPU and ~40 MB at its start)."""
    settings = settings or RecordingSettings.from_env()
    if settings.mode == "off":
        return None
    import rerun as rr

    bp = blueprint() if blueprint is not None else None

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
        rec.save(path, default_blueprint=bp)
    elif settings.mode == "connect":
        rec.connect_grpc(settings.url, default_blueprint=bp) if settings.url else rec.connect_grpc(
            default_blueprint=bp
        )
    else:
        rec.spawn(default_blueprint=bp)
    rec.log(f"mechalab/services/{service}", rr.TextLog(f"{service} started", level=rr.TextLogLevel.INFO))
    return rec
