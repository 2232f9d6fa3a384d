"""``lab joystick --robot N [--option 1|2]``: drive one robot from the keyboard (the original
console's Joystick mode, its two options).

* **Option 1** (``velocity``, the default): the arrows change the commanded velocities (up/down: v
  by 0.05 m/s; left/right: ω by 0.3 rad/s).
* **Option 2** (``heading``): the arrows change a speed (up/down, 0.05 m/s) and a heading in the lab
  frame (left/right, 15°; it starts at the robot's own heading); the robot holds the heading on its
  own pose estimate (u_ω = k_θ·(heading − θ)) and drives as it lines up — steering by the map, not
  by the rate.

Space stops (zero speed), ``q`` quits (the robot is stopped and left idle).  The command is sent
at 10 Hz; the robot stops by itself if it hears nothing for 0.5 s (its deadman), so a lost
console stops it.  Works in any terminal (raw mode, no curses).
"""

from __future__ import annotations

import math
import os
import select
import sys
import termios
import time
import tty
from collections.abc import Callable

from mechalab.services.console.client import Lab, LabError

__all__ = ["KEYS", "MODES", "Teleop", "run_joystick"]

KEYS = {b"\x1b[A": (0.05, 0.0), b"\x1b[B": (-0.05, 0.0), b"\x1b[C": (0.0, -0.3), b"\x1b[D": (0.0, 0.3)}
MODES = {1: "velocity", 2: "heading"}  # the original console's Joystick Option 1 and Option 2
RATE_HZ = 10.0


HEADING_STEP = math.radians(15.0)  # [rad] Option 2: left/right turn the heading by this


class Teleop:
    """Key presses -> the joystick command, clamped to the robot's limits.  Option 1: (v, ω);
    Option 2: (speed ≥ 0, heading), the heading wrapped into (−π, π]."""

    def __init__(self, v_max: float = 0.6, w_max: float = 4.0, mode: str = "velocity", heading: float = 0.0) -> None:
        if mode not in MODES.values():
            raise ValueError(f"joystick mode {mode!r}: one of {', '.join(MODES.values())}")
        self.mode = mode
        self.v, self.w = 0.0, 0.0
        self.heading = heading
        self.v_max, self.w_max = v_max, w_max
        self.quit = False
        self._buf = b""

    @property
    def command(self) -> list[float]:
        """What the robot is sent: [v, ω] (Option 1) or [speed, heading] (Option 2)."""
        return [self.v, self.w] if self.mode == "velocity" else [self.v, self.heading]

    def _key(self, dv: float, dw: float) -> None:
        if self.mode == "velocity":
            self.v = max(-self.v_max, min(self.v_max, round(self.v + dv, 3)))
            self.w = max(-self.w_max, min(self.w_max, round(self.w + dw, 3)))
        else:
            self.v = max(0.0, min(self.v_max, round(self.v + dv, 3)))
            turn = HEADING_STEP * (1 if dw > 0 else -1 if dw < 0 else 0)
            self.heading = math.remainder(self.heading + turn, 2 * math.pi)

    def feed(self, data: bytes) -> None:
        self._buf += data
        while self._buf:
            for seq, (dv, dw) in KEYS.items():
                if self._buf.startswith(seq):
                    self._key(dv, dw)
                    self._buf = self._buf[len(seq):]
                    break
            else:
                c, self._buf = self._buf[:1], self._buf[1:]
                if c == b" ":
                    self.v = self.w = 0.0
                elif c in (b"q", b"Q", b"\x03"):
                    self.quit = True
                elif c == b"\x1b" and len(self._buf) < 2:
                    self._buf = c + self._buf  # an escape sequence still arriving
                    return


def run_joystick(lab: Lab, robot: int, fd: int | None = None, out: Callable[[str], None] | None = None,
                 duration: float | None = None, mode: str = "velocity") -> int:
    """Teleoperate ``robot`` from the terminal on ``fd`` until ``q`` (or ``duration`` seconds);
    ``mode`` "velocity" (Option 1) or "heading" (Option 2)."""
    fd = sys.stdin.fileno() if fd is None else fd
    out = out or (lambda s: (sys.stdout.write(s), sys.stdout.flush()))
    old = termios.tcgetattr(fd) if os.isatty(fd) else None
    if old is not None:
        tty.setcbreak(fd, termios.TCSANOW)  # keys typed ahead are kept
    try:
        lab.task("joystick", robots=[robot])
    except LabError as exc:
        if old is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        out(f"robot {robot} did not accept joystick mode: {exc}\r\n")
        return 1
    tel = lab.console.telemetry_of(robot, timeout=1.0)
    pad = Teleop(mode=mode, heading=tel.pose[2] if tel is not None else 0.0)
    out(("arrows: v / ω" if mode == "velocity" else "arrows: speed / heading") + "   space: stop   q: quit\r\n")
    t_end = None if duration is None else time.monotonic() + duration
    try:
        next_send = time.monotonic()
        while not pad.quit and (t_end is None or time.monotonic() < t_end):
            ready, _, _ = select.select([fd], [], [], max(0.0, next_send - time.monotonic()))
            if ready:
                data = os.read(fd, 64)
                if not data:
                    break
                pad.feed(data)
            if time.monotonic() >= next_send:
                lab.drive(robot, *pad.command, mode=mode)  # type: ignore[arg-type]
                latest = lab.console.telemetry.latest_per_key()
                state = next((e.body.state for e in latest.values() if e.body.robot == robot), "?")
                what = (f"v {pad.v:+.2f} m/s  ω {pad.w:+.2f} rad/s" if mode == "velocity" else
                        f"speed {pad.v:.2f} m/s  heading {math.degrees(pad.heading):+4.0f}°")
                out(f"\rrobot {robot}  {what}  state {state:<9}")
                next_send += 1.0 / RATE_HZ
    finally:
        if old is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        try:
            lab.task("idle", robots=[robot])
            out("\r\nstopped\r\n")
        except LabError as exc:  # it stops by itself (its deadman); say why it is not idle
            out(f"\r\nstopped; robot {robot} not left idle: {exc}\r\n")
    return 0
