"""Service process of the Robotenis parallel robot rig.

Runs :class:`mechalab.services.pkm.rig.PkmRig` — the 2 kHz joint loop, the 120 Hz camera and visual loop,
the ball — in ticks of 40 joint periods at 50 Hz of lab time, so the simulated loops keep their
rates exactly whatever Python's scheduling does. Publishes ``PkmState`` every tick, acknowledges
every ``PkmCommand`` (serve, track, hit, stop, home) on ``rig/pkm/ack`` and reports every hit
attempt as an event. Logs to Rerun: the robot, ball, table and paddle in 3-D, the camera frame
with its detection, the visual error, the condition index and the joint torques.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import cv2
import numpy as np

from mechalab.protocol.messages import PkmCommand, PkmState
from mechalab.protocol.node import ServiceNode
from mechalab.protocol.recording import archetypes
from mechalab.protocol.rig_service import RigService, run_rig_service
from mechalab.services.pkm.ball import BALL_RADIUS, PADDLE_OFFSET, PADDLE_RADIUS, TABLE_X, TABLE_Y, TABLE_Z
from mechalab.services.pkm.estimator import ESTIMATORS
from mechalab.services.pkm.kinematics import ARM, COS_PHI, R_BASE, R_PLAT, SIN_PHI
from mechalab.services.pkm.limits import check_command
from mechalab.services.pkm.rig import JOINT_DT, PkmRig

log = logging.getLogger("mechalab.pkm")
TICK_HZ = 50.0  # [Hz] service ticks; each steps the rig 1/(TICK_HZ·JOINT_DT) = 40 joint periods
RERUN_EVERY = 5  # ticks per Rerun sample of the rig state (10 Hz, as the robots')
CAMERA_LOG_EVERY = 5  # log every 5th tick's camera frame to Rerun (10 Hz), JPEG, only with a ball in play


def command(rig: PkmRig, c: PkmCommand) -> tuple[bool, str]:
    """Apply one console command to the rig; (accepted, reason).  What it cannot do
    (``limits.check_command``) is refused, and changes nothing."""
    why = check_command(c)
    if why is not None:
        return False, why
    p = c.params
    if "estimator" in p:
        rig.set_estimator(ESTIMATORS[int(p["estimator"])])
    if c.action == "serve":
        if p.get("path", 0.0):
            axis = {0: "circle", 1: "x", 2: "y"}.get(int(p.get("axis", 0)), "circle")
            rig.carry(float(p.get("speed", 0.5)), float(p.get("radius", 0.15)), axis, float(p.get("depth", 0.35)))
        else:
            rig.serve(int(p.get("count", 1)), float(p.get("interval", 2.2)), float(p.get("spread", 0.08)))
    elif c.action == "track":
        if "n" in p:
            rig.ctrl = dataclasses.replace(rig.ctrl, n=float(p["n"]))
        rig.set_mode("track", target=np.asarray(c.target) if c.target is not None else None)
    elif c.action == "hit":
        rig.set_mode("hit", dp_hit=np.asarray(c.velocity) if c.velocity is not None else None)
    elif c.action == "stop":
        rig.set_mode("stopped")
    elif c.action == "home":
        rig.set_mode("home")
    return True, ""


def state_of(rig: PkmRig) -> PkmState:
    p, v = rig.ee()
    ball = rig.ball_camera()
    t = max(rig.t - rig.braked_s, 1e-9)  # the loops' rates while they ran (braked: loops off)
    misses = sum(1 for r in rig.records if r.outcome != "hit")
    mode = "limit" if rig.guarded else "braked" if rig.braked else rig.mode
    return PkmState(t=rig.t, mode=mode, q=[float(x) for x in rig.plant.q],
                    dq=[float(x) for x in rig.plant.dq], ee=[float(x) for x in p], ee_velocity=[float(x) for x in v],
                    ball=[float(x) for x in ball] if ball is not None else None,
                    error=[float(x) for x in rig.error], condition=rig.condition(), served=rig.served, hits=rig.hits,
                    misses=misses, guard=rig.guard, joint_hz=rig.ticks / t, visual_hz=rig.visual_ticks / t)


class PkmService(RigService[PkmCommand, PkmState]):
    """The pkm rig on the bus (the skeleton: ``mechalab/protocol/rig_service.py``)."""

    def __init__(self, node: ServiceNode, rig: PkmRig | None = None) -> None:
        super().__init__(node, "pkm", PkmCommand, PkmState, TICK_HZ, round(1.0 / (TICK_HZ * JOINT_DT)), RERUN_EVERY,
                         "pkm")
        self.rig = rig or PkmRig(brake_when_idle=True)
        self.reported = 0
        node.add_stats_hook(lambda: {"cmd.executed": self.executed, "pkm.frames": self.rig.frames,
                                     "pkm.guard": self.rig.guard, "pkm.hits": self.rig.hits})
        if self.rec is not None:
            self._log_static()

    def execute(self, c: PkmCommand) -> tuple[bool, str]:
        return command(self.rig, c)

    def mode(self) -> str:
        return self.rig.mode

    def step(self, n: int) -> None:
        self.rig.step(n)

    def snapshot(self) -> PkmState:
        return state_of(self.rig)

    def resting(self) -> bool:
        return self.rig.braked

    def after_step(self) -> None:
        self._report_hits()

    def _report_hits(self) -> None:
        for r in self.rig.records[self.reported:]:
            if r.outcome == "hit":
                err = float(np.linalg.norm(r.paddle_velocity - r.desired_paddle_velocity))
                self.node.event("info", f"ball {r.served}: hit, paddle velocity {np.round(r.paddle_velocity, 2)} m/s "
                                        f"(wanted {np.round(r.desired_paddle_velocity, 2)}, error {err:.2f} m/s), "
                                        f"{r.offset * 1e3:.0f} mm off centre", served=r.served, velocity_error=err)
            else:
                self.node.event("warning", f"ball {r.served}: {r.outcome}", served=r.served)
        self.reported = len(self.rig.records)

    def _log_static(self) -> None:
        rr = archetypes(self.rec)

        rec = self.rec
        x0, x1 = TABLE_X
        y0, y1 = TABLE_Y
        rec.log("pkm/world/table", rr.LineStrips3D([[[x0, y0, TABLE_Z], [x1, y0, TABLE_Z], [x1, y1, TABLE_Z],
                                                     [x0, y1, TABLE_Z], [x0, y0, TABLE_Z]]], colors=[[40, 120, 60]]),
                static=True)
        base = [[R_BASE * c, R_BASE * s, 0.0] for c, s in zip(COS_PHI, SIN_PHI, strict=True)]
        rec.log("pkm/world/base", rr.LineStrips3D([[*base, base[0]]], colors=[[150, 150, 150]]), static=True)
        rec.log("pkm/world/ws", rr.TextLog("workspace: cylinder r 0.25 m, z −0.90…−0.55 m, κ ≥ 0.25"), static=True)
        for axis in "xyz":
            rec.log(f"pkm/error/{axis}", rr.SeriesLines(names=[f"e_{axis}"]), static=True)

    def log(self, st: PkmState) -> None:
        rr = archetypes(self.rec)

        from mechalab.protocol.rerun_log import TIMELINE

        rec, rig = self.rec, self.rig
        rec.set_time(TIMELINE, duration=st.t)
        p = np.asarray(st.ee)
        legs = []
        for k in range(3):
            shoulder = np.array([R_BASE * COS_PHI[k], R_BASE * SIN_PHI[k], 0.0])
            q = st.q[k]
            elbow = shoulder + ARM * np.array([math.cos(q) * COS_PHI[k], math.cos(q) * SIN_PHI[k], -math.sin(q)])
            joint = p + R_PLAT * np.array([COS_PHI[k], SIN_PHI[k], 0.0])
            legs.append([shoulder, elbow, joint])
        rec.log("pkm/world/legs", rr.LineStrips3D(legs, colors=[[90, 160, 230]]))
        rec.log("pkm/world/paddle", rr.Points3D([p - [0.0, 0.0, PADDLE_OFFSET]], radii=[PADDLE_RADIUS],
                                                colors=[[220, 60, 60]]))
        if rig.ball.mode != "off":
            rec.log("pkm/world/ball", rr.Points3D([rig.ball.p], radii=[BALL_RADIUS], colors=[[250, 250, 240]]))
        for axis, e in zip("xyz", st.error, strict=True):
            rec.log(f"pkm/error/{axis}", rr.Scalars(1e3 * e))
        rec.log("pkm/speed", rr.Scalars(float(np.linalg.norm(st.ee_velocity))))
        rec.log("pkm/condition", rr.Scalars(st.condition))
        if self.ticks % CAMERA_LOG_EVERY == 0 and rig.ball.mode != "off":  # ~6 kB a frame, not 77 kB
            ok, jpg = cv2.imencode(".jpg", rig.camera.image, [cv2.IMWRITE_JPEG_QUALITY, 80])
            if ok:
                rec.log("pkm/camera/image", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
            d = rig.frame_detection
            if d is not None:
                rec.log("pkm/camera/ball", rr.Points2D([[d.u, d.v]], radii=[d.diameter / 2], colors=[[255, 80, 80]],
                                                       labels=[f"{d.depth * 100:.1f} cm"]))
            else:
                rec.log("pkm/camera/ball", rr.Clear(recursive=False))


def _make(node: ServiceNode) -> PkmService:
    svc = PkmService(node)
    svc.rig.step(1)  # compile (or load from numba's cache) the joint loop before the first tick
    svc.rig.aim_launcher()  # and the launcher's flight model, solved once, before the first serve
    return svc


def main(argv: list[str] | None = None) -> int:
    return run_rig_service("pkm", _make, f"pkm up: 2 kHz joint loop and 120 Hz camera in "
                                         f"{round(1 / (TICK_HZ * JOINT_DT))}-period ticks at {TICK_HZ:.0f} Hz", log)
