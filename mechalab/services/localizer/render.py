"""What the overhead camera sees: LED spots on a dark floor, imaged through the true lens.

From the robots' ground truth the renderer places each LED of each marker (``markers.py``) on
the marker plane, projects it with the true camera (distortion included) and draws it as a
Gaussian spot (the LED's size and the optics' blur).  Effects, each with its parameter here:

* exposure: LED peak level and saturation at 255; the exposure time smears a moving LED along its
  path (motion blur: several sub-spots over the exposure);
* sensor noise: read noise (a bank of pre-drawn noise frames, shifted at random per frame) and
  shot noise on the LEDs; a dim floor with low-frequency texture and lens vignetting;
* LEDs that fail (``leds_failed`` bits of the ground truth, or ``failures``) and occluders (world
  disks above the robots: an arm, a cable) hide LEDs;
* each robot's LEDs sit a little off their nominal places on its board (0.4 mm σ, fixed per robot):
  the detector fits the nominal pattern, as a real one would.

Composing is OpenCV and vectorized numpy (no compiled kernels: the service stays lean).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import cv2
import numpy as np

from mechalab.services.localizer.camera import MARKER_HEIGHT, TRUE_CAMERA, CameraModel
from mechalab.services.localizer.markers import MAX_ID, leds_world

__all__ = ["Body", "RenderSettings", "Renderer"]


@dataclass(frozen=True)
class Body:
    """A robot as the renderer needs it: true pose at the capture time and velocity."""

    robot: int
    x: float
    y: float
    theta: float
    v: float = 0.0
    omega: float = 0.0
    failed: int = 0  # LEDs that do not light (markers.led_layout bits)


@dataclass(frozen=True)
class RenderSettings:
    exposure: float = 0.006  # [s]
    led_peak: float = 190.0  # [DN] peak of a small LED at the image centre
    led_sigma: float = 0.95  # [px] small LED spot (5 mm LED + optics)
    centre_sigma: float = 1.35  # [px] the large centre LED
    floor_level: float = 16.0  # [DN]
    floor_texture: float = 3.0  # [DN] amplitude of the floor's low-frequency texture
    read_noise: float = 2.0  # [DN] σ
    shot_gain: float = 0.35  # [DN per DN] shot noise variance per signal level
    vignetting: float = 0.35  # fraction of light lost at the image corners
    blur_px_per_sample: float = 0.7  # [px] motion-blur sub-spot spacing
    led_placement: float = 0.0004  # [m] σ of each LED's mounting error on a robot's board (fixed per robot)


@dataclass
class Renderer:
    camera: CameraModel = TRUE_CAMERA
    settings: RenderSettings = field(default_factory=RenderSettings)
    seed: int = 0
    failures: dict[int, int] = field(default_factory=dict)  # robot -> extra failed-LED bits

    def __post_init__(self) -> None:
        h, w = self.camera.height, self.camera.width
        rng = np.random.default_rng([self.seed, 0xC0FFEE])
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        cx, cy = self.camera.K[0, 2], self.camera.K[1, 2]
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (cx**2 + cy**2)
        self.gain = (1.0 - self.settings.vignetting * r2).astype(np.float32)  # vignetting
        tex = np.zeros((h, w), np.float32)
        for k in range(1, 4):  # smooth floor texture: a few low-frequency waves
            a = rng.uniform(0, 2 * np.pi, 2)
            tex += np.sin(xx * k * 0.011 + a[0]) * np.cos(yy * k * 0.013 + a[1]) / k
        bg = (self.settings.floor_level + self.settings.floor_texture * tex) * self.gain
        self.background = np.clip(bg, 0, 255).astype(np.float32)
        self.pad = 32
        self._background_r = np.floor(self.background + 0.5).astype(np.int16)  # rounded half up
        # three frames of read noise (integers within ±127), int16: OpenCV adds them to the floor as they are
        self.noise = [np.round(rng.normal(0.0, self.settings.read_noise, (h + self.pad, w + self.pad)))
                      .clip(-127, 127).astype(np.int16) for _ in range(3)]
        self.rng = rng
        self.frames = 0
        self._placements: dict[tuple[int, int], np.ndarray] = {}

    # --- geometry -------------------------------------------------------------------------------
    def spots(self, bodies: Iterable[Body], occluders: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel centres (N, 2), σ (N,) and amplitudes (N,) of every LED sub-spot."""
        s = self.settings
        world, sig, amp = [], [], []
        for b in bodies:
            if not 0 <= b.robot <= MAX_ID:
                continue
            failed = b.failed | self.failures.get(b.robot, 0)
            # sub-positions over the exposure (motion blur), centred on the capture instant
            speed_px = (abs(b.v) + 0.07 * abs(b.omega)) * s.exposure * 330.0  # ~330 px/m at the centre
            m = max(1, int(np.ceil(speed_px / s.blur_px_per_sample)))
            for j in range(m):
                dt = s.exposure * ((j + 0.5) / m - 0.5)
                th = b.theta + b.omega * dt
                leds, power = leds_world(b.x + b.v * np.cos(b.theta) * dt, b.y + b.v * np.sin(b.theta) * dt,
                                         th, b.robot, failed)
                err = self._placement(b.robot, failed)  # the board's LEDs are not exactly where drawn
                leds = leds + err @ np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
                if occluders is not None and len(occluders) and len(leds):
                    d = np.linalg.norm(leds[:, None, :] - occluders[None, :, :2], axis=2)
                    seen = ~np.any(d < occluders[None, :, 2], axis=1)
                    leds, power = leds[seen], power[seen]
                if len(leds) == 0:
                    continue
                world.append(leds)
                big = power > 1.5
                sg = np.where(big, s.centre_sigma, s.led_sigma)
                sig.append(sg)
                # the centre LED has twice the light of a small one, spread over its larger spot
                amp.append(s.led_peak * power * (s.led_sigma / sg) ** 2 / m)
        if not world:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        w = np.concatenate(world)
        px = self.camera.project(np.column_stack([w, np.full(len(w), MARKER_HEIGHT)]))
        return px, np.concatenate(sig), np.concatenate(amp)

    def _placement(self, robot: int, failed: int) -> np.ndarray:
        """Mounting errors (robot frame) of a robot's lit LEDs: fixed for the robot, seeded by its id."""
        key = (robot, failed)
        if key not in self._placements:
            n = len(leds_world(0.0, 0.0, 0.0, robot, 0)[0])
            err = np.random.default_rng([self.seed, robot, 0x1ED]).normal(0.0, self.settings.led_placement, (n, 2))
            keep = [i for i in range(n) if not (failed >> i) & 1]
            self._placements[key] = err[keep]
        return self._placements[key]

    # --- the frame ------------------------------------------------------------------------------
    def render(self, bodies: Iterable[Body], occluders: np.ndarray | None = None) -> np.ndarray:
        """A 1280 x 1024 uint8 frame."""
        px, sig, amp = self.spots(bodies, occluders)
        k = self.frames % len(self.noise)
        oy, ox = (int(v) for v in self.rng.integers(0, self.pad, 2))
        self.frames += 1
        h, w = self.camera.height, self.camera.width
        # the floor: round(bg + n) = round(bg) + n for an integer noise n, so the floor is the
        # rounded background plus the shifted noise, saturated (OpenCV, ~1 ms)
        floor = cv2.add(self._background_r, self.noise[k][oy:oy + h, ox:ox + w])
        out = np.clip(floor, 0, 255).astype(np.uint8)
        if len(px):
            self._draw_spots(out, self.noise[k], oy, ox, px, sig, amp)
        return out

    def _draw_spots(self, out: np.ndarray, noise: np.ndarray, oy: int, ox: int, px: np.ndarray, sig: np.ndarray,
                    amp: np.ndarray) -> None:
        """Add the LED spots (vignetted, with shot noise) where they fall: every sub-spot's light
        summed on the pixels within 3.5 σ of it (they overlap under motion blur), then light ->
        pixel once per pixel (shot noise, saturation).  Vectorized over spots and pixels."""
        h, w = out.shape
        rad = np.ceil(3.5 * sig).astype(np.int64)
        r = int(rad.max())
        off = np.arange(-r, r + 1)
        ix, iy = np.trunc(px[:, 0]).astype(np.int64), np.trunc(px[:, 1]).astype(np.int64)
        xs = ix[:, None] + off[None, :]  # (n, 2r+1)
        ys = iy[:, None] + off[None, :]
        okx = (np.abs(off)[None, :] <= rad[:, None]) & (xs >= 0) & (xs < w)
        oky = (np.abs(off)[None, :] <= rad[:, None]) & (ys >= 0) & (ys < h)
        ok = oky[:, :, None] & okx[:, None, :]  # (n, 2r+1, 2r+1)
        kk, jy, jx = np.nonzero(ok)
        yy, xx = ys[kk, jy], xs[kk, jx]
        d2 = (xx - px[kk, 0]) ** 2 + (yy - px[kk, 1]) ** 2
        flat = yy * w + xx
        light = amp[kk] * self.gain.ravel()[flat] * np.exp(-d2 / (2.0 * sig[kk] ** 2))
        # a pixel under several sub-spots sums their light, in their order (as np.add.at into a
        # zeroed frame would, without a frame-sized scratch); every entry of a pixel reads the sum
        pixels, entry = np.unique(flat, return_inverse=True)
        sgl = np.bincount(entry, weights=light, minlength=len(pixels))[entry]
        shot = np.sqrt(self.settings.shot_gain * sgl) * self.rng.standard_normal(len(flat))
        v = self.background.ravel()[flat] + sgl + noise[yy + oy, xx + ox] + shot
        out.ravel()[flat] = (np.clip(v, 0.0, 255.0) + 0.5).astype(np.uint8)
