"""The fleet's Rerun writer: the one process of a live run that imports rerun-sdk.

Every live service logs its recording onto the bus (:class:`mechalab.protocol.rerun_bus.BusRecording`,
``LAB_RERUN_VIA=bus``); this service replays each service's batches, in the order it sent them,
into that service's own recording with rerun's archetypes — ``recordings/<run>/<service>.rrd``
under ``LAB_RERUN=save``, the viewer under ``connect`` / ``spawn`` — one recording id for the run,
each with the default blueprint it names. rerun-sdk's ~65 MB of RSS is paid once, here, not by
every service (issue 16: 150 MB a service).

Its files have no rerun footer (the manifest of every chunk, held in memory until the file
closes): with it the writer grew by ~0.07 MB/s for 4 robots and the rigs (+17 MB in 4 minutes,
~250 MB an hour of a running lab); without, it stays flat, and a viewer reads the file by
scanning it (``RrdReader.stream()``; ``store()`` and lazy random access need the footer).

A record that fails its checks (:func:`~mechalab.protocol.rerun_bus.decode_records`) or that rerun
refuses is counted (``rerun.refused``), logged with its reason, and skipped; the rest of the batch
is written. On SIGTERM it writes what has arrived and flushes every recording; ``lab up`` stops it
after the services that log to it (their last batches are in the files).
"""

from __future__ import annotations

import argparse
import logging
import time
from typing import Any

from mechalab.protocol import keys
from mechalab.protocol.bus import Subscriber
from mechalab.protocol.codec import Envelope
from mechalab.protocol.errors import ConfigError, ProtocolError
from mechalab.protocol.messages import RerunBatch
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals
from mechalab.protocol.recording import RecordingSettings, start_recording
from mechalab.protocol.rerun_bus import Record, decode_records

__all__ = ["RerunWriter", "main"]

log = logging.getLogger("mechalab.rerun_writer")
WAIT_S = 0.5  # [s] the longest the loop waits for a batch before it looks at its stop event
FLUSH_TIMEOUT_S = 5.0  # [s] for each recording's last flush on the way out
REPORT_EVERY = 100  # refused records: the first few in the log, then one line per this many


def _one_scalar(r: Record) -> tuple[str, float, float] | None:
    """(timeline, t, value) of a record that is one number of a time series on one duration
    timeline — most of what the services log (the robots' four plots a robot at 10 Hz)."""
    lg = r.logged
    if (lg.archetype != "Scalars" or lg.constructor or r.static or lg.kwargs or len(lg.args) != 1
            or len(r.times) != 1 or r.times[0][1] != "duration"):
        return None
    v = lg.args[0]
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return r.times[0][0], float(r.times[0][2]), float(v)


class RerunWriter:
    """Replays the services' batches into their recordings (see the module docstring)."""

    def __init__(self, node: ServiceNode, settings: RecordingSettings) -> None:
        import rerun

        if settings.via != "direct":
            raise ConfigError("the Rerun writer writes its recordings itself: LAB_RERUN_VIA=direct")
        self.rr = rerun
        self.node = node
        self.settings = settings
        self.streams: dict[str, Any] = {}
        # the time series held per recording and entity, sent as columns every recording's flush_s:
        # a row a value through rerun's batcher cost the writer twice the CPU (64 robots: 21 → 11 % of a core)
        self.series: dict[str, dict[str, tuple[str, list[float], list[float]]]] = {}
        self.due: dict[str, float] = {}
        self.streams_flush_s: dict[str, float] = {}
        self.records = self.refused = self.batches = 0
        self.sub: Subscriber[RerunBatch] = node.subscriber(keys.rerun(node.fleet), RerunBatch, mode="queue",
                                                            order="dedupe", maxlen=4096, name="rerun")
        node.add_stats_hook(lambda: {"rerun.records": self.records, "rerun.refused": self.refused,
                                     "rerun.batches": self.batches, "rerun.recordings": len(self.streams)})

    def _refuse(self, service: str, why: str) -> None:
        self.refused += 1
        if self.refused <= 10 or self.refused % REPORT_EVERY == 0:
            log.warning("%s: a record refused (%d so far): %s", service, self.refused, why)

    def _stream(self, b: RerunBatch) -> Any:
        rec = self.streams.get(b.service)
        if rec is None:
            rec = start_recording(b.service, self.settings, blueprint=b.blueprint or None, save_flush_s=b.flush_s,
                                  footer=False)
            self.streams[b.service] = rec
            self.streams_flush_s[b.service] = b.flush_s
            log.info("recording %s (%s)", b.service, self.settings.mode)
        return rec

    def write(self, env: Envelope[RerunBatch]) -> None:
        b = env.body
        try:
            rec = self._stream(b)
        except (ConfigError, OSError, ValueError) as exc:
            self._refuse(b.service, f"its recording cannot start: {exc}")
            return
        if rec is None:  # LAB_RERUN=off: nothing is recorded
            return
        self.batches += 1
        rr = self.rr
        series = self.series.setdefault(b.service, {})
        for r in decode_records(b.records):
            if isinstance(r, ProtocolError):
                self._refuse(b.service, str(r))
                continue
            one = _one_scalar(r)
            held = series.get(r.entity)
            if held is not None and (one is None or held[0] != one[0]):
                self._send_series(b.service, rec, r.entity)  # the entity's values so far go first: its order kept
            if one is not None:
                timeline, t, value = one
                times, values = series.setdefault(r.entity, (timeline, [], []))[1:]
                times.append(t)
                values.append(value)
                continue
            try:
                rec.reset_time()
                for timeline, kind, value in r.times:
                    rec.set_time(timeline, **{kind: value})
                cls = getattr(rr, r.logged.archetype)
                make = cls.from_fields if r.logged.constructor == "from_fields" else cls
                rec.log(r.entity, make(*r.logged.args, **r.logged.kwargs), static=r.static)
                self.records += 1
            except Exception as exc:  # rerun's own checks (a shape, a field): this record, not the rest
                self._refuse(b.service, f"{r.entity}: {r.logged.archetype}: {type(exc).__name__}: {exc}")
        self.due.setdefault(b.service, time.monotonic() + b.flush_s)
        self.flush_due()

    def flush_due(self) -> None:
        """Send the series of every recording whose ``flush_s`` has passed since it last sent them."""
        now = time.monotonic()
        for service, due in list(self.due.items()):
            if now >= due and self.series.get(service):
                self.send_all_series(service)
                self.due[service] = now + self.streams_flush_s[service]

    def _send_series(self, service: str, rec: Any, entity: str) -> None:
        """One entity's held values as one column chunk (what rerun's batcher makes of its rows)."""
        timeline, times, values = self.series[service].pop(entity)
        rr = self.rr
        try:
            rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, duration=times)],
                             columns=rr.Scalars.columns(scalars=values))
            self.records += len(values)
        except Exception as exc:
            self._refuse(service, f"{entity}: Scalars: {type(exc).__name__}: {exc}")

    def send_all_series(self, service: str | None = None) -> None:
        for svc in [service] if service is not None else list(self.series):
            rec = self.streams.get(svc)
            for entity in list(self.series.get(svc, {})):
                self._send_series(svc, rec, entity)

    def run_forever(self) -> None:
        stop = self.node.stop_event
        while not stop.is_set():
            env = self.sub.get(timeout=WAIT_S)
            if env is not None:
                self.write(env)
            self.flush_due()  # a service that went quiet: its last values too
        for env in self.sub.drain():  # what arrived before the stop
            self.write(env)
        self.send_all_series()
        for rec in self.streams.values():
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mechalab.services.console.rerun_writer",
                                     description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    setup_logging("rerun")
    stop = stop_on_signals(StopEvent(), "rerun")
    try:
        settings = RecordingSettings.from_env()
        node = ServiceNode("rerun", stop_event=stop, announce=False)
    except (ConfigError, OSError) as exc:
        log.error("%s", exc)
        return 2
    with node:
        try:
            writer = RerunWriter(node, settings)
        except ConfigError as exc:
            log.error("%s", exc)
            return 2
        node.announce()  # live = subscribed: what is logged from now on is written
        node.info.update({"run": settings.run_id, "rerun": settings.mode})
        t0 = time.monotonic()
        writer.run_forever()
    log.info("wrote %d records of %d recordings in %.0f s (%d refused)", writer.records, len(writer.streams),
             time.monotonic() - t0, writer.refused)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
