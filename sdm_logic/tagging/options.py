"""Tuning options of tag tracking, one frozen record validated once.

:class:`TrackingOptions` holds what applies to every plane of a study (the
Gabor bank, the myocardium mask, passes, smoothing, the tag-contrast floor).
What is known of each plane's tags (spacing, angles, grid or stripes) is
per plane and stays in :class:`~sdm_logic.tagging.geometry.TagOptions`, given
beside it (``tags=``); the step of the dense pixel tracks (``dense_spacing``)
chooses which observations are made, not how, and is its own argument of
:func:`~sdm_logic.tagging.track_plane` and a field of
:class:`~sdm_logic.pipeline.SDMParameters`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .._checks import (
    check_flag,
    check_integer,
    check_nonnegative,
    check_number,
    check_positive,
)
from ..errors import ParameterError

__all__ = ["MAX_MOTION_TAGS", "TrackingOptions"]

MAX_MOTION_TAGS = 10 / 7
"""Default ``max_motion``, tag spacings (1.0 mm at 0.7 mm mouse tags)."""

_PER_PLANE = {
    "tag_spacing": "spacing",
    "tag_angles": "angles",
    "tag_pattern": "pattern",
    "lattice": "spacing/angles",
}


@dataclass(frozen=True)
class TrackingOptions:
    """How tags are tracked in every plane (defaults: those of ``sdm run``).

    Attributes
    ----------
    sigma : float, default 0.5
        Gabor envelope standard deviation, nominal tag spacings, in [0.1, 2].
    n_orientations : int, default 3
        Gabor filters per tag set across orientations (>= 1).
    orientation_range : float, default 20.0
        The orientations spread over +- this many degrees around the nominal (>= 0).
    n_spacings : int, default 3
        Gabor filters per tag set across spacings (>= 1).
    spacing_range : tuple of float, default (0.8, 1.35)
        Smallest and largest filter spacing, fractions of the nominal tag
        spacing (``0 < low <= high``); see :func:`~sdm_logic.tagging.gabor_bank`.
    masked : bool, default True
        Restrict filters and fits to the tracked myocardium; False uses the
        whole image.
    mask_erosion : float, default 1.0
        The filters see the tracked myocardium eroded by this many pixels
        (partial-volume boundary pixels and a lagging mask let blood and lung
        in), >= 0.  The signed family of magnitude SPAMM sees it uneroded, from
        the hand-off test on: its period is about the wall's thickness, and
        the erosion of a ragged tracked boundary took the apical walls' support.
    passes : int, default 2
        Filtering passes per frame (>= 1); each later pass uses the mask of the
        positions just tracked instead of the temporal prediction.
    smooth_frames : int, default 1
        Half-width, frames, of the binomial temporal filter applied to the
        control trajectories (frames with a converged phase match only); 0
        disables.
    tag_lines : bool, default True
        Grids: add tag-line points midway between intersections (one observed
        direction).  Stripes always give tag-line points.
    dense_sigma : float, default 0.5
        Window (Gaussian standard deviation, nominal tag spacings, in [0.2, 2])
        of the local tag-model fits that place the dense tracks of a grid.
    max_motion : float or None, default None
        Largest plausible distance of myocardium from its ED mask, mm (> 0):
        the analyzed region is the ED mask dilated by it (plus 2 pixels) and
        points beyond it are flagged invalid.  None: :data:`MAX_MOTION_TAGS` =
        10/7 of the plane's mean tag spacing (tags are laid about as far apart
        as the wall is thick, so this follows the size of the heart).
    min_tag_snr : float, default 4.0
        Points whose tag amplitude is below this many times the amplitude of
        pure image noise (estimated per frame) have lost tag contrast and are
        invalid, >= 0 (dimensionless).
    handoff : bool, default True
        Hand off to the signed SPAMM family when magnitude tags fade (see
        :func:`~sdm_logic.tagging.track_plane`); False tracks the tag family
        throughout (e.g. CSPAMM, which has no offset).

    Raises
    ------
    ParameterError
        A field out of its range (the message names the field).

    Examples
    --------
    >>> TrackingOptions(passes=1, smooth_frames=0).passes
    1
    """

    sigma: float = 0.5
    n_orientations: int = 3
    orientation_range: float = 20.0
    n_spacings: int = 3
    spacing_range: tuple[float, float] = (0.8, 1.35)
    masked: bool = True
    mask_erosion: float = 1.0
    passes: int = 2
    smooth_frames: int = 1
    tag_lines: bool = True
    dense_sigma: float = 0.5
    max_motion: float | None = None
    min_tag_snr: float = 4.0
    handoff: bool = True

    def __post_init__(self) -> None:
        check_number(self.sigma, "TrackingOptions.sigma", low=0.1, high=2.0, unit="tag spacings")
        check_number(self.dense_sigma, "TrackingOptions.dense_sigma", low=0.2, high=2.0,
                     unit="tag spacings")
        for name in ("n_orientations", "n_spacings", "passes"):
            check_integer(getattr(self, name), f"TrackingOptions.{name}", low=1)
        check_integer(self.smooth_frames, "TrackingOptions.smooth_frames", low=0)
        check_nonnegative(self.orientation_range, "TrackingOptions.orientation_range", unit="deg")
        check_nonnegative(self.mask_erosion, "TrackingOptions.mask_erosion", unit="pixels")
        check_nonnegative(self.min_tag_snr, "TrackingOptions.min_tag_snr")
        check_positive(self.max_motion, "TrackingOptions.max_motion", unit="mm", optional=True)
        for name in ("masked", "tag_lines", "handoff"):
            check_flag(getattr(self, name), f"TrackingOptions.{name}")
        self._check_spacing_range()

    def _check_spacing_range(self) -> None:
        try:
            low, high = (float(v) for v in self.spacing_range)
        except (TypeError, ValueError):
            low = high = math.nan
        if not 0 < low <= high < math.inf:
            raise ParameterError(
                "TrackingOptions.spacing_range must be (low, high) with 0 < low <= high "
                f"(fractions of the tag spacing), got {self.spacing_range!r}"
            )
        object.__setattr__(self, "spacing_range", (low, high))

    @property
    def bank(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~sdm_logic.tagging.gabor_bank`."""
        return {"n_orientations": self.n_orientations, "orientation_range": self.orientation_range,
                "n_spacings": self.n_spacings, "spacing_range": self.spacing_range}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> TrackingOptions:
        """Options from plain data (``dataclasses.asdict``, ``summary.json``).

        Parameters
        ----------
        values : mapping of str to object
            Field values; missing fields keep their defaults, lists become tuples.

        Raises
        ------
        ParameterError
            An unknown key (the message lists the valid ones), a per-plane tag
            key (those belong in ``TagOptions``) or a value out of range.
        """
        if not isinstance(values, Mapping):
            raise ParameterError(
                f"tracking options must be a TrackingOptions or a dict, got {type(values).__name__}"
            )
        per_plane = sorted(set(values) & set(_PER_PLANE))
        if per_plane:
            raise ParameterError(
                f"tracking options {per_plane} are per plane: give tags=TagOptions("
                f"{', '.join(_PER_PLANE[k] + '=...' for k in per_plane)}) or a dict of them by "
                "plane name"
            )
        if "dense_spacing" in values:
            raise ParameterError(
                "dense_spacing is not a tracking option: give SDMParameters(dense_spacing=...) "
                "or track_plane(dense_spacing=...)"
            )
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(values) - set(valid))
        if unknown:
            raise ParameterError(f"unknown tracking options {unknown}; valid ones: {valid}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
