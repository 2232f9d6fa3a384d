"""The LED marker pattern on top of each robot: it encodes the robot's id and heading.

Robot frame (x forward, y left), all LEDs on the marker board at ``MARKER_HEIGHT``:

* the **centre LED** (large diffuser, twice the light) at the body centre: where the robot is;
* the **anchor LED** 70 mm ahead of it: which way the robot faces (its radius differs from the
  code ring's, so it is never mistaken for a code LED);
* the **code ring**: ten slots 50 mm from the centre at (k + ½)·36°; exactly five are lit.

A constant-weight code (5 of 10, C(10,5) = 252 ids) detects any number of missing LEDs — an
occluded or failed LED makes four, never another valid code — and a stray blob makes six: a
partial or ambiguous pattern is "not found", never the wrong robot.  Ids 0..251 are encodable.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = [
    "ANCHOR_RADIUS",
    "CODES",
    "CODE_RADIUS",
    "MAX_ID",
    "SLOT_ANGLES",
    "code_of",
    "id_of",
    "led_layout",
    "leds_world",
]

ANCHOR_RADIUS = 0.070  # [m]
CODE_RADIUS = 0.050  # [m]
N_SLOTS = 10
WEIGHT = 5
SLOT_ANGLES = (np.arange(N_SLOTS) + 0.5) * (2 * np.pi / N_SLOTS)  # [rad] from the heading
CODES: list[tuple[int, ...]] = list(itertools.combinations(range(N_SLOTS), WEIGHT))
MAX_ID = len(CODES) - 1  # 251
_INDEX = {c: i for i, c in enumerate(CODES)}


def code_of(robot: int) -> tuple[int, ...]:
    """The lit slots of robot ``robot``."""
    if not 0 <= robot <= MAX_ID:
        raise ValueError(f"robot id {robot} cannot be encoded by the marker pattern (0..{MAX_ID})")
    return CODES[robot]


def id_of(lit: tuple[int, ...]) -> int | None:
    """The robot whose code is exactly these lit slots (sorted), or None."""
    return _INDEX.get(tuple(sorted(lit)))


def led_layout(robot: int, failed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """LED positions (K, 2) in the robot frame and their brightness (K,), without failed LEDs.

    ``failed``: bit 0 the centre LED, bit 1 the anchor, bit 2 + j the j-th lit code LED.
    """
    pts = [(0.0, 0.0), (ANCHOR_RADIUS, 0.0)]
    power = [2.0, 1.0]
    for k in code_of(robot):
        a = SLOT_ANGLES[k]
        pts.append((CODE_RADIUS * np.cos(a), CODE_RADIUS * np.sin(a)))
        power.append(1.0)
    keep = [i for i in range(len(pts)) if not (failed >> i) & 1]
    return np.array(pts)[keep], np.array(power)[keep]


def leds_world(x: float, y: float, theta: float, robot: int, failed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of a robot's LEDs and their brightness."""
    pts, power = led_layout(robot, failed)
    c, s = np.cos(theta), np.sin(theta)
    return np.column_stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]]), power
