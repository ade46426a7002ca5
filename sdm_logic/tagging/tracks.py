"""The tracker's output: control point tracks with their observation bases."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ControlTracks", "INTERSECTION", "TAG_LINE", "DENSE"]

INTERSECTION, TAG_LINE, DENSE = 0, 1, 2
"""Values of :attr:`ControlTracks.kind`."""


@dataclass
class ControlTracks:
    """Tracked control points of one plane or a whole study.

    Attributes
    ----------
    ed_positions : ndarray of shape (m, 3)
        ED positions, mm LPS.
    positions : ndarray of shape (F, m, 3)
        Tracked positions in their plane, mm; ``positions[0] == ed_positions``.
    basis : ndarray of shape (m, 3, 2)
        Observed unit directions: the plane's in-plane axes for tag intersections
        and dense pixel tracks; the ED tag normal (column 0) and a zero column 1
        for tag-line points.
    valid : ndarray of shape (F, m), bool
        False where the point left the image, lost tag contrast, did not match
        its phase pair or lies outside any plausible myocardium.
    confidence : ndarray of shape (F, m)
        In [0, 1]: tag amplitude relative to the median ED amplitude, lowered
        for points whose displacement disagrees with their neighbors' (0 for
        points that matched their phase pair nowhere near the prediction).
    plane : ndarray of shape (m,), int
        Index of the point's plane in ``study.planes``.
    kind : ndarray of shape (m,), int
        0 = tag intersection, 1 = tag-line point, 2 = dense pixel track (an ED
        myocardial pixel followed on its phase pair, placed on local tag-model
        fits; ``dense_spacing`` of :func:`~sdm_logic.tagging.track_plane`).
    pixels : ndarray of shape (F, m, 2)
        Tracked positions as continuous ``(i, j)`` indices of the point's plane.
    residual : ndarray of shape (F, m) or None
        Phase residual of the point's phase search in each frame against its ED
        phase pair, rad (the larger of the two tag directions' wrapped phase
        differences, before temporal smoothing; 0 at ED, inf where no phase
        match was found); None when the tracker did not record it.
    """

    ed_positions: np.ndarray
    positions: np.ndarray
    basis: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray
    plane: np.ndarray
    kind: np.ndarray
    pixels: np.ndarray
    residual: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        """Number of control points m."""
        return self.ed_positions.shape[0]

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.positions.shape[0]

    @classmethod
    def concatenate(cls, tracks: list[ControlTracks]) -> ControlTracks:
        """Join tracks of several planes (same frames) along the point axis.

        ``residual`` is kept only when every part has one.
        """
        axes = {"positions": 1, "valid": 1, "confidence": 1, "pixels": 1, "residual": 1}
        names = [n for n in cls.__annotations__
                 if all(getattr(t, n) is not None for t in tracks)]
        return cls(**{
            name: np.concatenate([getattr(t, name) for t in tracks], axis=axes.get(name, 0))
            for name in names
        })
