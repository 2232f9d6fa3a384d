"""Key expressions of the lab bus.  Services build keys only with these functions.

Layout (``<fleet>`` isolates concurrent runs, e.g. parallel tests)::

    lab/<fleet>/poses                         localizer -> everyone      PoseFrame, 25 Hz
    lab/<fleet>/robot/<id>/cmd                console -> one robot       RobotCommand (unicast)
    lab/<fleet>/robot/all/cmd                 console -> every robot     RobotCommand (broadcast)
    lab/<fleet>/robot/<id>/ack                robot -> console           Ack
    lab/<fleet>/robot/<id>/telemetry          robot -> console           Telemetry
    lab/<fleet>/truth/<source>                plant -> localizer         GroundTruth (evaluation only)
    lab/<fleet>/robot/<id>/manip              manipulator -> swarm       ManipulatorState
    lab/<fleet>/radio/<channel>/<addr>        cc2500 packets to one address
    lab/<fleet>/link/rs232/<id>/{down,up}     (pseudo-key: RS232 faults; never on the bus)
    lab/<fleet>/rig/<rig>/{state,cmd,ack}     heli, pkm
    lab/<fleet>/svc/<service>/<instance>/stats   ServiceStats heartbeat
    lab/<fleet>/svc/<service>/<instance>/event   Event
    lab/<fleet>/alive/<service>/<instance>    liveliness token

Example::

    >>> robot_cmd("lab", 3)
    'lab/lab/robot/3/cmd'
    >>> robot_cmd("lab", "all")
    'lab/lab/robot/all/cmd'
"""

from __future__ import annotations

import re
from typing import Literal

from mechalab.protocol.errors import ConfigError

ROOT = "lab"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def chunk(value: str | int, what: str) -> str:
    """Validate one key-expression chunk (no '/', wildcards or Zenoh specials)."""
    s = str(value)
    if not _CHUNK.match(s):
        raise ConfigError(f"{what} {s!r} is not a valid key chunk (allowed: letters, digits, '_', '.', '-')")
    return s


def _robot(robot: int | Literal["all", "*"]) -> str:
    if robot in ("all", "*"):
        return str(robot)
    if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot <= 254:
        raise ConfigError(f"robot id {robot!r} must be an int in [0, 254], 'all' or '*'")
    return str(robot)


def _fleet(fleet: str) -> str:
    return f"{ROOT}/{chunk(fleet, 'fleet')}"


def poses(fleet: str) -> str:
    return f"{_fleet(fleet)}/poses"


def robot_cmd(fleet: str, robot: int | Literal["all", "*"]) -> str:
    return f"{_fleet(fleet)}/robot/{_robot(robot)}/cmd"


def robot_ack(fleet: str, robot: int | Literal["*"]) -> str:
    return f"{_fleet(fleet)}/robot/{_robot(robot)}/ack"


def telemetry(fleet: str, robot: int | Literal["*"]) -> str:
    return f"{_fleet(fleet)}/robot/{_robot(robot)}/telemetry"


def truth(fleet: str, source: str = "*") -> str:
    """Ground truth published by one simulating process (``source``: its instance name)."""
    return f"{_fleet(fleet)}/truth/{_wild(source, 'source')}"


def manipulator(fleet: str, robot: int | Literal["*"]) -> str:
    return f"{_fleet(fleet)}/robot/{_robot(robot)}/manip"


def radio(fleet: str, channel: int, address: int | Literal["*"]) -> str:
    if not isinstance(channel, int) or not 0 <= channel <= 255:
        raise ConfigError(f"radio channel {channel!r} must be an int in [0, 255]")
    if address != "*" and (not isinstance(address, int) or not 0 <= address <= 255):
        raise ConfigError(f"radio address {address!r} must be an int in [0, 255] or '*'")
    return f"{_fleet(fleet)}/radio/{channel}/{address}"


Rig = Literal["heli", "pkm"]


def rig_state(fleet: str, rig: Rig | Literal["*"]) -> str:
    return f"{_fleet(fleet)}/rig/{_wild(rig, 'rig')}/state"


def rig_cmd(fleet: str, rig: Rig) -> str:
    return f"{_fleet(fleet)}/rig/{chunk(rig, 'rig')}/cmd"


def rig_ack(fleet: str, rig: Rig | Literal["*"]) -> str:
    return f"{_fleet(fleet)}/rig/{_wild(rig, 'rig')}/ack"


def serial_link(fleet: str, robot: int, direction: Literal["down", "up"]) -> str:
    """Pseudo-key naming one direction of a robot's RS232 link, so that a fault spec can address it.
    It never goes on the bus: the serial link is a pty between two halves of the robot."""
    if direction not in ("down", "up"):
        raise ConfigError(f"serial direction {direction!r} must be 'down' or 'up'")
    return f"{_fleet(fleet)}/link/rs232/{_robot(robot)}/{direction}"


def stats(fleet: str, service: str = "*", instance: str = "*") -> str:
    return f"{_fleet(fleet)}/svc/{_wild(service, 'service')}/{_wild(instance, 'instance')}/stats"


def recorder_cmd(fleet: str) -> str:
    """Commands to the recorder (the live "Write To File")."""
    return f"{_fleet(fleet)}/recorder/cmd"


def recorder_ack(fleet: str) -> str:
    return f"{_fleet(fleet)}/recorder/ack"


def events(fleet: str, service: str = "*", instance: str = "*") -> str:
    return f"{_fleet(fleet)}/svc/{_wild(service, 'service')}/{_wild(instance, 'instance')}/event"


def alive(fleet: str, service: str = "*", instance: str = "*") -> str:
    return f"{_fleet(fleet)}/alive/{_wild(service, 'service')}/{_wild(instance, 'instance')}"


def rerun(fleet: str, service: str = "*") -> str:
    """What a service logs for its Rerun recording, to the one process that writes them."""
    return f"{_fleet(fleet)}/rerun/{_wild(service, 'service')}"


def everything(fleet: str) -> str:
    """Every key of one fleet (for the recorder and for fuzzing)."""
    return f"{_fleet(fleet)}/**"


def _wild(value: str, what: str) -> str:
    return "*" if value == "*" else chunk(value, what)


def parse_alive(key: str) -> tuple[str, str]:
    """``lab/<fleet>/alive/<service>/<instance>`` -> (service, instance)."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "alive":
        raise ConfigError(f"{key!r} is not a liveliness key")
    return parts[3], parts[4]


def parse_robot(key: str) -> int:
    """Robot id of a ``lab/<fleet>/robot/<id>/...`` key."""
    parts = key.split("/")
    if len(parts) < 5 or parts[0] != ROOT or parts[2] != "robot" or not parts[3].isdigit():
        raise ConfigError(f"{key!r} is not a per-robot key")
    return int(parts[3])


def parse_id_ranges(spec: str) -> list[int]:
    """``"1-4,7"`` -> [1, 2, 3, 4, 7]; robot ids in [0, 254], no duplicates.

    >>> parse_id_ranges("1-3,7")
    [1, 2, 3, 7]
    """
    out: list[int] = []
    for part in str(spec).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
            else:
                a = b = int(part)
        except ValueError:
            raise ConfigError(f"robot ids {spec!r}: {part!r} is not N or N-M") from None
        if not (0 <= a <= b <= 254):
            raise ConfigError(f"robot ids {spec!r}: {part!r} must be within [0, 254] with N <= M")
        out.extend(range(a, b + 1))
    if not out:
        raise ConfigError(f"robot ids {spec!r}: no ids")
    if len(set(out)) != len(out):
        raise ConfigError(f"robot ids {spec!r}: duplicate ids")
    return out


def format_id_ranges(ids: list[int], sep: str = ",") -> str:
    """[1, 2, 3, 7] -> ``"1-3,7"`` (``sep="_"`` makes it a key chunk); the inverse of parse_id_ranges.

    >>> format_id_ranges([1, 2, 3, 7])
    '1-3,7'
    """
    ids = sorted(ids)
    if not ids:
        raise ConfigError("no robot ids")
    out, start = [], ids[0]
    for a, b in zip(ids, [*ids[1:], None], strict=True):
        if b != a + 1:
            out.append(f"{start}-{a}" if a != start else str(a))
            start = b
    return sep.join(out)
