"""The numeric core's exceptions: one hierarchy, every message says what to change."""

from __future__ import annotations

__all__ = ["ControlError", "DesignError", "ParameterError"]


class ControlError(ValueError):
    """Base class of every error the control core raises on bad input."""


class ParameterError(ControlError):
    """A parameter value or parameter file is unusable (missing, non-finite, out of range)."""


class DesignError(ControlError):
    """A controller design is refused: unstable, not offset-free, or otherwise unusable."""
