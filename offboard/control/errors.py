"""The numeric core's exceptions: its branch of the package's one tree (:mod:`offboard.errors`)."""

from __future__ import annotations

from offboard.errors import OffboardError

__all__ = ["ControlError", "DesignError", "ParameterError"]


class ControlError(OffboardError, ValueError):
    """Base class of every error the control core raises on bad input."""


class ParameterError(ControlError):
    """A parameter value or parameter file is unusable (missing, non-finite, out of range)."""


class DesignError(ControlError):
    """A controller design is refused: unstable, not offset-free, or otherwise unusable."""
