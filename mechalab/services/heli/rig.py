"""The rig's real-time loop, free of I/O: plant, encoders, rate estimation, reference model,
model-following controller and (optionally) online identification, at 1 kHz simulated time.

The same object runs in the tests, in ``bench/heli_loop.py`` and in the service (which steps it
20 periods per 50 Hz tick and publishes the state)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mechalab.services.heli.control import ModelFollowing, ModelFollowingGains
from mechalab.services.heli.ident import Identifier
from mechalab.services.heli.model import DT, ELEV_MAX, ELEV_MIN, PITCH_STOP, HeliPlant, voltages
from mechalab.services.heli.reference import Reference, ReferenceModel, command

RATE_FILTER = 120.0  # [rad/s] bandwidth of the encoder rate estimator
STOP_MARGIN = np.deg2rad(0.5)  # an encoder angle this close to a stop counts as touching it


def stop_contact(q: np.ndarray) -> np.ndarray:
    """Which axes (ε, θ, φ) rest on a mechanical stop, from the encoder angles: the rig knows
    where its stops are, as the real one does."""
    return np.array([q[0] <= ELEV_MIN + STOP_MARGIN or q[0] >= ELEV_MAX - STOP_MARGIN,
                     abs(q[1]) >= PITCH_STOP - STOP_MARGIN, False])


@dataclass
class RateEstimator:
    """Critically damped 2nd-order tracking filter on the encoder angles: rates without the
    one-count-per-period noise of a raw difference."""

    omega: float = RATE_FILTER
    q: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dq: np.ndarray = field(default_factory=lambda: np.zeros(3))
    started: bool = False

    def update(self, meas: np.ndarray, dt: float = DT) -> None:
        if not self.started:
            self.q, self.started = meas.copy(), True
            return
        w, h = self.omega, dt / 2
        q, dq, m = self.q.tolist(), self.dq.tolist(), meas.tolist()  # floats: 3-vectors cost NumPy more than math
        for _ in range(2):  # two half steps: stable well past w·dt = 0.1
            for i in range(3):
                dq[i] = dq[i] + h * (w * w * (m[i] - q[i]) - 2 * w * dq[i])
                q[i] = q[i] + h * dq[i]
        self.q, self.dq = np.array(q), np.array(dq)


class HeliRig:
    def __init__(self, plant: HeliPlant | None = None, p_guess: np.ndarray | None = None, adapt: str = "off",
                 dt: float = DT) -> None:
        self.plant = plant or HeliPlant()
        self.dt = dt
        self.model = ReferenceModel(dt=dt)
        p0 = self.plant.p.copy() if p_guess is None else np.asarray(p_guess, float)
        self.law = ModelFollowing(ModelFollowingGains.for_model(self.model.A, self.model.B))
        self.ctrl = self.law.init(p0)  # the law's state: its estimates and fallback counter
        self.rates = RateEstimator()
        self.adapt = "off"
        self.ident: Identifier | None = None
        self.set_adapt(adapt, p0)
        self.reference = Reference(kind="setpoint")
        self.t_ref = 0.0
        self.ref_start = (0.0, 0.0)
        self.running = True
        self._rest: tuple[float, float] | None = None  # the external torques it came to rest under
        self.volts = (0.0, 0.0)  # [V] front, back: what was applied last, after saturation
        enc = self.plant.encoders()
        self.model.reset(float(enc[0]), float(enc[2]))
        self.rates.update(enc)

    def set_adapt(self, method: str, p0: np.ndarray | None = None, omega_f: float | None = None) -> None:
        """off | de | integral | integral_dist (integral with disturbance terms); ``omega_f`` the
        DE method's filter bandwidth (None: the identifier's default)."""
        if method not in ("off", "de", "integral", "integral_dist"):
            raise ValueError(f"adapt {method!r}")
        self.adapt = method
        start = np.array(self.ctrl.p) if p0 is None else p0
        kw = {} if omega_f is None else {"omega_f": omega_f}
        self._ident_seen = -1  # the identifier's update count the controller has
        self.ident = None if method == "off" else Identifier(start, "de" if method == "de" else "integral",
                                                             extended=method == "integral_dist", dt=self.dt, **kw)

    def set_reference(self, ref: Reference, t: float | None = None) -> None:
        self.reference = ref
        self.t_ref = self.plant.t if t is None else t
        self.ref_start = (float(self.model.output[0]), float(self.model.output[1]))

    @property
    def u(self) -> tuple[float, float]:
        """(u1, u2) applied last."""
        vf, vb = self.volts
        return vf + vb, vf - vb

    def start(self) -> None:
        """Motors on: the reference model restarts from the encoders (a bumpless start)."""
        if not self.running:
            enc = self.plant.encoders()
            self.model.reset(float(enc[0]), float(enc[2]))
            self.running = True
            self._rest = None

    def _resting(self) -> bool:
        """Motors off and the plant on a fixed point of its step (on its stops, at rest, the same
        external torque): every further step leaves it bit for bit where it is."""
        return not self.running and self._rest == (self.plant.gust, self.plant.coulomb_travel)

    def step(self, n: int = 1) -> None:
        if self._resting():  # nothing moves: time passes, the idle rig costs nothing
            self.plant.t += n * self.dt
            self.volts = (0.0, 0.0)
            return
        for k in range(n):
            before = None if self.running else self.plant.state.copy()
            enc = self.plant.encoders()
            self.rates.update(enc, self.dt)
            s = np.concatenate([enc, self.rates.dq])
            um = command(self.reference, self.plant.t, self.t_ref, self.ref_start)
            if self.running:
                self.ctrl, (u1, u2) = self.law.step(self.ctrl, s, (self.model.x, um), self.dt)
            else:
                u1, u2 = 0.0, 0.0
            self.volts = voltages(u1, u2)
            if self.ident is not None and self.running:
                self.ident.feed(enc, self.rates.dq, *self.u, contact=stop_contact(enc))
                if self.ident.updates != self._ident_seen:  # the estimates moved (every 10th period)
                    self.ctrl = self.ctrl.estimates(self.ident.p, self.ident.disturbance)
                    self._ident_seen = self.ident.updates
            self.plant.step(*self.volts, self.dt)
            self.model.step(um)
            if before is not None and np.array_equal(before, self.plant.state) and not self.rates.dq.any():
                self._rest = (self.plant.gust, self.plant.coulomb_travel)
                self.plant.t += (n - 1 - k) * self.dt
                return

    @property
    def errors(self) -> np.ndarray:
        """[e1, e2]: model outputs minus the encoders' elevation and travel."""
        enc = self.plant.encoders()
        return np.array([self.model.x[0] - enc[0], self.model.x[4] - enc[2]])
