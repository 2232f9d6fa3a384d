"""Localizer service: ``python -m mechalab.services.localizer [--camera rendered|ideal]``;
``python -m mechalab.services.localizer calibrate`` recomputes the camera calibration.

Every 40 ms (25 Hz) a frame is captured: the robots' ground truth (batched per simulating
process, extrapolated to the capture instant with each body's v, ω) is rendered through the
true camera, the detector finds the LED markers with the *calibrated* camera, and one
:class:`~mechalab.protocol.messages.PoseFrame` is broadcast — sequence, capture time, measured period,
processing time, the robots found, and for every robot on the bus (liveliness) that was not
found its count of consecutive misses: the original console line.  ``--camera ideal`` skips the
pixels (poses = truth), for tests of everything else.

Stats: achieved frame rate and jitter, processing time (median and p99 over the last 250
frames), latency capture -> publish, detections and misses.  Rerun: the camera frame
(downsampled 2x, every 5th frame, JPEG at quality 80: 22x smaller than the raw frame) with the
detections drawn, and the poses in the world view.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from collections import deque
from typing import Any

import cv2
import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.bus import Presence
from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.messages import GroundTruth, MissCounter, PoseFrame, RobotPose
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals
from mechalab.protocol.recording import archetypes, start_recording
from mechalab.services.localizer.calibration import Calibration, load_or_calibrate
from mechalab.services.localizer.detect import Detection, Detector
from mechalab.services.localizer.markers import MAX_ID
from mechalab.services.localizer.render import Body, Renderer

__all__ = ["Localizer", "main"]

log = logging.getLogger("mechalab.localizer")
FRAME_HZ = 25.0
# [frames] the pose publisher keeps the last 10 s for the recorder to recover what the router dropped
# on its way there (a queue full while the recorder's process stalled): the database keeps every frame
POSE_CACHE = 250
RERUN_EVERY = 5  # frames
JPEG_QUALITY = 80  # recorded camera frames: 15 kB against 328 kB raw (4 robots), the LEDs still sharp


def bodies_at(truths: list[GroundTruth], t: float, max_age: float = 0.5) -> list[Body]:
    """Every body of the truth messages stamped within ``max_age`` of ``t`` (before or after it),
    moved to time ``t`` along its v, ω."""
    out = []
    for g in truths:
        dt = t - g.t
        if not -max_age <= dt <= max_age:
            continue
        for b in g.bodies:
            th = b.theta + b.omega * dt
            if abs(b.omega) > 1e-9:  # arc
                x = b.x + b.v / b.omega * (np.sin(th) - np.sin(b.theta))
                y = b.y - b.v / b.omega * (np.cos(th) - np.cos(b.theta))
            else:
                x, y = b.x + b.v * np.cos(b.theta) * dt, b.y + b.v * np.sin(b.theta) * dt
            out.append(Body(b.robot, float(x), float(y), float(th), b.v, b.omega, b.leds_failed))
    return out


class TruthHistory:
    """The last ``span`` seconds of ground truth from each simulating process, so that a frame
    captured at ``t`` draws each body from its sample nearest ``t``. A camera captures on its own
    trigger: a frame whose processing starts late (this process descheduled between the tick and
    the render) is still the picture of its capture instant, and by then the newest truth can be
    100 ms past it — the latest sample alone would then be moved back along a circular arc
    instead of read where it was measured."""

    def __init__(self, span: float = 0.5) -> None:
        self.span = span
        self._by_key: dict[str, deque[GroundTruth]] = {}

    def add(self, key: str, truth: GroundTruth) -> None:
        q = self._by_key.setdefault(key, deque())
        if q and truth.t <= q[-1].t:
            if truth.t >= q[-1].t - self.span:
                return  # a late copy: not newer than what is here
            q.clear()  # lab time went back (a clock reset): the old samples describe nothing now
        q.append(truth)
        while q[0].t < truth.t - self.span:
            q.popleft()

    def nearest(self, t: float) -> list[GroundTruth]:
        """Per process, the sample whose stamp is nearest ``t``."""
        return [min(q, key=lambda g: abs(g.t - t)) for q in self._by_key.values() if q]


class Localizer:
    def __init__(self, node: ServiceNode, calibration: Calibration | None = None,
                 failures: dict[int, int] | None = None, occluders: np.ndarray | None = None, seed: int = 0) -> None:
        """``calibration`` None: the ideal camera (poses = truth, no pixels)."""
        self.node = node
        self.camera = "ideal" if calibration is None else "rendered"
        self.occluders = occluders
        self.detector: Detector | None = None
        self.renderer: Renderer | None = None  # the ideal camera renders nothing
        if calibration is not None:
            self.renderer = Renderer(seed=seed, failures=dict(failures or {}))
            node.info["calibration_rms_px"] = f"{calibration.rms_px:.3f}"
            self.detector = Detector(calibration.camera)
            self.detector.detect(self.renderer.render([]))  # compile the kernels before keeping time
        fleet = node.fleet
        self.truth = node.subscriber(keys.truth(fleet), GroundTruth, mode="queue", maxlen=1024, name="truth")
        self.history = TruthHistory()
        self.roster = Presence(node.session, keys.alive(fleet, "robot_agent"))
        self.pub = node.publisher(keys.poses(fleet), PoseFrame, priority=None, cache=POSE_CACHE)
        self.misses: dict[int, int] = {}
        self.processing: deque[float] = deque(maxlen=250)
        self.latency: deque[float] = deque(maxlen=250)
        self.frame = 0
        self.last_capture: float | None = None
        self.rec = start_recording("localizer", blueprint="fleet", node=node)
        node.add_stats_hook(self._stats)

    def _stats(self) -> dict[str, int]:
        if self.processing:
            p = np.array(self.processing) * 1e3
            lat = np.array(self.latency) * 1e3
            self.node.info.update({"processing_ms_p50": f"{np.median(p):.2f}", "processing_ms_p99":
                                   f"{np.percentile(p, 99):.2f}", "latency_ms_p50": f"{np.median(lat):.2f}",
                                   "camera": self.camera})
        return {"frames": self.frame, "robots_missing": sum(1 for m in self.misses.values() if m > 0)}

    def roster_ids(self) -> set[int]:
        out = set()
        for k in self.roster.alive():
            _, inst = keys.parse_alive(k)
            if inst.isdigit():
                out.add(int(inst))
        return out

    def step(self, t_capture: float) -> PoseFrame:
        t0 = time.perf_counter()
        for key, env in self.truth.drain_with_keys():
            self.history.add(key, env.body)
        truths = self.history.nearest(t_capture)
        bodies = bodies_at(truths, t_capture)
        img = None
        if self.detector is None or self.renderer is None:
            found = [Detection(b.robot, b.x, b.y, float(np.angle(np.exp(1j * b.theta))), 0.0, 0, (0.0, 0.0))
                     for b in bodies if 0 <= b.robot <= MAX_ID]
        else:
            img = self.renderer.render(bodies, self.occluders)
            found = self.detector.detect(img)
        ids = {d.robot for d in found}
        expected = self.roster_ids() | set(self.misses)
        for rid in expected:
            self.misses[rid] = 0 if rid in ids else self.misses.get(rid, 0) + 1
        if expected - ids:
            self._why_missed(expected - ids, bodies, truths, t_capture)
        period = 1.0 / FRAME_HZ if self.last_capture is None else t_capture - self.last_capture
        self.last_capture = t_capture
        processing = time.perf_counter() - t0
        frame = PoseFrame(
            frame=self.frame, capture_time=t_capture, period=max(period, 0.0),
            processing_time=processing * self.node.clock.time_scale,
            poses=[RobotPose(id=d.robot, x=d.x, y=d.y, theta=d.theta) for d in found],
            not_found=[MissCounter(id=r, misses=self.misses[r]) for r in sorted(expected - ids)])
        self.pub.put(frame)
        self.latency.append(self.node.clock.now() - t_capture)
        self.processing.append(processing)
        if self.rec is not None and self.frame % RERUN_EVERY == 0:
            self._log(t_capture, img, found)
        self.frame += 1
        return frame

    def _why_missed(self, missing: set[int], bodies: list[Body], truths: list[GroundTruth], t_capture: float) -> None:
        """Why a robot the roster expects is not in the frame, counted and logged once an episode: its
        ground truth too old to draw (the process simulating it is late: the camera cannot know
        where it is), none heard at all, or drawn and not detected (LEDs failed, occluded, outside
        the image, or the detector's miss)."""
        drawn = {b.robot: b for b in bodies}
        ages = {b.robot: t_capture - g.t for g in truths for b in g.bodies}
        for rid in sorted(missing):
            if rid in drawn:
                why, b = "undetected", drawn[rid]
                text = (f"drawn at ({b.x:.3f}, {b.y:.3f}) m, {b.theta:.2f} rad, LEDs failed {b.leds_failed:#x}, "
                        "not detected")
            elif rid in ages:
                why, text = "truth_stale", f"its nearest ground truth is {ages[rid]:+.2f} s from the capture, not drawn"
            else:
                why, text = "no_truth", "no ground truth heard"
            self.node.counters.inc(f"miss.{why}")
            if self.misses[rid] == 1:
                log.warning("robot %d not found in frame %d: %s", rid, self.frame, text)

    def _log(self, t: float, img: np.ndarray | None, found: list[Detection]) -> None:
        rr = archetypes(self.rec)

        from mechalab.protocol.rerun_log import TIMELINE

        rec = self.rec
        try:
            rec.set_time(TIMELINE, duration=t)
            rec.set_time("frame", sequence=self.frame)
            if img is not None:
                ok, jpeg = cv2.imencode(".jpg", img[::2, ::2], [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                if ok:
                    rec.log("camera/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
                if found:
                    rec.log("camera/detections", rr.Points2D([(d.px[0] / 2, d.px[1] / 2) for d in found], radii=6.0,
                                                             labels=[str(d.robot) for d in found],
                                                             colors=[[60, 220, 90]]))
                else:
                    rec.log("camera/detections", rr.Clear(recursive=False))
            if found:
                rec.log("world/detections", rr.Points2D([(d.x, d.y) for d in found], radii=0.03,
                                                        labels=[str(d.robot) for d in found],
                                                        colors=[[60, 220, 90]]))
        except Exception as exc:  # recording must never stop the camera
            log.warning("rerun logging failed: %s", exc)
            self.rec = None

    def run(self) -> None:
        for _k, t in self.node.rate_loop("frame", FRAME_HZ):
            try:
                self.step(t)
            except Exception:  # one bad frame must not stop the broadcast
                log.exception("frame failed")
                self.node.counters.inc("frame_errors")


def _parse_failures(items: list[str]) -> dict[int, int]:
    out = {}
    for it in items:
        try:
            rid, mask = it.split(":")
            out[int(rid)] = int(mask, 0)
        except ValueError:
            raise ConfigError(f"--fail {it!r}: expected ROBOT:MASK, e.g. 3:0x4") from None
    return out


def _scenario_seed(path: str | None) -> int:
    """The renderer's seed: the fleet scenario's, as ``lab sim`` renders it (the same LED mounting
    errors, so offline and live runs of a scenario see the same camera biases), else 0."""
    if not path:
        return 0
    from mechalab.protocol.scenario import scenario_kind

    if not scenario_kind(path).camera:
        return 0
    try:
        from mechalab.protocol.scenario import load_scenario

        return load_scenario(path).seed
    except ScenarioError:
        return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mechalab.services.localizer", description=__doc__.splitlines()[0])
    parser.add_argument("command", nargs="?", default="run", choices=("run", "calibrate"))
    parser.add_argument("--camera", choices=("rendered", "ideal"), default=os.environ.get("LAB_CAMERA") or "rendered",
                        help="rendered (default; $LAB_CAMERA) or ideal (ground truth, no image)")
    parser.add_argument("--fail", action="append", default=[], metavar="ROBOT:MASK",
                        help="LEDs that do not light (bit 0 centre, 1 anchor, 2+j j-th code LED)")
    parser.add_argument("--occluder", action="append", default=[], metavar="X,Y,R",
                        help="a disk [m] hiding the LEDs under it")
    args = parser.parse_args(argv)
    setup_logging("localizer")
    if args.command == "calibrate":
        cal = load_or_calibrate(force=True)
        print(f"calibrated from {cal.views} views: RMS {cal.rms_px:.3f} px, "
              f"extrinsic RMS {cal.extrinsic_rms_px:.3f} px")
        return 0
    stop = stop_on_signals(StopEvent(), "localizer")
    try:
        failures = _parse_failures(args.fail)
        occ = np.array([[float(v) for v in o.split(",")] for o in args.occluder]).reshape(-1, 3) if args.occluder \
            else None
    except (ConfigError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    # calibrate (or load it) before going live on the bus: once live, frames must flow
    cal = load_or_calibrate() if args.camera == "rendered" else None
    try:
        node = ServiceNode("localizer", stop_event=stop, announce=False)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    with node:  # closed on every path out, an exception's too
        loc: Any = Localizer(node, cal, failures, occ, seed=_scenario_seed(os.environ.get("LAB_SCENARIO") or None))
        node.announce()  # live = built (renderer, detector kernels, recording): frames flow from now on
        log.info("localizer up (%s camera)", args.camera)
        loc.run()
    if loc.rec is not None:
        loc.rec.flush(timeout_sec=2.0)
    log.info("published %d pose frames (0..%d)", loc.frame, loc.frame - 1)
    return 0
