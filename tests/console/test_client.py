"""The client's commands are built and checked before anything touches the bus: what a rig or a
robot would refuse is a ConfigError naming the problem (the live paths are the live tests')."""

from __future__ import annotations

from typing import Any

import pytest

from mechalab import ConfigError
from mechalab.services.console.client import check_task, heli_command, pkm_command


@pytest.mark.parametrize(
    ("mode", "kw", "needle"),
    [
        ("idle", {"kind": "circle"}, "kind: does not apply to a idle task"),
        ("joystick", {"controller": "vfo"}, "controller: does not apply to a joystick task"),
        ("setpoint", {}, "setpoint: give targets"),
        ("setpoint", {"targets": (0.5, 0.5), "controller": "do"}, "Do's method needs a moving reference"),
        ("formation", {"shape": "hexagon"}, "formation shape 'hexagon' unknown"),
        ("formation", {"spacing": 9.0}, "spacing 9.0 m outside [0.2, 3.0]"),
        ("formation", {"offsets": (0.1, 0.2)}, "offsets: a formation needs one offset per robot"),
        ("formation", {"offsets": {1: (0.0, 0.0)}, "shape": "line"}, "shape: does not apply with explicit offsets"),
        ("trajectory", {"controller": "pid"}, "controller 'pid' unknown"),
        ("trajectory", {"kind": "spiral"}, "'spiral' unknown"),
        ("trajectory", {"kind": "circle", "params": {"amplitude": 1.0}}, "circle has no parameter 'amplitude'"),
        ("trajectory", {"start_in": -1.0}, "start_in -1.0 s outside [0, 600]"),
        ("trajectory", {"retries": 50}, "retries 50 outside [0, 20]"),
        ("dance", {}, "task mode 'dance'"),
    ],
)
def test_a_task_is_checked_before_it_is_sent(mode: str, kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        check_task(mode, **kw)
    assert needle in str(err.value)


def test_a_good_task_passes_its_check() -> None:
    check_task("formation", kind="lemniscate", shape="wedge", spacing=0.8, controller="vfo_apf")
    check_task("setpoint", targets={1: (0.5, 0.5), 2: (-0.5, 0.5)})
    check_task("trajectory", kind="circle", params={"radius": 0.6}, offsets=(0.1, 0.0))


@pytest.mark.parametrize(
    ("action", "kw", "needle"),
    [
        ("reference", {"kind": "setpoint", "elevation": 3.0}, "outside the rig's range"),
        ("reference", {"kind": "step", "period": 10.0}, "period: does not apply to kind step"),
        ("reference", {"kind": "sine", "amplitude": (0.0, 2.0), "period": 5.0}, "of travel acceleration"),
        ("adapt", {"method": "magic"}, "bad heli command"),
    ],
)
def test_a_heli_command_the_rig_would_refuse_is_refused_here(action: str, kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        heli_command(action, **kw)  # type: ignore[arg-type]
    assert needle in str(err.value)


@pytest.mark.parametrize(
    ("action", "kw", "needle"),
    [
        ("track", {"n": 0.5}, "n = 0.5 outside [1, 100] periods"),
        ("track", {"target": (0.0, 0.0, 1.2)}, "outside the camera's working range"),
        ("track", {"estimator": "ekf"}, "estimator 'ekf': one of kalman, linear"),
        ("hit", {"velocity": (0.0, 0.0, 4.0)}, "above the planner's MVS"),
        ("serve", {"count": 0}, "count = 0 outside [1, 1000]"),
        ("serve", {"path": True, "axis": "z"}, "axis 'z'"),
    ],
)
def test_a_pkm_command_the_rig_would_refuse_is_refused_here(action: str, kw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        pkm_command(action, **kw)  # type: ignore[arg-type]
    assert needle in str(err.value)


def test_good_rig_commands_carry_what_was_asked() -> None:
    ref = heli_command("reference", kind="sine", elevation=0.1, amplitude=(0.05, 0.2), period=20.0).reference
    assert ref is not None and ref.kind == "sine" and ref.amplitude == [0.05, 0.2]
    assert heli_command("gust", torque=0.1).gust == 0.1
    cmd = pkm_command("serve", path=True, speed=0.4, radius=0.1, axis="x")
    assert cmd.params == {"path": 1.0, "speed": 0.4, "radius": 0.1, "axis": 1.0}
    assert pkm_command("track", target=(0.0, 0.0, 0.35), estimator="linear").params == {"n": 4.0, "estimator": 1.0}
