"""Global, mid-ventricular and per-segment strain curves, peaks and time to peak."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .analysis import Strain
from .gradient import COMPONENTS

__all__ = ["PEAK_SENSE", "StrainCurves", "curves"]

#: Sign of the peak of each component: +1 = maximum, -1 = minimum, 0 = largest magnitude.
PEAK_SENSE = {"Err": 1, "Ecc": -1, "Ell": -1, "Erc": 0, "Erl": 0, "Ecl": 0}


@dataclass(frozen=True)
class StrainCurves:
    """Mean strain curves over the cycle and their peaks.

    Series are, in order, ``"global"`` (all points with a segment), ``"mid"``
    (mid-ventricular, segments 7-12) and AHA segments ``"1"`` .. ``"17"``.
    Means are unweighted over model points.

    Attributes
    ----------
    labels : tuple of str, length S = 19
        Series names.
    values : ndarray of shape (S, F, 6)
        Mean strain per series, frame and component (NaN for an empty series).
    counts : ndarray of shape (S,), int
        Number of model points per series.
    peak : ndarray of shape (S, 6)
        Signed peak per component (:data:`PEAK_SENSE`: max Err, min Ecc and
        Ell, largest magnitude for shears); NaN for an empty series.
    peak_frame : ndarray of shape (S, 6), int
        Frame of the peak (-1 for an empty series).
    frame_times : ndarray of shape (F,) or None
        Frame times, s.
    """

    labels: tuple[str, ...]
    values: np.ndarray
    counts: np.ndarray
    peak: np.ndarray
    peak_frame: np.ndarray
    frame_times: np.ndarray | None = None

    @property
    def time_to_peak(self) -> np.ndarray:
        """Time from the first frame to the peak, s, shape (S, 6) (NaN when unknown)."""
        if self.frame_times is None:
            return np.full(self.peak.shape, np.nan)
        t = self.frame_times[np.maximum(self.peak_frame, 0)] - self.frame_times[0]
        return np.where(self.peak_frame >= 0, t, np.nan)

    def series(self, label: str) -> np.ndarray:
        """Curve of one series, ndarray of shape (F, 6)."""
        if label not in self.labels:
            raise InputError(f"unknown strain series {label!r}; choose one of {self.labels}")
        return self.values[self.labels.index(label)]


def curves(strain: Strain, *, frame_times: np.ndarray | None = None) -> StrainCurves:
    """Global, mid-ventricular and per-segment mean strain curves and peaks.

    Parameters
    ----------
    strain : Strain
        From :func:`compute`.
    frame_times : ndarray of shape (F,), optional
        Frame times, s, for :attr:`StrainCurves.time_to_peak`.

    Returns
    -------
    StrainCurves
    """
    vals, seg = strain.values, strain.segments
    if frame_times is not None:
        frame_times = np.asarray(frame_times, dtype=float)
        if frame_times.shape != (len(vals),):
            raise InputError(f"frame_times must have shape ({len(vals)},), got {frame_times.shape}")
    masks = [seg > 0, (seg >= 7) & (seg <= 12)] + [seg == k for k in range(1, 18)]
    member = np.array(masks, dtype=float)  # (S, n)
    counts = member.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.einsum("sn,fnc->sfc", member, vals) / counts[:, None, None]
    sense = np.array([PEAK_SENSE[c] for c in COMPONENTS])
    score = np.where(sense == 0, np.abs(mean), mean * sense)  # peak = argmax of score
    empty = counts == 0
    score[empty] = 0.0
    peak_frame = np.argmax(score, axis=1)
    peak = np.take_along_axis(mean, peak_frame[:, None, :], axis=1)[:, 0]
    peak_frame[empty] = -1
    labels = ("global", "mid") + tuple(str(k) for k in range(1, 18))
    return StrainCurves(
        labels=labels,
        values=mean,
        counts=counts.astype(int),
        peak=peak,
        peak_frame=peak_frame,
        frame_times=frame_times,
    )
