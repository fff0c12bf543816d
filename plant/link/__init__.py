"""The network link to the robot's real-time target, and its emulator.

Imports only numpy, the standard library and ``plant``. Public API::

    plant = HardwarePlant("127.0.0.1", 47000)    # a Plant, like SimulatedPlant
    plant.configure(); plant.activate()          # handshake; enable (after arming)
    state = plant.read(); plant.write(JointCommand(tau))
    plant.fault                                  # LinkError | None (latched)
    plant.link_stats                             # counters, RTT percentiles

    python -m plant.link.emulator --port 47000   # the robot side (see emulator.py)

The wire format is ``plant.link.protocol``; ``docs/link-protocol.md`` documents it.
"""

from __future__ import annotations

from .errors import LinkError
from .hardware import HardwarePlant, LinkClock, is_stale, realtime_priority
from .protocol import VERSION, ProtocolError

__all__ = [
    "VERSION",
    "HardwarePlant",
    "LinkClock",
    "LinkError",
    "ProtocolError",
    "is_stale",
    "realtime_priority",
]
