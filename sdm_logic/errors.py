"""Exception types of SDM.

Every error that bad input can cause is an :class:`SDMError`, a subclass of
:class:`ValueError`, whose message names the offending argument or file and
says how to fix it.
"""

from __future__ import annotations

__all__ = [
    "SDMError",
    "InputError",
    "GeometryError",
    "GraphError",
    "ObservabilityError",
    "ParameterError",
    "TrackingError",
    "OutputError",
    "CancelledError",
    "DependencyError",
]


class SDMError(ValueError):
    """Base class of all errors raised by SDM for bad input or parameters."""


class InputError(SDMError):
    """An input array or file is malformed (shape, NaN/inf, unreadable, wrong dimension)."""


class GeometryError(SDMError):
    """Inputs do not agree in space (label map on another grid, slices outside the heart)."""


class GraphError(SDMError):
    """The meshless neighbor graph is unusable (disconnected, too few neighbors)."""


class ObservabilityError(SDMError):
    """Observations cannot determine the motion (too few or degenerate control points)."""


class ParameterError(SDMError):
    """A tuning parameter is outside its valid range."""


class TrackingError(SDMError):
    """Images cannot be tag-tracked (untagged, tag spacing below the resolution, empty mask)."""


class OutputError(SDMError):
    """The output location cannot be written (exists and is not empty, not writable)."""


class CancelledError(SDMError):
    """The user cancelled a running analysis through its progress callback."""


class DependencyError(SDMError):
    """An optional dependency of a feature is not installed (the message says how to install it)."""
