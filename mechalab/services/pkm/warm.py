"""Compile every kernel the pkm service runs into numba's cache (or load them from it): the
joint loop, the camera and estimator, the launcher's flight model.  Run by ``lab up`` before the
fleet starts when the cache may be cold (see ``mechalab/services/robot_agent/warm.py``: ~21 s of CPU here)."""

from __future__ import annotations

from mechalab.services.pkm.rig import PkmRig


def warm() -> None:
    rig = PkmRig(brake_when_idle=True)
    rig.step(1)
    rig.aim_launcher()


if __name__ == "__main__":
    warm()
