"""``lab joystick --robot N``: drive one robot from the keyboard (the original's Joystick mode).

Arrow keys change the commanded velocities (up/down: v by 0.05 m/s; left/right: ω by 0.3 rad/s),
space stops, ``q`` quits (the robot is stopped and left idle).  The command is sent at 10 Hz; the
robot stops by itself if it hears nothing for 0.5 s (its deadman), so a lost console stops it.
Works in any terminal (raw mode, no curses).
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty
from collections.abc import Callable

from protocol.messages import RobotCommand, Task
from services.console.commands import Console, new_cmd_id

__all__ = ["KEYS", "Teleop", "run_joystick"]

KEYS = {b"\x1b[A": (0.05, 0.0), b"\x1b[B": (-0.05, 0.0), b"\x1b[C": (0.0, -0.3), b"\x1b[D": (0.0, 0.3)}
RATE_HZ = 10.0


class Teleop:
    """Key presses -> (v, ω) set-points, clamped to the robot's limits."""

    def __init__(self, v_max: float = 0.6, w_max: float = 4.0) -> None:
        self.v, self.w = 0.0, 0.0
        self.v_max, self.w_max = v_max, w_max
        self.quit = False
        self._buf = b""

    def feed(self, data: bytes) -> None:
        self._buf += data
        while self._buf:
            for seq, (dv, dw) in KEYS.items():
                if self._buf.startswith(seq):
                    self.v = max(-self.v_max, min(self.v_max, round(self.v + dv, 3)))
                    self.w = max(-self.w_max, min(self.w_max, round(self.w + dw, 3)))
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


def run_joystick(console: Console, robot: int, fd: int | None = None, out: Callable[[str], None] | None = None,
                 duration: float | None = None) -> int:
    """Teleoperate ``robot`` from the terminal on ``fd`` until ``q`` (or ``duration`` seconds)."""
    fd = sys.stdin.fileno() if fd is None else fd
    out = out or (lambda s: (sys.stdout.write(s), sys.stdout.flush()))
    old = termios.tcgetattr(fd) if os.isatty(fd) else None
    if old is not None:
        tty.setcbreak(fd, termios.TCSANOW)  # keys typed ahead are kept
    res = console.send(lambda cid: RobotCommand(cmd_id=cid, action="task", task=Task(mode="joystick")), [robot])
    if not res.ok:
        if old is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        out(f"robot {robot} did not accept joystick mode: {res.refused or 'no ack'}\r\n")
        return 1
    pad = Teleop()
    pub = console.publisher_for(robot)
    out("arrows: drive   space: stop   q: quit\r\n")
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
                pub.put(RobotCommand(cmd_id=new_cmd_id(), action="joystick", targets=[robot],
                                     joystick=[pad.v, pad.w]))
                tel = console.telemetry.latest_per_key()
                state = next((e.body.state for e in tel.values() if e.body.robot == robot), "?")
                out(f"\rrobot {robot}  v {pad.v:+.2f} m/s  ω {pad.w:+.2f} rad/s  state {state:<9}")
                next_send += 1.0 / RATE_HZ
    finally:
        if old is not None:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)
        console.send(lambda cid: RobotCommand(cmd_id=cid, action="task", task=Task(mode="idle")), [robot])
        out("\r\nstopped\r\n")
    return 0
