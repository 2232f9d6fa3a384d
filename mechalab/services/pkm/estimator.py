"""Ball state estimation from the delayed camera measurements.

Each detection is stamped with its *capture* time and turned into the world frame with the camera
position at that time (joint encoders → forward kinematics), then fed to a Kalman filter on
(p, v). Its mean is propagated with the ball's own flight model (gravity, drag, table bounce) when
the ball is in flight, constant velocity when it is carried; its covariance with the
constant-velocity model and a white-acceleration process noise for what the model misses. The
vision delay (two camera periods: the frame is exposed, transferred and processed while the
next ones are taken, seed 002 eq. 74) is compensated by predicting the estimate forward to the
control instant. A measurement far outside its gate (a paddle hit the model did not see) resets
the velocity.

``LinearPredictor`` is the seed's own compensation (its eq. 74): the velocity from the last two
measurements, the position extrapolated linearly across the delay,
``p̂(k + n + r) = p̂(k − r) + v̂(k − r)·T·(n + r)``.  ``make_estimator`` picks either, so the two can
be compared on the same rig (``lab pkm track|hit --estimator linear|kalman``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mechalab.services.pkm.ball import flight_path

PRED_DT = 0.002  # [s] integration step of the prediction


def predict(p: np.ndarray, v: np.ndarray, dt: float, ballistic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Mean state ``dt`` ahead (≥ 0): flight with drag and table bounces, or constant velocity."""
    p, v = np.asarray(p, float), np.asarray(v, float)
    if not ballistic or dt <= 0.0:
        return p + v * max(dt, 0.0), v.copy()
    n = max(1, int(np.ceil(dt / PRED_DT)))
    out = np.empty((n + 1, 6))
    flight_path(p, v, dt / n, n, out)
    return out[n, :3].copy(), out[n, 3:].copy()


def _white_noise_q(order: int, dt: float, q: float) -> np.ndarray:
    """Discrete process noise of a white (order+1)-th derivative of spectral density q, per axis
    (order 2: white acceleration on (p, v); order 3: white jerk on (p, v, a))."""
    if order == 2:
        b = np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    else:
        b = np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6], [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                      [dt ** 3 / 6, dt ** 2 / 2, dt]])
    return np.kron(q * b, np.eye(3))


@dataclass
class BallFilter:
    """Kalman filter on the ball in the world frame.

    In flight (``ballistic``): state (p, v), mean propagated with the flight model, white
    acceleration ``sigma`` for what it misses. Carried: state (p, v, a) with white jerk ``sigma``
    — an operator's hand accelerates the ball (a 1 m/s circle of 15 cm is 6.7 m/s² centripetal),
    and a constant-velocity model would lag it by centimetres across the 17 ms delay."""

    ballistic: bool = True
    sigma: float = 1.0  # [m/s²] (flight) or [m/s³] (carried) white noise the model misses
    gate: float = 40.0  # χ² (3 dof) above which the velocity is reset
    x: np.ndarray = field(default_factory=lambda: np.zeros(9))
    P: np.ndarray = field(default_factory=lambda: np.eye(9))
    t: float = -1.0
    n: int = 0
    resets: int = 0

    @property
    def order(self) -> int:
        return 2 if self.ballistic else 3

    def _start(self, t: float, p_wb: np.ndarray, R_world: np.ndarray, sigma_v: float) -> None:
        m = 3 * self.order
        self.x = np.zeros(m)
        self.x[:3] = p_wb
        self.P = np.diag(np.r_[np.diag(R_world), [sigma_v ** 2] * 3, [100.0] * (m - 6)])
        self.t, self.n = t, 1

    def _transition(self, dt: float) -> np.ndarray:
        F = np.eye(3 * self.order)
        F[:3, 3:6] = dt * np.eye(3)
        if self.order == 3:
            F[:3, 6:] = 0.5 * dt * dt * np.eye(3)
            F[3:6, 6:] = dt * np.eye(3)
        return F

    def _propagate(self, dt: float) -> None:
        F = self._transition(dt)
        if self.ballistic:
            self.x[:3], self.x[3:6] = predict(self.x[:3], self.x[3:6], dt, True)
        else:
            self.x = F @ self.x
        self.P = F @ self.P @ F.T + _white_noise_q(self.order, dt, self.sigma ** 2)

    def update(self, t: float, p_wb: np.ndarray, R_world: np.ndarray) -> None:
        """Fuse the measurement ``p_wb`` captured at ``t``; ``R_world`` its covariance (world axes)."""
        if self.n == 0:
            self._start(t, p_wb, R_world, 2.0)
            return
        self._propagate(t - self.t)
        self.t = t
        S = self.P[:3, :3] + R_world
        y = p_wb - self.x[:3]
        d2 = float(y @ np.linalg.solve(S, y))
        if d2 > self.gate:  # an unmodelled impact: start the velocity again from this point
            self.resets += 1
            self._start(t, p_wb, R_world, 3.0)
            return
        K = self.P[:, :3] @ np.linalg.inv(S)
        self.x = self.x + K @ y
        self.P = self.P - K @ self.P[:3, :]  # (I − K H) P with H = [I 0]
        self.n += 1

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Estimated (p, v) at ``t`` (after the last measurement: predicted across the delay)."""
        dt = t - self.t
        if self.ballistic:
            return predict(self.x[:3], self.x[3:6], dt, True)
        a = self.x[6:]
        return self.x[:3] + self.x[3:6] * dt + 0.5 * a * dt * dt, self.x[3:6] + a * dt

    @property
    def ready(self) -> bool:
        return self.n >= 3


@dataclass
class LinearPredictor:
    """The seed's eq. (74): v̂ = (p(k) − p(k−1))/T from the last two measurements, prediction
    along a straight line — no model of the flight, no smoothing of the noise.  The same
    interface as ``BallFilter``."""

    ballistic: bool = True
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: float = -1.0
    n: int = 0
    resets: int = 0

    def update(self, t: float, p_wb: np.ndarray, R_world: np.ndarray) -> None:
        p_wb = np.asarray(p_wb, float)
        if self.n > 0 and t > self.t:
            self.v = (p_wb - self.p) / (t - self.t)
        self.p, self.t = p_wb.copy(), t
        self.n += 1

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.p + self.v * (t - self.t), self.v.copy()

    @property
    def ready(self) -> bool:
        return self.n >= 2


ESTIMATORS = ("kalman", "linear")


def make_estimator(kind: str, ballistic: bool, sigma: float = 1.0) -> BallFilter | LinearPredictor:
    """The ball estimator ``kind`` (kalman | linear) for a ball in flight or carried."""
    if kind == "kalman":
        return BallFilter(ballistic=ballistic, sigma=sigma)
    if kind == "linear":
        return LinearPredictor(ballistic=ballistic)
    raise ValueError(f"estimator {kind!r}: one of {', '.join(ESTIMATORS)}")
