"""The eye-in-hand camera: renders the ball as the 120 Hz camera on the platform sees it, and
finds it again with OpenCV — centre and apparent diameter to sub-pixel precision, hence the 3-D
position in the camera frame from the known ball size (seed 002 §4: the ball's image size gives
its depth).

Camera frame: centre at the platform centre, optical axis down, tilted by TILT toward the incoming
ball (−x): z_c = (−sin β, 0, −cos β), x_c = (cos β, 0, −sin β), y_c = (0, −1, 0); the robot only
translates, so R_cw (rows x_c, y_c, z_c) is constant and p_cb = R_cw (p_wb − p_wc) (60–61).
TILT = 15°: the robot waits for the ball behind the contact point and meets it right under the
paddle; tilted further up the table (35° was tried) the camera loses the ball in the last 150 ms.
Pinhole 320×240, f = 200 px (77° × 62° field: from the ready pose it sees the ball bounce
0.4–0.7 m up the table, and at contact, 12 cm below and 15° off the axis, the ball fills 66 px).
The ball is drawn anti-aliased with an 8-bit sub-pixel shift on a dark background with sensor
noise; the detector thresholds, takes the
largest blob and measures it with grey-level moments (Σ of the normalised intensity is the disc
area, so the diameter is 2√(A/π) without the staircase of a binary mask).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mechalab.services.pkm.ball import BALL_RADIUS

WIDTH, HEIGHT = 320, 240
FOCAL = 200.0  # [px]
CX, CY = (WIDTH - 1) / 2.0, (HEIGHT - 1) / 2.0
TILT = math.radians(15.0)
R_CW = np.array([[math.cos(TILT), 0.0, -math.sin(TILT)],  # world → camera rotation (constant: the robot
                 [0.0, -1.0, 0.0],  # only translates)
                 [-math.sin(TILT), 0.0, -math.cos(TILT)]])
BACKGROUND, FOREGROUND = 40.0, 220.0  # grey levels
NOISE = 3.0  # grey-level σ
SHIFT = 8  # sub-pixel bits of cv2.circle
MIN_DEPTH = 0.05  # [m] nearer than this the ball fills the view


def to_camera(p_wb: np.ndarray, p_wc: np.ndarray) -> np.ndarray:
    return R_CW @ (np.asarray(p_wb, float) - np.asarray(p_wc, float))


def to_world(p_cb: np.ndarray, p_wc: np.ndarray) -> np.ndarray:
    return np.asarray(p_wc, float) + R_CW.T @ np.asarray(p_cb, float)


@dataclass(frozen=True)
class Detection:
    u: float  # [px] centre
    v: float
    diameter: float  # [px]
    p_cb: np.ndarray  # [m] ball in the camera frame

    @property
    def depth(self) -> float:
        return float(self.p_cb[2])


class Camera:
    def __init__(self, seed: int = 0, noise: float = NOISE) -> None:
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.image = np.zeros((HEIGHT, WIDTH), np.uint8)
        # sensor noise: a bank of frames drawn once, each frame one of them at a random shift
        # (a fresh 77 k-sample normal draw per frame would be most of the camera's cost)
        self._bank = self.rng.standard_normal((8, HEIGHT, WIDTH), dtype=np.float32) * noise

    def render(self, p_cb: np.ndarray | None) -> np.ndarray:
        """The frame with the ball at ``p_cb`` (camera frame), or without it."""
        img = np.full((HEIGHT, WIDTH), BACKGROUND, np.float32)
        if p_cb is not None and p_cb[2] > MIN_DEPTH:
            z = float(p_cb[2])
            u = FOCAL * p_cb[0] / z + CX
            v = FOCAL * p_cb[1] / z + CY
            r = image_radius(float(np.linalg.norm(p_cb)))
            s = 1 << SHIFT
            if -r < u < WIDTH + r and -r < v < HEIGHT + r:
                cv2.circle(img, (round(u * s), round(v * s)), round(r * s), FOREGROUND, -1, cv2.LINE_AA, SHIFT)
        if self.noise > 0:
            k, dy, dx = self.rng.integers(8), self.rng.integers(HEIGHT), self.rng.integers(WIDTH)
            img += np.roll(self._bank[k], (dy, dx), axis=(0, 1))
        np.clip(img, 0, 255, out=img)
        self.image = img.astype(np.uint8)
        return self.image


def image_radius(distance: float) -> float:
    """[px] radius of the ball's image at ``distance`` from the optical centre: the cone of
    half-angle asin(r/D) (exact on the axis; off axis the ellipse's area is within 1 % at 25°)."""
    return FOCAL * math.tan(math.asin(min(BALL_RADIUS / distance, 1.0)))


def _calibrate_diameter_bias() -> float:
    """[px] mean excess of the measured over the true image diameter (the anti-aliased edge of
    cv2.circle adds ~0.8 px), from noise-free frames at known depths — the lab's camera calibration."""
    cam = Camera(noise=0.0)
    excess = []
    for z in np.linspace(0.10, 0.70, 13):
        p = np.array([0.0, 0.0, z])
        d = detect(cam.render(p), bias=0.0)
        assert d is not None
        excess.append(d.diameter - 2.0 * image_radius(z))
    return float(np.mean(excess))


_BIAS: list[float] = []


def diameter_bias() -> float:
    if not _BIAS:
        _BIAS.append(_calibrate_diameter_bias())
    return _BIAS[0]


def detect(img: np.ndarray, bias: float | None = None) -> Detection | None:
    """The ball in ``img`` (None if absent or touching the border, where its size would lie)."""
    thr = 0.5 * (BACKGROUND + FOREGROUND)
    _, mask = cv2.threshold(img, thr, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    x, y, w, h = cv2.boundingRect(c)
    if w < 3 or h < 3 or x <= 0 or y <= 0 or x + w >= WIDTH or y + h >= HEIGHT:
        return None
    x0, y0 = max(x - 2, 0), max(y - 2, 0)
    x1, y1 = min(x + w + 2, WIDTH), min(y + h + 2, HEIGHT)
    roi = img[y0:y1, x0:x1].astype(np.float32)
    wgt = np.clip((roi - BACKGROUND) / (FOREGROUND - BACKGROUND), 0.0, 1.0)
    wgt[wgt < 0.08] = 0.0  # noise floor: 3σ/(FG − BG) ≈ 0.05
    m = cv2.moments(wgt)
    area = m["m00"]
    if area <= 0:
        return None
    u = x0 + m["m10"] / area
    v = y0 + m["m01"] / area
    d = 2.0 * math.sqrt(area / math.pi)
    d_true = d - (diameter_bias() if bias is None else bias)
    dist = BALL_RADIUS / math.sin(math.atan(d_true / (2.0 * FOCAL)))  # D = r / sin α, tan α = d/2f
    ray = np.array([(u - CX) / FOCAL, (v - CY) / FOCAL, 1.0])
    p = dist * ray / float(np.linalg.norm(ray))
    return Detection(u, v, d, p)
