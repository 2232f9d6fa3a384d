"""The Robotenis rig's real-time loops, free of I/O: the 2 kHz joint loop (computed torque + PD on
the plant), the 120 Hz camera with its two-frame delay, the ball filter, the visual controller,
the jerk-limited planner and the safety guard, in simulated time.

Modes: ``idle`` (hold), ``home`` (back to the home pose), ``track`` (static case: keep the ball at
``target`` in the camera frame), ``hit`` (dynamic case: meet every served ball at the apex after
its bounce with the relative velocity ``dp_hit``), ``stopped`` (hold; only ``home``/``track``/
``hit`` leave it). The guard overrides all of them: a planned target, or the point where the
robot could stop from it, outside the bounded workspace or below the condition-index bound
makes the planner brake instead (``guard`` counts the visual periods it did).

The same object runs in the tests, in ``bench/pkm_loops.py`` and in the service.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from mechalab.services.pkm.ball import BALL_RADIUS, PADDLE_OFFSET, TABLE_Z, Ball, Impact, flight_path
from mechalab.services.pkm.calibration import Geometry
from mechalab.services.pkm.camera import FOCAL, R_CW, Camera, Detection, detect, to_camera, to_world
from mechalab.services.pkm.dynamics import BROKEN, SATURATED, PkmParams, PkmPlant
from mechalab.services.pkm.estimator import BallFilter, LinearPredictor, make_estimator
from mechalab.services.pkm.joint import L_DDQD, L_DQ, L_DQD, L_Q, L_QD, L_QPREV, L_ROWS, L_TAU, JointLaw, joint_step
from mechalab.services.pkm.kinematics import HOME, condition_index, fk, jacobian, safe
from mechalab.services.pkm.planner import Planner, Segment
from mechalab.services.pkm.visual import HitPlan, VisualController

JOINT_DT = 0.0005  # [s] joint loop period
CAMERA_HZ = 120.0
VISUAL_T = 1.0 / CAMERA_HZ  # [s] visual loop period (8.33 ms)
DELAY_FRAMES = 2  # vision delay, camera periods
ENCODER_RES = 2.0 * math.pi / (4096 * 4 * 50)  # [rad] 4096-line encoder ×4, 50:1 gear
DEFAULT_TARGET = np.array([0.0, 0.0, 0.35])  # [m] ball 35 cm along the optical axis
DEFAULT_HIT = R_CW @ np.array([0.0, 0.0, 1.0])  # [m/s] relative velocity at impact, camera frame: the
# ball closing vertically on the paddle face at 1 m/s
CONTACT = R_CW @ np.array([0.0, 0.0, -(PADDLE_OFFSET + BALL_RADIUS)])  # ball on the paddle face, camera frame
LAUNCHER = np.array([-1.55, 0.0, TABLE_Z + 0.45])  # [m] ball launcher at the far end
APEX = np.array([0.0, 0.0, -0.90])  # [m] where it aims the post-bounce apex
HOME_SPEED = 0.5  # [m/s]
READY = np.array([-0.17, 0.0, -0.65])  # [m] where ``hit`` waits for a ball: high and up the table, to see it early
SIGMA_PX = 0.15  # [px] centre noise of the detector; its depth noise follows from the diameter's
SIGMA_CARRIED = 30.0  # [m/s³] white jerk of the carried-ball filter


@dataclass
class HitRecord:
    """One served ball in ``hit`` mode: ``outcome`` 'hit', 'miss' (a planned contact that did not
    happen) or 'unreachable' (no point of its flight the paddle could reach safely)."""

    served: int
    outcome: str
    t: float
    desired_paddle_velocity: np.ndarray  # world
    paddle_velocity: np.ndarray  # achieved at impact (world)
    desired_relative: np.ndarray  # ṗ*_hit, camera frame
    relative: np.ndarray  # achieved R(v_b − v_p) at impact
    offset: float  # [m] from the paddle centre


@dataclass
class PendingFrame:
    ready: float  # when its detection reaches the visual controller
    capture: float
    p_wc: np.ndarray  # camera position at capture, from the encoders
    det: Detection | None


@dataclass
class Serve:
    apex: np.ndarray  # intended apex after the bounce (world)
    v0: np.ndarray


def post_bounce_arc(p: np.ndarray, v: np.ndarray, horizon: float, bounced: bool = False,
                    h: float = 0.002) -> tuple[np.ndarray, int, int]:
    """Predicted flight (rows p, v every ``h``) over ``horizon``, and the indices of the first
    bounce (−1 if none, 0 if ``bounced`` already) and of the apex after it (−1 if none)."""
    n = round(horizon / h)
    out = np.empty((n + 1, 6))
    flight_path(np.asarray(p, float), np.asarray(v, float), h, n, out)
    vz = out[:, 5]
    if bounced:
        ib = 0
    else:
        up = np.nonzero((vz[:-1] < 0.0) & (vz[1:] > 0.0))[0]
        ib = int(up[0]) + 1 if len(up) else -1
    ia = -1
    if ib >= 0:
        down = np.nonzero((vz[ib:-1] > 0.0) & (vz[ib + 1:] <= 0.0))[0]
        ia = ib + int(down[0]) + 1 if len(down) else -1
    return out, ib, ia


def apex_of(out: np.ndarray, ia: int) -> np.ndarray:
    """The apex between samples ia−1 and ia, where v_z crosses zero (linear in the step)."""
    v0, v1 = out[ia - 1, 5], out[ia, 5]
    f = v0 / (v0 - v1) if v0 != v1 else 0.0
    return out[ia - 1, :3] + f * (out[ia, :3] - out[ia - 1, :3])


def serve_velocity(apex_xy: tuple[float, float], apex_z: float, launcher: np.ndarray = LAUNCHER) -> np.ndarray:
    """Launch velocity whose flight (drag, one bounce) has its post-bounce apex at the given point."""
    d = np.array([apex_xy[0] - launcher[0], apex_xy[1] - launcher[1]])
    u = d / np.linalg.norm(d)

    def resid(x: np.ndarray) -> np.ndarray:
        out, _ib, ia = post_bounce_arc(launcher, np.array([x[0] * u[0], x[0] * u[1], x[1]]), 3.0, h=0.001)
        a = apex_of(out, ia) if ia > 0 else out[-1, :3]
        return np.array([float(np.hypot(a[0] - launcher[0], a[1] - launcher[1]) - np.linalg.norm(d)), a[2] - apex_z])

    # a flat serve (horizontal 2–6 m/s, vertical −1…2.5 m/s), not the lob that also solves it: the
    # best point of a coarse grid, then least squares from it
    lo, hi = np.array([2.0, -1.0]), np.array([6.0, 2.5])
    grid = [np.array([a, b]) for a in np.linspace(lo[0], hi[0], 17) for b in np.linspace(lo[1], hi[1], 15)]
    x0 = min(grid, key=lambda x: float(np.sum(resid(x) ** 2)))
    sol = least_squares(resid, x0, bounds=(lo, hi), xtol=1e-12)
    return np.array([sol.x[0] * u[0], sol.x[0] * u[1], sol.x[1]])


class Launcher:
    """The ball launcher at the far end, aimed once (least squares on the flight model) at a nominal
    post-bounce apex; a ball for an apex displaced by Δ from it gets v_0 + (∂apex/∂v_0)⁻¹ Δ, the
    sensitivity taken by central differences at the aim — a serve costs microseconds, not the
    ~0.1 s of a new solve inside a 50 Hz tick."""

    def __init__(self, apex: np.ndarray = APEX, p0: np.ndarray = LAUNCHER) -> None:
        self.p0, self.apex = p0, np.asarray(apex, float)
        self.v0 = serve_velocity((self.apex[0], self.apex[1]), self.apex[2], p0)
        S = np.empty((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = 0.01
            S[:, k] = (self.apex_of(self.v0 + d) - self.apex_of(self.v0 - d)) / 0.02
        self.S_inv = np.linalg.inv(S)

    def apex_of(self, v0: np.ndarray) -> np.ndarray:
        out, _ib, ia = post_bounce_arc(self.p0, v0, 3.0, h=0.001)
        return apex_of(out, ia) if ia > 0 else out[-1, :3]

    def velocity(self, d_apex: np.ndarray) -> np.ndarray:
        return self.v0 + self.S_inv @ np.asarray(d_apex, float)


BRAKE_AFTER = 1.0  # [s] idle this long (and settled) before the service's rig brakes
BRAKE_BELOW = 0.01  # [rad/s] settled: every joint slower than this


@dataclass
class PkmRig:
    plant_params: PkmParams = field(default_factory=lambda: PkmParams().scaled(1.05))  # the real robot
    model_params: PkmParams = field(default_factory=PkmParams)  # what the controller believes
    seed: int = 0
    camera_noise: float = 3.0
    estimator: str = "kalman"  # kalman | linear (the seed's eq. 74)
    geometry: Geometry | None = None  # the robot as built (calibration errors); None: as drawn
    brake_when_idle: bool = False  # the service's rig: idle, no ball, settled -> brakes on, loops off

    def __post_init__(self) -> None:
        self.plant = PkmPlant(self.plant_params, geometry=None if self.geometry is None else self.geometry.g)
        self.model = self.model_params.pack()
        self.joint_law = JointLaw(self.model)  # frozen: computed torque + PD with the model's parameters
        self._joint_gains = self.joint_law.kernel_gains()
        self.ball = Ball()
        self.camera = Camera(self.seed, self.camera_noise)
        self.rng = np.random.default_rng(self.seed)
        self.filter: BallFilter | LinearPredictor = make_estimator(self.estimator, True)
        self.ctrl = VisualController(T=VISUAL_T, dq_max=self.model_params.dq_max)
        self.planner = Planner()
        p, _v = self.plant.ee()
        self.planner.reset(p, 0.0)
        self.mode = "idle"
        self.target = DEFAULT_TARGET.copy()
        self.dp_hit = DEFAULT_HIT.copy()
        self.hit_plan: HitPlan | None = None
        self.t = 0.0
        self.ticks = 0  # joint periods
        self.braked_s = 0.0  # [s] of rig time braked, loops off (the rates count the time they ran)
        self.frames = 0  # camera frames
        self.visual_ticks = 0
        self.next_frame = 0.0
        self.pending: deque[PendingFrame] = deque()
        # the joint loop's state, one array its compiled step writes in place (rows: joint.L_*)
        self.loop = np.zeros((L_ROWS, 3))
        self.q_meas, self.q_prev, self.dq_meas = self.loop[L_Q], self.loop[L_QPREV], self.loop[L_DQ]
        self.qd, self.dqd, self.ddqd, self.tau = self.loop[L_QD], self.loop[L_DQD], self.loop[L_DDQD], self.loop[L_TAU]
        self.q_meas[:] = self._encoders()
        self.q_prev[:] = self.q_meas
        self.saturated = 0  # joint periods with a torque at its limit
        self.guard = 0  # visual periods the guard braked
        self.guarded = False
        self.served = 0
        self.hits = 0
        self.records: list[HitRecord] = []
        self.attempted = 0  # serves whose hit attempt is over (one attempt per ball)
        self.serve_queue = 0  # balls still to serve
        self.serve_interval = 2.2  # [s]
        self.next_serve = 0.0
        self.serve_spread = 0.08  # [m] random spread of the apex
        self.last_detection: Detection | None = None  # the newest detection the controller has (2 frames old)
        self.frame_detection: Detection | None = None  # the detection in the frame just captured
        self.launcher: Launcher | None = None
        self.last_seen = -1.0  # capture time of the last detection that reached the controller
        self.error = np.zeros(3)  # e = p* − p̂_cb at the last visual tick
        self.true_error = np.zeros(3)  # the same with the true ball (for the figures)
        self.lam = 0.0
        self.limited = 0  # visual periods λ was lowered by the joint velocity limit
        self.qd[:] = self.q_meas
        self._drive = np.array([self.plant.params.tau_max, ENCODER_RES])
        self.braked = False
        self.idle_since = 0.0

    @property
    def seg(self) -> Segment:
        """The planner's running segment (what the joint loop follows)."""
        assert self.planner.seg is not None
        return self.planner.seg

    # --- commands --------------------------------------------------------------------------------
    def set_mode(self, mode: str, target: np.ndarray | None = None, dp_hit: np.ndarray | None = None) -> None:
        assert mode in ("idle", "home", "track", "hit", "stopped")
        self.mode = mode
        self.idle_since = self.t
        if target is not None:
            self.target = np.asarray(target, float).copy()
        if dp_hit is not None:
            self.dp_hit = np.asarray(dp_hit, float).copy()
        self.hit_plan = None

    def set_estimator(self, kind: str) -> None:
        """Switch the ball estimator (kalman | linear); it starts again from the next frame."""
        ballistic = self.filter.ballistic
        self.estimator = kind
        self.filter = make_estimator(kind, ballistic, 1.0 if ballistic else SIGMA_CARRIED)

    def serve(self, count: int = 1, interval: float = 2.2, spread: float = 0.08) -> None:
        """Launch ``count`` balls, one every ``interval`` s, apexes spread ±``spread`` m."""
        self.serve_queue, self.serve_interval, self.serve_spread = count, interval, spread
        self.next_serve = self.t

    def carry(self, speed: float, radius: float = 0.15, axis: str = "circle", depth: float = 0.35) -> None:
        """Move the ball on a path in front of the camera (no flight: a ball on a stick)."""
        centre = to_world(np.array([0.0, 0.0, depth]), HOME)
        self.ball.t = self.t
        self.ball.carry(centre, radius, speed, axis)
        self.filter = make_estimator(self.estimator, False, SIGMA_CARRIED)
        self.serve_queue = 0

    def aim_launcher(self) -> None:
        """Aim the launcher now (a least-squares solve over simulated flights, ~0.1-0.4 s), not at
        the first serve: a service does it before going live — at the first serve it held the
        50 Hz tick 391 ms (measured by the tick loop's worst lag)."""
        if self.launcher is None:
            self.launcher = Launcher()

    def _launch(self) -> None:
        if self.mode == "hit" and self.attempted < self.served:  # the previous ball never got a plan
            self._close_attempt("unreachable", np.zeros(3))
        self.aim_launcher()
        sp = self.serve_spread
        d = np.array([self.rng.uniform(-sp, sp), self.rng.uniform(-sp, sp), self.rng.uniform(-sp / 2, sp / 2)])
        v0 = self.launcher.velocity(d) * (1.0 + self.rng.normal(0.0, 0.005, 3))  # scatter the robot must see
        self.ball.t = self.t
        self.ball.serve(LAUNCHER, v0)
        self.filter = make_estimator(self.estimator, True)
        self.served += 1
        self.hit_plan = None

    # --- loops ----------------------------------------------------------------------------------
    def _encoders(self) -> np.ndarray:
        return np.round(self.plant.q / ENCODER_RES) * ENCODER_RES

    def _may_brake(self) -> bool:
        """Nothing asked: idle, no ball in play or queued, no ball in the frames still in the pipeline."""
        return (self.brake_when_idle and self.mode == "idle" and self.ball.mode == "off" and self.serve_queue == 0
                and all(f.det is None for f in self.pending) and self.hit_plan is None)

    def _brake(self) -> None:
        """Brakes on: the joints stop where they are (the servo's quantization chatter, ~1e-3
        rad/s, with them); the joint loop, camera and visual loop rest until something is asked."""
        self.braked = True
        self.pending.clear()  # frames of an empty scene
        self.plant.x[3:] = 0.0
        self.tau[:] = 0.0
        self.dq_meas[:] = 0.0

    def _release(self) -> None:
        self.braked = False
        self.q_meas[:] = self._encoders()
        self.q_prev[:] = self.q_meas
        self.qd[:] = self.q_meas
        self.dqd[:] = 0.0
        self.ddqd[:] = 0.0
        p, _v = self.plant.ee()
        self.planner.reset(p, self.t)
        self.next_frame = self.t
        self.idle_since = self.t

    def step(self, n: int) -> None:
        """``n`` joint periods; the camera and the visual loop fire on their own 120 Hz clock."""
        if self.braked:
            if self._may_brake():
                self.t += n * JOINT_DT
                self.braked_s += n * JOINT_DT
                return
            self._release()
        elif (self._may_brake() and self.t - self.idle_since >= BRAKE_AFTER
              and float(np.abs(self.plant.dq).max()) < BRAKE_BELOW):
            self._brake()
            self.t += n * JOINT_DT
            self.braked_s += n * JOINT_DT
            return
        for _ in range(n):
            if self.t >= self.next_frame - 1e-9:
                self._frame()
                self.next_frame += VISUAL_T
            self._joint()

    def _joint(self) -> None:
        dt, pl, seg = JOINT_DT, self.plant, self.seg
        ee = np.empty((2, 3))
        flags = joint_step(self.t, dt, self.loop, pl.x, pl.P, pl.f_ext, pl.geometry_array, self._drive,
                           (seg.t0, seg.T, seg.p0, seg.v0, seg.amax), self.model, self._joint_gains, ee)
        pp, pv = ee[0], ee[1]
        pl.t += dt
        pl.broken |= bool(flags & BROKEN)
        self.saturated += bool(flags & SATURATED)
        self.t += dt
        self.ticks += 1
        imp = self.ball.step(dt, pp, pv)
        if imp is not None:
            self._impact(imp)
        if self.serve_queue > 0 and self.t >= self.next_serve:
            self.serve_queue -= 1
            self.next_serve = self.t + self.serve_interval
            self._launch()

    def _impact(self, imp: Impact) -> None:
        if self.mode != "hit" or self.attempted >= self.served:
            return  # a ball that hit a robot not trying to (or after its attempt): not a hit
        self.hits += 1
        want_p = imp.ball_velocity - R_CW.T @ self.dp_hit
        self.records.append(HitRecord(self.served, "hit", imp.t, want_p, imp.paddle_velocity, self.dp_hit.copy(),
                                      R_CW @ (imp.ball_velocity - imp.paddle_velocity), imp.offset))
        self.hit_plan = None
        self.attempted = self.served

    def _close_attempt(self, outcome: str, paddle_v: np.ndarray) -> None:
        self.records.append(HitRecord(self.served, outcome, self.t, np.full(3, np.nan), paddle_v.copy(),
                                      self.dp_hit.copy(), np.full(3, np.nan), float("nan")))
        self.hit_plan = None
        self.attempted = self.served

    def _frame(self) -> None:
        """Capture (true ball, true camera), queue the detection for two periods, run the visual loop."""
        self.frames += 1
        p_true, _ = self.plant.ee()
        p_cb = to_camera(self.ball.p, p_true) if self.ball.mode != "off" else None
        img = self.camera.render(p_cb)
        p_meas = np.empty(3)
        fk(self.q_meas, p_meas)
        self.frame_detection = detect(img)
        self.pending.append(PendingFrame(self.t + DELAY_FRAMES * VISUAL_T - 1e-9, self.t, p_meas, self.frame_detection))
        while self.pending and self.pending[0].ready <= self.t:
            f = self.pending.popleft()
            self.last_detection = f.det
            if f.det is not None:
                self.last_seen = f.capture
                self.filter.update(f.capture, to_world(f.det.p_cb, f.p_wc), self._meas_cov(f.det))
        self._visual()

    @staticmethod
    def _meas_cov(det: Detection) -> np.ndarray:
        """Detector covariance in world axes: lateral σ = z σ_px/f, depth σ = z² σ_d/(f·2r)."""
        z = det.depth
        lat = z * SIGMA_PX / FOCAL
        dep = z * z * (2.0 * SIGMA_PX) / (FOCAL * 2.0 * BALL_RADIUS)
        S = np.diag([lat * lat + 1e-8, lat * lat + 1e-8, dep * dep + 1e-8])
        return R_CW.T @ S @ R_CW

    def _visual(self) -> None:
        self.visual_ticks += 1
        t, T = self.t, VISUAL_T
        p_c = np.empty(3)
        fk(self.q_meas, p_c)
        J = np.empty((3, 3))
        jacobian(p_c, self.q_meas, J)
        p_plan, v_plan, _a, _j = self.seg.eval(t)
        v_star = np.zeros(3)
        fresh = self.filter.ready and t - self.last_seen < 0.1 + DELAY_FRAMES * T
        if self.mode == "home":
            v_star = self._home_velocity(p_plan)
        elif self.mode == "track" and fresh:
            p_b, v_b = self.filter.at(t)
            v_star = self._law(t, p_c, p_b, v_b, self.target, np.zeros(3), J)
        elif self.mode == "hit":
            if fresh and self.filter.ballistic and self.attempted < self.served:
                self._plan_hit(t)
            plan = self.hit_plan
            if plan is not None:
                p_b, v_b = self.filter.at(t)
                p_star, dp_star = plan.reference(t)
                v_star = self._law(t, p_c, p_b, v_b, p_star, dp_star, J)
                face = p_c[2] - PADDLE_OFFSET
                if t > plan.t_hit + 0.2 or (t > plan.t_hit and self.ball.p[2] < face - 0.05 and self.ball.v[2] < 0):
                    self._close_attempt("miss", v_plan)  # the ball is past the paddle
            else:
                v_star = self._home_velocity(p_plan, READY)
        self.guarded = self._unsafe(self.planner.plan(t, p_plan + 0.5 * (v_plan + v_star) * T, T))
        if self.guarded:  # brake: aim for v* = 0, within the planner's limits (replaces the segment)
            self.guard += 1
            self.planner.plan(t, p_plan + 0.5 * v_plan * T, T)

    def _law(self, t: float, p_c: np.ndarray, p_b: np.ndarray, v_b: np.ndarray, p_star: np.ndarray,
             dp_star: np.ndarray, J: np.ndarray) -> np.ndarray:
        _, cmd = self.ctrl.step(None, (p_c, p_b, v_b, J), (p_star, dp_star), self.ctrl.T)
        self.lam, self.error = cmd.lam, cmd.error
        self.limited += int(cmd.limited)
        if self.ball.mode != "off":
            self.true_error = p_star - to_camera(self.ball.p, p_c)
        return cmd.v

    @staticmethod
    def _home_velocity(p: np.ndarray, goal: np.ndarray = HOME) -> np.ndarray:
        """Toward ``goal``, first-order with 0.15 s, at most HOME_SPEED."""
        d = goal - p
        dist = float(np.linalg.norm(d))
        return d * min(1.0 / 0.15, HOME_SPEED / dist) if dist > 1e-9 else np.zeros(3)

    def _unsafe(self, seg: Segment) -> bool:
        """The segment's end, or the point where the robot could stop from it, leaves the safe set."""
        brake = 0.5 * self.planner.limits.mas  # mean deceleration of back-to-back braking segments
        p_f, v_f = seg.p_final, seg.v_final
        p_stop = p_f + v_f * float(np.linalg.norm(v_f)) / (2.0 * brake)
        return not (safe(p_f) and safe(p_stop))

    def _plan_hit(self, t: float) -> None:
        """Contact at the post-bounce apex — or the arc point nearest it that the paddle can reach
        inside the safe set — from the predicted flight; no plan if there is none."""
        plan = self.hit_plan
        if plan is not None and plan.t_hit - t < 0.04:
            return  # too close to replan: keep the reference the robot is already following
        h = 0.002
        p_b, v_b = self.filter.at(t)
        bounced = self.ball.bounces > 0 and v_b[2] > 0.0
        out, ib, ia = post_bounce_arc(p_b, v_b, 0.9, bounced, h)
        if ia < 0:
            return
        if plan is not None:  # keep the contact time once chosen; refresh the flight it meets
            again = HitPlan(plan.t_hit, plan.contact, plan.dp_hit, t, h, out)
            if self._feasible(again):
                self.hit_plan = again
                return
        lead = int(np.ceil(0.06 / h))  # at least 60 ms ahead
        idx = np.arange(max(ib, lead), len(out))
        idx = idx[np.abs(out[idx, 5]) < 1.0]  # the slow part of the arc, around the apex
        for i in idx[np.argsort(np.abs(idx - ia), kind="stable")][::5]:  # outward from the apex, every 10 ms
            plan = HitPlan(t + int(i) * h, CONTACT.copy(), self.dp_hit.copy(), t, h, out)
            if self._feasible(plan):
                self.hit_plan = plan
                return
        self.hit_plan = None

    def _feasible(self, plan: HitPlan) -> bool:
        """Contact pose, wait pose and the point the robot brakes to after contact all safe."""
        c_h, v_h = plan.camera_contact()
        stop = c_h + v_h * float(np.linalg.norm(v_h)) / self.planner.limits.mas  # braking at MAS/2
        return safe(c_h) and safe(stop) and safe(plan.wait_point())

    # --- figures ---------------------------------------------------------------------------------
    def ee(self) -> tuple[np.ndarray, np.ndarray]:
        return self.plant.ee()

    def condition(self) -> float:
        p, _ = self.plant.ee()
        return condition_index(p, self.plant.q.copy())

    def ball_camera(self) -> np.ndarray | None:
        """Estimated ball in the camera frame now (None before the filter has it)."""
        if not self.filter.ready:
            return None
        p_b, _ = self.filter.at(self.t)
        p_c, _ = self.plant.ee()
        return to_camera(p_b, p_c)
