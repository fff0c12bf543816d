"""The plant package's own errors: one root, raised early, naming the valid choices."""

from __future__ import annotations

__all__ = ["IKError", "InvalidParameter", "LifecycleError", "PlantError", "UnknownRobot"]


class PlantError(Exception):
    """Root of every error raised by ``plant``."""


class InvalidParameter(PlantError, ValueError):
    """A parameter is out of its valid range; the message names the range."""


class UnknownRobot(PlantError, KeyError):
    """``load_robot`` was asked for a name it does not know."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message readable
        return str(self.args[0]) if self.args else ""


class LifecycleError(PlantError, RuntimeError):
    """A plant call is not allowed in the plant's current lifecycle state."""


class IKError(PlantError, RuntimeError):
    """Inverse kinematics did not reach the target within tolerance and limits."""
