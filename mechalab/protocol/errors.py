"""Domain exceptions shared by every service.

Each message names the offending key or field, the value and what was allowed, so that an operator
reading a log line knows what to fix without opening the code.
"""

from __future__ import annotations


class ProtocolError(ValueError):
    """Bytes that are not a valid mechalab message (bad msgpack, unknown tag, bad field...)."""


class ConfigError(ValueError):
    """A bad setting: environment variable, fault spec, compose file or scenario."""


class LinkError(RuntimeError):
    """A serial or radio link failure that the link layer cannot hide (port gone, frame too big)."""


class ScenarioError(ConfigError):
    """A scenario file that does not follow the scenario contract (see protocol.scenario)."""
