"""The VFO family of tracking controllers (seed 000, REFERENCE §A), vectorized over robots.

**VFO tracking** (Michałek & Kozłowski):  e = q_d − q,  h = [k_p e_x + ẋ_d, k_p e_y + ẏ_d],
θ_a = atan2c(h_y, h_x),  e_a = θ_a − θ,  u_v = h_x cos θ + h_y sin θ,  u_ω = k_θ e_a + θ̇_a,
with θ̇_a = (h_x ḣ_y − h_y ḣ_x)/|h|² computed from the model: ḣ = k_p ė + q̈_d, ė = q̇_d − q̇ and
q̇ = [cos θ, sin θ] u_v (kinematic) or [cos θ, sin θ] v (measured, with dynamics).

**VFO + APF**: e is replaced by E = e − Σ_j ∇_{q_i} V_a(l_ij) − Σ_k ∇_{q_i} V_a(l_ik) (robots j,
obstacles k; ``apf.py``), and Ė, Ë come from the pair gradients' time derivatives.  The seed's rules:

* the reference is **frozen** while the robot is inside an APF area (its own reference time stops)
  and off its reference by more than 5 cm — a robot that tracks well inside the faint outer part
  of an area has nothing to wait for, and freezing it would only desynchronise the formation;
  our addition: a freeze lasts at most ``freeze_max`` (a reference blocked behind an obstacle
  would otherwise deadlock; it may freeze again only after leaving every APF area), and after it
  the reference time catches up with the formation at up to ``1 + catch_max`` times real time;
* **θ_a is perturbed at e_a = ±π/2** (inside an APF area): within 8° of ±π/2, θ_a is turned
  towards the heading by up to 15° (fading to 0 at the band's edges), and u_v = |h| cos e_a and
  u_ω = k_θ e_a + θ̇_a are taken with the perturbed e_a, so u_v does not vanish (an earlier version
  perturbed u_ω only: u_v stayed 0 in the band and the turn was slowed — found by the
  ``special_ea_half_pi`` scenario);
* **the reference is perturbed at a saddle point**: inside an APF area, when the repulsion points
  straight back along e (cos ∠(e, −ΣV) < −0.9) and is at least half as strong as the attraction
  (|ΣV| > |e|/2: the robot cannot progress), e is rotated by up to σ (``sigma``; σ·cos of the
  angle between the repulsion and −e, so it fades as the obstacle moves aside) towards where a
  moving reference goes — when its speed across e is at least a fifth of the pull k_p|e| (a robot
  tracking it) — otherwise, as for a set-point, away from the side where the obstacle lies off the
  line to the goal (exactly on it: to the right); the perturbation holds while the repulsion still
  opposes the way to the goal (cos < 0), at least 1.5 s — two robots head-on then pass each other
  instead of oscillating, on the side the geometry offers, and exactly head-on both on their right.
  The shared rule matters in a crowd: robots gathering from far away (a slow formation reference,
  |e| large) all keep right, and a roundabout forms round the centre; choosing each robot's side
  from its slot's slow drift instead left 16 robots swapping through the centre gridlocked (one
  never arrived in 60 s; measured on ``kinematic_16``).

**VFO with dynamics**: u̇_v = ḣ_x cos θ + ḣ_y sin θ + ω(−h_x sin θ + h_y cos θ),
u̇_ω = k_θ ė_a + θ̈_a, v = u̇ + k_ω(u − η), τ = B̄⁻¹(M̄ v + C̄ η + D̄ η) (wheel-space model of
``dynamics.py``, B̄ = Tᵀ): the body velocities η = [v, ω] converge exponentially to the VFO controls.

Commands are limited to the vehicle limits by one common scale factor on (u_v, u_ω), which keeps
the path's curvature (the original console's "Joint Motion Limited", the default), or — with the
``joint`` limit at 0 — by saturating each channel alone; the unscaled controls are kept
(``ControlOutput.u_raw``) for the seed's "velocities – scaled" panel.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.apf import derivs
from mechalab.services.robot_agent.params import MTV3, RobotParams
from mechalab.services.robot_agent.references import Reference

__all__ = ["ControlInput", "ControlOutput", "Scene", "Task", "VFOLaw", "VFOState", "VFOTuning", "wrap"]


def wrap(a: np.ndarray) -> np.ndarray:
    """Angle into (−π, π]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


@dataclass
class Task:
    """A reference and the formation offsets (N, 2) (set-point: the targets), from lab time ``t0``."""

    reference: Reference
    offsets: np.ndarray
    t0: float = 0.0


@dataclass
class Scene:
    """What each ego robot knows of the others: positions and velocities of K other robots as each
    ego sees them (N, K, 2) with a mask (N, K) of who is known to whom, and the static obstacles
    (M, 3: x, y, radius).  In ``lab sim`` every ego sees the same camera frame; live, each agent's
    row is built from what its own pose subscription received."""

    others: np.ndarray = field(default_factory=lambda: np.zeros((1, 0, 2)))
    others_vel: np.ndarray = field(default_factory=lambda: np.zeros((1, 0, 2)))
    mask: np.ndarray = field(default_factory=lambda: np.zeros((1, 0), dtype=bool))
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def take(self, idx: np.ndarray) -> Scene:
        return Scene(self.others[idx], self.others_vel[idx], self.mask[idx], self.obstacles)


@dataclass
class ControlInput:
    t: float  # [s] lab time
    pose: np.ndarray  # (N, 3) estimated x, y, θ
    vel: np.ndarray  # (N, 2) measured v [m/s], ω [rad/s]


@dataclass
class ControlOutput:
    mode: str  # "velocity" (wheel speed set-points [rad/s]) or "torque" (wheel torques [N·m])
    wheels: np.ndarray  # (N, 2) left, right
    u: np.ndarray  # (N, 2) u_v, u_ω
    ref: np.ndarray  # (N, 3) x_d, y_d, θ_d
    e_pos: np.ndarray  # (N,) |q_d − q|
    e_heading: np.ndarray  # (N,) θ_d − θ wrapped
    inside: np.ndarray  # (N,) in some APF area
    frozen: np.ndarray  # (N,) reference frozen
    saddle: np.ndarray  # (N,) saddle perturbation active
    u_raw: np.ndarray | None = None  # (N, 2) the controls before the limits (None: same as u)
    kick: np.ndarray | None = None  # (N,) the e_a = ±π/2 perturbation acted
    e_a: np.ndarray | None = None  # (N,) auxiliary orientation error θ_a − θ [rad]


@dataclass
class VFOState:
    """Per-robot controller state (arrays of N); ``take``/``put`` move subsets in and out."""

    s: np.ndarray  # [s] reference time (NaN: not started)
    frozen_for: np.ndarray  # [s] how long the reference has been frozen
    can_freeze: np.ndarray  # bool
    theta_a: np.ndarray  # [rad] continuous auxiliary orientation (NaN: none yet)
    inside: np.ndarray  # bool, in an APF area at the last step
    saddle_until: np.ndarray  # [s] lab time until which the saddle perturbation holds
    side: np.ndarray  # +1 the saddle perturbation turns e left (counter-clockwise), -1 right

    @classmethod
    def new(cls, n: int) -> VFOState:
        return cls(np.full(n, np.nan), np.zeros(n), np.ones(n, bool), np.full(n, np.nan), np.zeros(n, bool),
                   np.full(n, -np.inf), np.full(n, -1.0))

    def take(self, idx: np.ndarray) -> VFOState:
        return VFOState(*(getattr(self, f.name)[idx].copy() for f in fields(self)))

    def put(self, idx: np.ndarray, sub: VFOState) -> None:
        for f in fields(self):
            getattr(self, f.name)[idx] = getattr(sub, f.name)

    def reset(self, idx: np.ndarray) -> None:
        self.s[idx] = np.nan
        self.frozen_for[idx] = 0.0
        self.can_freeze[idx] = True
        self.theta_a[idx] = np.nan
        self.inside[idx] = False
        self.saddle_until[idx] = -np.inf
        self.side[idx] = -1.0


def advance_reference_time(st: VFOState, s_nominal: float, dt: float, freezing: bool,
                           tuning: VFOTuning | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Reference times and rates ds/dt (N,): frozen inside APF areas, catching up afterwards."""
    tu = tuning or VFOTuning()
    rate = np.empty(st.s.shape[0])
    _advance_reference_time(st.s, st.frozen_for, st.can_freeze, st.inside, float(s_nominal), float(dt),
                            bool(freezing), tu.freeze_max, tu.catch_rate, tu.catch_max, rate)
    return st.s.copy(), rate


@njit(cache=True)
def _advance_reference_time(s: np.ndarray, frozen_for: np.ndarray, can_freeze: np.ndarray, inside: np.ndarray,
                            s_nominal: float, dt: float, freezing: bool, freeze_max: float, catch_rate: float,
                            catch_max: float, rate_out: np.ndarray) -> None:
    for i in range(s.size):
        if np.isnan(s[i]):
            s[i] = s_nominal
        frozen = inside[i] and can_freeze[i] and freezing
        frozen_for[i] = frozen_for[i] + dt if frozen else 0.0
        if inside[i]:
            can_freeze[i] = can_freeze[i] and not frozen_for[i] > freeze_max
        else:
            can_freeze[i] = True
        frozen = frozen and can_freeze[i]
        lag = max(s_nominal - s[i], 0.0)
        rate = 0.0 if frozen else 1.0 + min(catch_rate * lag, catch_max)
        s[i] = min(s[i] + rate * dt, s_nominal)
        rate_out[i] = min(rate, 1.0) if s[i] >= s_nominal else rate


Gains = dict[str, np.ndarray]  # name -> (N,) per robot


def col(a: np.ndarray) -> np.ndarray:
    """(N,) -> (N, 1)."""
    return a[:, None]


@dataclass(frozen=True)
class VFOTuning:
    """The fixed rules of the VFO family (the module docstring), one frozen object per law: not
    gains an operator sets, but what a test or a study may vary (a law built with its own)."""

    h_eps: float = 1e-4  # [m/s] below this |h| the direction θ_a is held
    ea_band: float = float(np.deg2rad(8.0))  # [rad] e_a within this of ±π/2 is perturbed (inside APF areas)
    ea_kick: float = float(np.deg2rad(15.0))  # [rad]
    saddle_cos: float = -0.9  # repulsion this close to straight back along e: a saddle point
    saddle_ratio: float = 0.5  # ... and at least this strong relative to |e|
    saddle_release_cos: float = 0.0  # the perturbation holds while the repulsion still opposes the goal direction
    saddle_hold: float = 1.5  # [s] and at least this long
    freeze_error: float = 0.05  # [m] the reference freezes inside an APF area only while the robot is this far off
    saddle_side_tie: float = 0.02  # |sin ∠(e, ΣV)| below this: the obstacle is on the line to the goal
    saddle_toward_ratio: float = 0.2  # the reference's sideways speed picks the side only above this × k_p|e|
    freeze_max: float = 2.5  # [s] longest freeze of a reference (then it runs until the robot leaves every area)
    catch_rate: float = 0.3  # [1/s] reference-time lag -> extra reference speed
    catch_max: float = 0.5  # [-] extra reference speed at most, fraction of nominal



# --- the compiled kernel's packed inputs and outputs ---------------------------------------------------
# Named slots of a few arrays, built in one place (``kernel_params``, ``kernel_gains``): numba folds
# these module constants into the kernel, which reads a slot by its name, not by position.
# A law's constants (``kernel_params``: the robot model, T, T⁻¹, M̄, the tuning):
P_BODY_R, P_HALF_TRACK, P_V_MAX, P_MCD, P_VISCOUS = 0, 1, 2, 3, 4
P_T, P_T_INV, P_M = 5, 9, 13  # 2x2 matrices, row-major
(P_H_EPS, P_EA_BAND, P_EA_KICK, P_SADDLE_COS, P_SADDLE_RATIO, P_SADDLE_RELEASE_COS, P_SADDLE_HOLD,
 P_FREEZE_ERROR, P_SADDLE_SIDE_TIE, P_SADDLE_TOWARD_RATIO) = range(17, 27)
N_PARAMS = 27
# Per robot gains and limits (``kernel_gains``, (N, N_GAINS)):
G_KP, G_KA, G_K1, G_SIGMA, G_R, G_RR, G_RO, G_RRO, G_V_MAX, G_W_MAX, G_JOINT = range(11)
N_GAINS = 11
GAIN_COLUMNS = ("kp", "ka", "k1", "sigma", "r", "R", "ro", "Ro")  # G_KP..G_RRO, from the gains
LIMIT_COLUMNS = ("v_max", "w_max", "joint")  # G_V_MAX..G_JOINT, from the limits (joint: 1 if absent)
# The reference as the robot follows it ((N, N_REF, 2)): q_d and its derivatives, the planned velocity
R_Q, R_DQ, R_DDQ, R_D3Q, R_DQ_NOMINAL = range(5)
N_REF = 5
# Outputs ((N, N_OUT) floats, (N, N_FLAGS) booleans)
(O_WHEEL_L, O_WHEEL_R, O_UV, O_UW, O_UV_RAW, O_UW_RAW, O_THETA_D, O_THETA_A, O_THETA_A_DOT,
 O_THETA_A_DDOT, O_EA) = range(11)
N_OUT = 11
F_INSIDE, F_SADDLE, F_ACTING, F_KICK = range(4)
N_FLAGS = 4


def kernel_params(model: RobotParams, tuning: VFOTuning) -> np.ndarray:
    """A law's constants as ``vfo_kernel`` reads them (read-only: one frozen object per law)."""
    T = model.T()
    T_inv = np.linalg.inv(T)
    M = T.T @ np.diag([model.mass, model.inertia]) @ T + model.wheel_inertia * np.eye(2)
    tu = tuning
    out = np.concatenate([[model.body_radius, model.half_track, model.v_max, model.body_mass * model.com_offset,
                           model.viscous], T.ravel(), T_inv.ravel(), M.ravel(),
                          [tu.h_eps, tu.ea_band, tu.ea_kick, tu.saddle_cos, tu.saddle_ratio, tu.saddle_release_cos,
                           tu.saddle_hold, tu.freeze_error, tu.saddle_side_tie, tu.saddle_toward_ratio]])
    assert out.shape == (N_PARAMS,)
    out.flags.writeable = False
    return out


def kernel_gains(gains: Gains, limits: Gains, n: int) -> np.ndarray:
    """The per-robot gains and limits of N robots as ``vfo_kernel`` reads them."""
    g = np.empty((n, N_GAINS))
    for k, name in enumerate(GAIN_COLUMNS):
        g[:, G_KP + k] = gains[name]
    for k, name in enumerate(LIMIT_COLUMNS):
        g[:, G_V_MAX + k] = limits.get(name, 1.0)
    return g


@njit(cache=True)
def _pack_reference(p_d: np.ndarray, dp_d: np.ndarray, ddp_d: np.ndarray, d3p_d: np.ndarray, offsets: np.ndarray,
                    rate: np.ndarray, ref: np.ndarray) -> None:
    """The reference as the robots follow it, (N, N_REF, 2): q_d = p_d + offset and its derivatives
    at the reference-time rate ds/dt (ḋq = ṗ·r, q̈ = p̈·r², q⃛ = p⃛·r³), the planned velocity ṗ."""
    for i in range(ref.shape[0]):
        r1 = rate[i]
        r2 = r1 * r1
        r3 = r2 * r1
        for c in range(2):
            ref[i, R_Q, c] = p_d[i, c] + offsets[i, c]
            ref[i, R_DQ, c] = dp_d[i, c] * r1
            ref[i, R_DDQ, c] = ddp_d[i, c] * r2
            ref[i, R_D3Q, c] = d3p_d[i, c] * r3
            ref[i, R_DQ_NOMINAL, c] = dp_d[i, c]


@njit(cache=True)
def _followed(ref: np.ndarray, out: np.ndarray, pose: np.ndarray, followed: np.ndarray, errors: np.ndarray) -> None:
    """(x_d, y_d, θ_d) of each robot (θ_d from the kernel's ``out``) and its errors |q_d − q|,
    wrap(θ_d − θ)."""
    for i in range(ref.shape[0]):
        th = out[i, O_THETA_D]
        followed[i, 0], followed[i, 1], followed[i, 2] = ref[i, R_Q, 0], ref[i, R_Q, 1], th
        errors[i, 0] = np.hypot(ref[i, R_Q, 0] - pose[i, 0], ref[i, R_Q, 1] - pose[i, 1])
        errors[i, 1] = _wrap(th - pose[i, 2])


@njit(cache=True)
def _wrap(a: float) -> float:
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


@njit(cache=True)
def vfo_kernel(t: float, pose: np.ndarray, vel: np.ndarray, ref: np.ndarray, others: np.ndarray,
               others_vel: np.ndarray, mask: np.ndarray, obstacles: np.ndarray, gains: np.ndarray,
               params: np.ndarray, apf: bool, dynamic: bool, theta_a: np.ndarray, saddle_until: np.ndarray,
               side: np.ndarray, out: np.ndarray, flags: np.ndarray) -> None:
    """The VFO family for N robots (the module docstring's equations), one robot at a time.

    ``ref`` (N, N_REF, 2): the reference and its derivatives as the robot follows it (frozen: zero
    rates) and, ``R_DQ_NOMINAL``, its velocity as planned (which way it is going); ``gains`` (N,
    N_GAINS) from :func:`kernel_gains` (``G_JOINT`` > 0.5: one common scale on (u_v, u_ω), Joint
    Motion Limited, else each saturated alone); ``params`` from :func:`kernel_params`.  Updates
    ``theta_a``, ``saddle_until`` and ``side`` (state) and writes ``out`` (N, N_OUT): the wheel
    commands, the controls after and before the limits, θ_d, θ_a, θ̇_a, θ̈_a (0 without dynamics),
    e_a (before the perturbation); ``flags`` (N, N_FLAGS): in an APF area, saddle perturbation,
    freezing the reference, e_a = ±π/2 perturbation acted.
    """
    h_eps, ea_band, ea_kick = params[P_H_EPS], params[P_EA_BAND], params[P_EA_KICK]
    saddle_cos, saddle_ratio, release_cos = params[P_SADDLE_COS], params[P_SADDLE_RATIO], params[P_SADDLE_RELEASE_COS]
    saddle_hold, freeze_error = params[P_SADDLE_HOLD], params[P_FREEZE_ERROR]
    side_tie, toward_ratio = params[P_SADDLE_SIDE_TIE], params[P_SADDLE_TOWARD_RATIO]
    n = pose.shape[0]
    kk = others.shape[1]
    mm = obstacles.shape[0]
    body_r, b, vmax_model = params[P_BODY_R], params[P_HALF_TRACK], params[P_V_MAX]
    mcd, visc = params[P_MCD], params[P_VISCOUS]
    T00, T01, T10, T11 = params[P_T], params[P_T + 1], params[P_T + 2], params[P_T + 3]
    Ti00, Ti01, Ti10, Ti11 = params[P_T_INV], params[P_T_INV + 1], params[P_T_INV + 2], params[P_T_INV + 3]
    M00, M01, M10, M11 = params[P_M], params[P_M + 1], params[P_M + 2], params[P_M + 3]
    # per-pair scratch: d (2), li, phi, phi1, phi2, rel. velocity (2), ldot, robot(1)/obstacle(0)
    sc = np.empty((kk + mm, 10))
    for i in range(n):
        px, py, th = pose[i, 0], pose[i, 1], pose[i, 2]
        vm, wm = vel[i, 0], vel[i, 1]
        c, s = np.cos(th), np.sin(th)
        ex, ey = ref[i, R_Q, 0] - px, ref[i, R_Q, 1] - py
        # pass 1: pair geometry, G
        npairs = 0
        gx = gy = 0.0
        inside = False
        if apf:
            for j in range(kk + mm):
                if j < kk:
                    if not mask[i, j]:
                        continue
                    dx, dy = px - others[i, j, 0], py - others[i, j, 1]
                    r_, R_ = gains[i, G_R], gains[i, G_RR]
                else:
                    o = j - kk
                    dx, dy = px - obstacles[o, 0], py - obstacles[o, 1]
                    base = obstacles[o, 2] + body_r
                    r_, R_ = base + gains[i, G_RO], base + gains[i, G_RRO]
                l = np.sqrt(dx * dx + dy * dy)
                if not (r_ < l < R_):
                    continue
                v1, v2, v3 = derivs(l, r_, R_)
                li = 1.0 / l
                phi = v1 * li
                sc[npairs, 0], sc[npairs, 1], sc[npairs, 2] = dx, dy, li
                sc[npairs, 3] = phi
                sc[npairs, 4] = v2 * li - v1 * li * li
                sc[npairs, 5] = v3 * li - 2 * v2 * li * li + 2 * v1 * li * li * li
                if j < kk:
                    sc[npairs, 6], sc[npairs, 7], sc[npairs, 9] = others_vel[i, j, 0], others_vel[i, j, 1], 1.0
                else:
                    sc[npairs, 6], sc[npairs, 7], sc[npairs, 9] = 0.0, 0.0, 0.0
                gx += phi * dx
                gy += phi * dy
                npairs += 1
                inside = True
        # saddle point: repulsion straight back along e -> rotate e (and derivatives) by -sigma
        ne = np.sqrt(ex * ex + ey * ey)
        ng = np.sqrt(gx * gx + gy * gy)
        cos_eg = (-(ex * gx + ey * gy)) / (ne * ng) if ne > 0.05 and ng > 1e-9 else 1.0
        active = t < saddle_until[i]
        # trigger when the repulsion points straight back along e and is as strong as the attraction
        # (the robot cannot progress); hold (hysteresis) while it still opposes the way to the goal,
        # at least saddle_hold seconds
        blocked = cos_eg < saddle_cos and ng > saddle_ratio * ne
        if apf and inside and (blocked or (active and cos_eg < release_cos)):
            saddle_until[i] = t + saddle_hold
        saddle = inside and t < saddle_until[i]
        if saddle and not active:
            # side, latched while the perturbation holds: towards where a moving reference goes;
            # for a set-point away from where the obstacle lies off the line to the goal; else right
            off = (ex * gy - ey * gx) / (ne * ng) if ne > 0.05 and ng > 1e-9 else 0.0
            toward = (-ey * ref[i, R_DQ_NOMINAL, 0] + ex * ref[i, R_DQ_NOMINAL, 1]) / ne if ne > 0.05 else 0.0
            if abs(toward) > toward_ratio * gains[i, G_KP] * ne:  # the reference's motion matters beside the pull
                side[i] = 1.0 if toward > 0 else -1.0
            elif abs(off) > side_tie:
                side[i] = -1.0 if off > 0 else 1.0
            else:
                side[i] = -1.0
        # freezing the reference: inside an APF area while off the reference
        flags[i, F_ACTING] = inside and ne > freeze_error
        # the rotation fades out as the repulsion turns from straight back to sideways (continuous,
        # so the field the robot follows does not jump when the perturbation releases)
        ang = side[i] * gains[i, G_SIGMA] * min(max(-cos_eg, 0.0), 1.0) if saddle else 0.0
        ca, sa = np.cos(ang), np.sin(ang)
        Ex = ca * ex - sa * ey - gx
        Ey = sa * ex + ca * ey - gy
        hx, hy = gains[i, G_KP] * Ex + ref[i, R_DQ, 0], gains[i, G_KP] * Ey + ref[i, R_DQ, 1]
        uv = hx * c + hy * s
        vq = vm if dynamic else uv
        qdx, qdy = c * vq, s * vq
        # pass 2: Ġ along the model's motion
        gdx = gdy = 0.0
        for k in range(npairs):
            dx, dy, li, phi, phi1 = sc[k, 0], sc[k, 1], sc[k, 2], sc[k, 3], sc[k, 4]
            rvx, rvy = qdx - sc[k, 6], qdy - sc[k, 7]
            sc[k, 6], sc[k, 7] = rvx, rvy
            ldot = (dx * rvx + dy * rvy) * li
            sc[k, 8] = ldot
            gdx += phi * rvx + phi1 * ldot * dx
            gdy += phi * rvy + phi1 * ldot * dy
        edx, edy = ref[i, R_DQ, 0] - qdx, ref[i, R_DQ, 1] - qdy
        hdx = gains[i, G_KP] * (ca * edx - sa * edy - gdx) + ref[i, R_DDQ, 0]
        hdy = gains[i, G_KP] * (sa * edx + ca * edy - gdy) + ref[i, R_DDQ, 1]
        # θ_a, continuous, held where h vanishes
        nh2 = hx * hx + hy * hy
        raw = np.arctan2(hy, hx)
        prev = raw if np.isnan(theta_a[i]) else theta_a[i]
        ok = nh2 > h_eps * h_eps
        ta = prev + _wrap(raw - prev) if ok else prev
        theta_a[i] = ta
        cross_d = hx * hdy - hy * hdx
        ta_dot = cross_d / nh2 if ok else 0.0
        ea = _wrap(ta - th)
        out[i, O_THETA_A], out[i, O_THETA_A_DOT], out[i, O_THETA_A_DDOT], out[i, O_EA] = ta, ta_dot, 0.0, ea
        kick = apf and inside and abs(abs(ea) - np.pi / 2) < ea_band
        if kick:  # θ_a turned towards the heading, fading at the band's edges: u_v = |h| cos e_a no longer 0
            ea -= np.sign(ea) * ea_kick * (1.0 - abs(abs(ea) - np.pi / 2) / ea_band)
            uv = np.sqrt(nh2) * np.cos(ea)
        flags[i, F_KICK] = kick
        uw = gains[i, G_KA] * ea + ta_dot
        out[i, O_UV_RAW], out[i, O_UW_RAW] = uv, uw
        vmax, wmax = gains[i, G_V_MAX], gains[i, G_W_MAX]
        if gains[i, G_JOINT] > 0.5:  # one factor on both: the path's curvature u_ω/u_v is kept
            scale = max(1.0, abs(uv) / vmax, abs(uw) / wmax, (abs(uv) + b * abs(uw)) / vmax_model)
            u0, u1 = uv / scale, uw / scale
            sv = sw = 1.0 / scale
        else:  # each channel saturated alone (the derivative of a saturated channel is zero)
            u0, u1 = min(max(uv, -vmax), vmax), min(max(uw, -wmax), wmax)
            sv = 1.0 if abs(uv) < vmax else 0.0
            sw = 1.0 if abs(uw) < wmax else 0.0
        out[i, O_UV], out[i, O_UW] = u0, u1
        if not dynamic:
            out[i, O_WHEEL_L] = Ti00 * u0 + Ti01 * u1
            out[i, O_WHEEL_R] = Ti10 * u0 + Ti11 * u1
        else:
            duv = hdx * c + hdy * s + wm * (-hx * s + hy * c)
            av = duv * sv + gains[i, G_K1] * (u0 - vm)
            qddx = c * av - s * vm * wm
            qddy = s * av + c * vm * wm
            # pass 3: G̈ (the other robots' accelerations taken as zero)
            gddx = gddy = 0.0
            for k in range(npairs):
                dx, dy, li, phi, phi1, phi2 = sc[k, 0], sc[k, 1], sc[k, 2], sc[k, 3], sc[k, 4], sc[k, 5]
                rvx, rvy, ldot = sc[k, 6], sc[k, 7], sc[k, 8]
                lddot = (rvx * rvx + rvy * rvy + dx * qddx + dy * qddy - ldot * ldot) * li
                cf = phi2 * ldot * ldot + phi1 * lddot
                gddx += phi * qddx + 2 * phi1 * ldot * rvx + cf * dx
                gddy += phi * qddy + 2 * phi1 * ldot * rvy + cf * dy
            eddx, eddy = ref[i, R_DDQ, 0] - qddx, ref[i, R_DDQ, 1] - qddy
            hddx = gains[i, G_KP] * (ca * eddx - sa * eddy - gddx) + ref[i, R_D3Q, 0]
            hddy = gains[i, G_KP] * (sa * eddx + ca * eddy - gddy) + ref[i, R_D3Q, 1]
            ta_ddot = (hx * hddy - hy * hddx) / nh2 - 2 * cross_d * (hx * hdx + hy * hdy) / (nh2 * nh2) if ok else 0.0
            out[i, O_THETA_A_DDOT] = ta_ddot
            duw = gains[i, G_KA] * (ta_dot - wm) + ta_ddot
            aw = duw * sw + gains[i, G_K1] * (u1 - wm)
            # τ = M̄ T⁻¹ [a_v, a_w] + Tᵀ [−m_c d ω², m_c d v ω] + D T⁻¹ η
            wdl = Ti00 * av + Ti01 * aw
            wdr = Ti10 * av + Ti11 * aw
            wl = Ti00 * vm + Ti01 * wm
            wr = Ti10 * vm + Ti11 * wm
            cf_, cn_ = -mcd * wm * wm, mcd * vm * wm
            out[i, O_WHEEL_L] = M00 * wdl + M01 * wdr + T00 * cf_ + T10 * cn_ + visc * wl
            out[i, O_WHEEL_R] = M10 * wdl + M11 * wdr + T01 * cf_ + T11 * cn_ + visc * wr
        flags[i, F_INSIDE] = inside
        flags[i, F_SADDLE] = saddle
        spd = ref[i, R_DQ, 0] ** 2 + ref[i, R_DQ, 1] ** 2
        out[i, O_THETA_D] = np.arctan2(ref[i, R_DQ, 1], ref[i, R_DQ, 0]) if spd > 1e-8 else ta


class VFOLaw:
    """vfo (apf=False, dynamic=False), vfo_apf (apf=True), vfo_dyn (dynamic=True, APF optional)."""

    def __init__(self, apf: bool = False, dynamic: bool = False, model: RobotParams = MTV3,
                 freeze: bool = True, tuning: VFOTuning | None = None) -> None:
        self.apf = apf
        self.tuning = tuning or VFOTuning()
        self.dynamic = dynamic
        self.model = model
        self.freeze = freeze
        self.name = "vfo_dyn" if dynamic else ("vfo_apf" if apf else "vfo")
        self.T = model.T()
        self.T_inv = np.linalg.inv(self.T)
        self.M = self.T.T @ np.diag([model.mass, model.inertia]) @ self.T + model.wheel_inertia * np.eye(2)
        self.params = kernel_params(model, self.tuning)  # the kernel's constants, one frozen array

    def torques_rest(self, eta: np.ndarray) -> np.ndarray:
        """C̄(ω) T⁻¹ η + D T⁻¹ η: the part of the linearizing torque that does not depend on v."""
        m = self.model
        cf, cn = -m.body_mass * m.com_offset * eta[1] ** 2, m.body_mass * m.com_offset * eta[0] * eta[1]
        return self.T.T @ np.array([cf, cn]) + m.viscous * (self.T_inv @ eta)

    def step(self, inp: ControlInput, task: Task, scene: Scene, dt: float, gains: Gains, limits: Gains,
             st: VFOState) -> ControlOutput:
        """Controls of N robots; updates ``st`` (their state) in place."""
        n = inp.pose.shape[0]
        s_ref, rate = advance_reference_time(st, inp.t - task.t0, dt, self.freeze and self.apf, self.tuning)
        p_d, dp_d, ddp_d, d3p_d = task.reference.evaluate(s_ref)
        ref = np.empty((n, N_REF, 2))
        f = np.ascontiguousarray
        _pack_reference(f(p_d, float), f(dp_d, float), f(ddp_d, float), f(d3p_d, float),
                        f(np.broadcast_to(task.offsets, (n, 2)), float), rate, ref)
        out = np.empty((n, N_OUT))
        flags = np.empty((n, N_FLAGS), dtype=np.bool_)
        vfo_kernel(inp.t, f(inp.pose, float), f(inp.vel, float), ref, f(scene.others, float),
                   f(scene.others_vel, float), f(scene.mask, np.bool_), f(scene.obstacles, float),
                   kernel_gains(gains, limits, n), self.params, self.apf, self.dynamic, st.theta_a,
                   st.saddle_until, st.side, out, flags)
        # views: out and flags are this step's own
        wheels, u, u_raw = out[:, O_WHEEL_L:O_WHEEL_R + 1], out[:, O_UV:O_UW + 1], out[:, O_UV_RAW:O_UW_RAW + 1]
        inside, saddle, acting, kick = flags[:, F_INSIDE], flags[:, F_SADDLE], flags[:, F_ACTING], flags[:, F_KICK]
        aux = out[:, O_THETA_A:O_EA + 1]
        self.aux = aux  # θ_a, θ̇_a, θ̈_a, e_a of the last step (tests, diagnostics)
        st.inside = acting.copy()  # what freezes the reference at the next step (its kernel takes it whole)
        followed = np.empty((n, 3))
        errors = np.empty((n, 2))
        _followed(ref, out, f(inp.pose, float), followed, errors)
        frozen = (self.apf and self.freeze) & inside & (rate == 0.0)
        return ControlOutput("torque" if self.dynamic else "velocity", wheels, u, followed, errors[:, 0],
                             errors[:, 1], inside, frozen, saddle, u_raw, kick, aux[:, 3])
