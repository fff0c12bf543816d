"""The link's errors."""

from __future__ import annotations

from ..errors import PlantError

__all__ = ["LinkError"]


class LinkError(PlantError, ConnectionError):
    """The link to the robot target failed (or refused): the message says why.

    ``kind`` is one short word for the runtime's mapping: ``handshake``, ``version``,
    ``stale``, ``target_brake``, ``estop``, ``enable`` or ``closed``.
    """

    def __init__(self, message: str, kind: str = "link") -> None:
        super().__init__(message)
        self.kind = kind
