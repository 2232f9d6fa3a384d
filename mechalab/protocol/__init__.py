"""The wire of mechalab: messages, codec, key expressions, bus, faults and clock.

Services depend on this package and on nothing of each other (see DESIGN.md).
"""

from mechalab.protocol.errors import ConfigError, LinkError, ProtocolError, ScenarioError

__all__ = ["ConfigError", "LinkError", "ProtocolError", "ScenarioError"]
