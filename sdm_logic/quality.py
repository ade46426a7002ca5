"""Quality verdict of an analysis: can its motion and strain be trusted?

An analysis that runs is not necessarily right: tags that fade or blur, frames
out of order or a tracker that lost its way still give a deformed model.  This
module condenses what the tracker and the solver know about that into one
verdict, ``"good"``, ``"questionable"`` or ``"failed"``, with one-line reasons
that name the plane and the frames.

Figures, per frame ``f`` and per plane ``p`` (over the plane's control tracks
that entered the model, i.e. were valid at end-diastole):

``lost_fraction``
    Tracks invalid in frame ``f`` (left the image or the myocardium, lost tag
    contrast, no phase match), over the plane's tracks.
``gross_error_fraction``
    Observed (valid) tracks flagged as gross errors, over the observed tracks.
    For SDM-L1+L2 this is the solver's own flag, a non-zero sparse error
    ``e`` (Eq. 7-8 of the paper); LDM and SDM-L1 flag nothing, so the same
    rule, a misfit above the soft threshold ``gamma / 2`` in an observed
    direction, is applied to their residuals with the default ``gamma``.
``median_phase_residual``
    Median over the observed tracks of the phase residual of the tracked
    position against its ED phase pair, rad (NaN when the tracker did not
    record residuals or no track is observed).

and for the whole study the solver's convergence.

Lost tracks explained by through-plane motion (:func:`explained_losses`) are
reported, not counted: a track follows the material of its plane's slab, and
when the heart carries that material out of the slab (the base descends by
more than half the slice thickness of a basal SA slice) its loss is physical.
A lost track is explained when the fitted position of its material point, the
model's estimate from the other observations, lies more than half the slice
thickness plus one pixel from the plane, and only in frames where that
through-plane motion is observed: the crossing planes' tracks of the same
material (those that lay in the slab at ED, in planes whose normal is more
than 45 degrees from this plane's) pass the lost and gross-error rules below.
SA-only studies explain nothing (their through-plane motion is not observed).
The explained fraction per frame and plane is ``explained_lost_fraction``; the
lost-tracks rules use ``lost_fraction - explained_lost_fraction``, and each
plane whose explained losses kept frames from being questionable gets an
informative line among the reasons.

A slab the base enters empties instead of being refilled, and its tracks are
lost before their material is a pixel beyond its face: the partial volume of
the base's exit. A slab column's tag amplitude is the average over the slice
thickness (box profile), so it falls with the fraction of the column that
still holds myocardium (:func:`slab_myocardium`: the column through the fitted
position, the base plane carried by the track's own material, which descends
no further than the base), and the tracker drops a track whose tag SNR falls
under its contrast floor (``TrackingOptions.min_tag_snr = 4``). Given the
model's base plane and the tracks' phase residuals, a track lost to the
contrast floor (its phase search converged, :data:`PHASE_MATCH`) is then also
explained when its fitted material point lies beyond the slab's face (more
than half the slice thickness from the plane, no pixel margin: the track's own
material is no longer imaged and less than half of its ED column remains in
the slab) and the fitted motion removed more than one pixel over the slice
thickness of the column's myocardium since ED (the base's fitted position is
precise to about a pixel), in frames where the crossing planes observe the
motion as above. A mid-ventricular slab is refilled by the myocardium beyond
it (its column stays full), so its losses need the pixel margin of the general
rule. The contrast floor itself is not in the rule: the tracks do not carry
their tag SNR, and the full slab's SNR, against which the floor acts, changes
with the tag fading. Calibration (``benchmarks/bench_partial_volume.py``,
human preset, seed 0, SA0 2-10 mm below the ED base, 8 mm slices, 1.3 mm
pixels): in frames 3, 4, 5 the true column myocardium of SA0's tracks is 0.97,
0.75, 0.53 and SA0's median tag SNR over SA1's (a full slab in the same frame)
0.93, 0.68, 0.49, so the tags fade with the column. In frame 5, 84 % of SA0's
tracks are lost (167 of 171 under the contrast floor, median tag SNR 2.9),
their material 0.65 slice thicknesses from the plane in truth and 0.64 in the
fit, beyond the face by less than a pixel (0.66): unexplained before, now
explained (123 tracks more, every one at least 0.64 thicknesses out in truth;
2677 -> 2800 explained tracks over the study, none whose true material lies
within half the thickness of its plane). Without the contrast condition 11
tracks of frame 16 that failed their phase match at tag SNR 6.8 would be
explained too. From frame 6 on the plane shows no tags (column myocardium
0.34, 0.16, then 0) and the general rule explains its losses. The rule changes
nothing in the mouse default and SNR 8 studies or the 14-slice human stack;
the human LA-stripes study gains 75 explained tracks, all in SA0 (12 of them
in frame 4 with their material 0.45 thicknesses off in truth, lost to the
contrast floor at 72-75 % column myocardium; benchmarks/README.md).

The study's SA coverage (:func:`sa_coverage`) is judged once for all frames:
the in-plane (radial and circumferential) motion is seen only in the SA slices
that were tracked, so between two of them the model interpolates it and
beyond the outermost ones it extrapolates it: the longitudinal variation of
the twist there is not observed by any plane (an LA plane sees the
longitudinal and one in-plane direction, never the circumferential motion of
the wall it cuts).  ``extrapolated_fraction`` is the fraction of the model's
points that lie, along the SA normal, beyond the span of the tracked SA slabs.

Thresholds (:class:`QualityThresholds`, all dimensionless or radians, so they
hold at any pixel size, tag spacing or heart size):

``lost = 0.5``
    A frame is questionable when a plane has lost more than half of its
    tracks (not counting the explained ones): more of that plane's wall is
    then interpolated by the model than observed.  This rule holds for every
    method, also for SDM-L1, whose fit interpolates its observations and so
    flags no gross errors.
``gross = 0.5``
    A frame is questionable when more than half of a plane's observations are
    gross errors: the sparse-error model assumes gross errors are a minority,
    and at one half (the breakdown point of any robust fit) the solver can no
    longer tell the motion from the errors.
``residual = 0.1`` rad
    A frame is questionable when a plane's median phase residual exceeds 0.1
    rad (1.6 % of a tag period; the tracker accepts a point up to 0.35 rad and a
    converged phase search leaves ~0.003 rad): the typical point then stopped
    short of its phase pair (blurred, wrapped or inconsistent phase).
``extrapolated = 0.5`` (:data:`EXTRAPOLATED`)
    A study is questionable (whatever its frames) when more than half of the
    model's myocardium lies beyond its tracked SA slices: most of its
    in-plane motion is then an extrapolation from one end of the stack (one
    tracked slice: from a single height), not a measurement.  On the
    phantom's 3-slice stack 3.3 mm apart, whose outer slices lie above the
    base and below the apex, only the middle slice is tracked, 77 % of the
    model lies beyond it and the ES error is 15.5 % of the motion, 2.6 % when
    the same model points are fitted to the true 3D motion of its tracked
    points (``benchmarks/bench_sparse_stack.py``); the other protocols of
    ``benchmarks/bench_protocols.py`` measured leave 1-16 % beyond their slices.
``failed_fraction = 0.5``
    The verdict is ``"failed"`` when, over all frames after end-diastole, more
    than half of the observations are lost and not explained, or more than
    half of the observed ones are gross errors, or more than half of the
    frames are questionable; and whenever the solver did not converge.  Otherwise it is
    ``"questionable"`` if any frame is, else ``"good"``.

Calibration (``benchmarks/bench_quality.py``, all three methods): the default
phantom and, not calibrated on, its variants with a 30 degree tag angle, an
infarct and the four ``sdm demo`` variants lose at most 28 % of a plane's
tracks in any frame, with at most 38 % gross errors (48 % with LDM) and a
median residual of 0.02 rad: all good.  At SNR 8 the basal plane loses 99 %
of its tracks around end-systole, explained (its material descended out of the
slab), and every plane loses most of its tracks in late diastole as the tags
fade: questionable.  The default phantom
with its frames after ED shuffled, or its tags blurred away from mid-systole
on, is never good.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .errors import InputError, ParameterError
from .tagging.tracking import _CONVERGED

if TYPE_CHECKING:
    from .imageio import PlaneGeometry

__all__ = [
    "EXTRAPOLATED", "OBSERVING_COSINE", "QualityThresholds", "QualityReport", "SACoverage",
    "Verdict", "assess", "explained_losses", "gross_error_flags", "sa_coverage",
    "PHASE_MATCH", "slab_myocardium",
]

Verdict = Literal["good", "questionable", "failed"]


EXTRAPOLATED = 0.5
"""Largest fraction of the model's myocardium beyond the tracked SA slices in a good study
(the default of :attr:`QualityThresholds.extrapolated`)."""


@dataclass(frozen=True)
class QualityThresholds:
    """Limits of the quality verdict (see the module docstring for their meaning).

    Attributes
    ----------
    lost : float, default 0.5
        Largest fraction of a plane's tracks lost in a good frame.
    gross : float, default 0.5
        Largest fraction of a plane's observations flagged as gross errors in a
        good frame.
    residual : float, default 0.1
        Largest median phase residual of a plane in a good frame, rad.
    failed_fraction : float, default 0.5
        Over the frames after ED: fraction of lost observations, of gross
        errors, or of questionable frames beyond which the analysis failed.
    extrapolated : float, default :data:`EXTRAPOLATED` (0.5)
        Largest fraction of the model's myocardium beyond the tracked SA
        slices in a good study (:func:`sa_coverage`).
    """

    lost: float = 0.5
    gross: float = 0.5
    residual: float = 0.1
    failed_fraction: float = 0.5
    extrapolated: float = EXTRAPOLATED

    def __post_init__(self) -> None:
        for name in ("lost", "gross", "failed_fraction", "extrapolated"):
            if not 0 < getattr(self, name) < 1:
                raise ParameterError(f"QualityThresholds.{name} must lie in (0, 1)")
        if not (np.isfinite(self.residual) and self.residual > 0):
            raise ParameterError("QualityThresholds.residual must be > 0 rad")


@dataclass(frozen=True)
class SACoverage:
    """How the tracked SA slices cover the model along the SA normal (:func:`sa_coverage`).

    Attributes
    ----------
    tracked : int
        SA planes with tracks in the model.
    planes : int
        SA planes of the study.
    span : float
        Distance between the outermost tracked SA slabs' outer faces, mm (one
        slice thickness for a single tracked slice, 0 for none).
    extent : float
        Extent of the model's points along the SA normal, mm.
    extrapolated_fraction : float
        Fraction of the model's points beyond the span.
    """

    tracked: int
    planes: int
    span: float
    extent: float
    extrapolated_fraction: float


def sa_coverage(
    points: np.ndarray, sa_geometries: Sequence[PlaneGeometry], tracked: Sequence[bool]
) -> SACoverage:
    """The span of the tracked SA slices along their normal against the model's points.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        ED model points, mm.
    sa_geometries : sequence of PlaneGeometry
        The study's SA planes (parallel: one stack), in any order.
    tracked : sequence of bool
        Per SA plane, whether its tracks entered the model.

    Returns
    -------
    SACoverage
        A point is extrapolated when its height along the stack's normal lies
        beyond every tracked slab (more than half a slice thickness beyond the
        outermost tracked slice's center).
    """
    points, tracked = np.asarray(points, float), np.asarray(tracked, bool)
    if points.ndim != 2 or points.shape[1] != 3 or not len(points):
        raise InputError(f"sa_coverage: points must be (n, 3) with n > 0, got {points.shape}")
    if not sa_geometries or len(tracked) != len(sa_geometries):
        raise InputError(f"sa_coverage: need one tracked flag per SA plane, got {len(tracked)} "
                         f"for {len(sa_geometries)} planes")
    normal = sa_geometries[0].normal
    height = points @ normal
    extent = float(np.ptp(height))
    if not tracked.any():
        return SACoverage(0, len(tracked), 0.0, extent, 1.0)
    seen = [g for g, t in zip(sa_geometries, tracked, strict=True) if t]
    center = np.array([g.origin @ normal for g in seen])
    half = 0.5 * np.array([g.thickness for g in seen])
    lo, hi = np.min(center - half), np.max(center + half)
    out = float(np.mean((height < lo) | (height > hi)))
    return SACoverage(int(tracked.sum()), len(tracked), float(hi - lo), extent, out)


def _coverage_reasons(coverage: SACoverage | None, limit: float) -> list[str]:
    """The reason for a questionable SA coverage (empty when covered or unknown)."""
    if coverage is None or coverage.extrapolated_fraction <= limit:
        return []
    c = coverage
    return [f"SA coverage: {_percent(c.extrapolated_fraction)} of the model's myocardium lies "
            f"beyond the {c.tracked} tracked of {c.planes} SA slices (they span {c.span:.3g} "
            f"of its {c.extent:.3g} mm along the stack; limit {_percent(limit)}): its "
            "in-plane motion there is extrapolated, not observed"]


@dataclass(frozen=True)
class QualityReport:
    """Verdict and figures of one analysis (built by :func:`assess`).

    Attributes
    ----------
    verdict : {"good", "questionable", "failed"}
    reasons : list of str
        One human-readable line per problem found, then one per plane whose
        lost tracks, explained by through-plane motion, would otherwise have
        made frames questionable (information, not a problem); empty when
        good and no explanation was needed.
    planes : list of str
        Names of the planes with tracks, P.
    lost_fraction : ndarray of shape (F, P)
        All lost tracks, explained or not.
    explained_lost_fraction : ndarray of shape (F, P)
        Lost tracks explained by through-plane motion out of the slice
        (:func:`explained_losses`), over the plane's tracks; the lost-tracks
        rules count ``lost_fraction - explained_lost_fraction``.
    gross_error_fraction : ndarray of shape (F, P)
        NaN where a plane has no observed track.
    median_phase_residual : ndarray of shape (F, P)
        rad; NaN where unknown.
    frame_questionable : ndarray of shape (F,), bool
    converged : bool
        Whether the solver converged.
    iterations : int
        Solver iterations run.
    overall_lost : float
        Fraction of all observations after ED that are lost.
    overall_explained : float
        Fraction of all observations after ED that are lost and explained by
        through-plane motion.
    overall_gross : float
        Fraction of the observed ones after ED flagged as gross errors.
    thresholds : QualityThresholds
    coverage : SACoverage or None
        The tracked SA slices' coverage of the model (:func:`sa_coverage`);
        None when not assessed.
    """

    verdict: Verdict
    reasons: list[str]
    planes: list[str]
    lost_fraction: np.ndarray
    explained_lost_fraction: np.ndarray
    gross_error_fraction: np.ndarray
    median_phase_residual: np.ndarray
    frame_questionable: np.ndarray
    converged: bool
    iterations: int
    overall_lost: float
    overall_explained: float
    overall_gross: float
    thresholds: QualityThresholds
    coverage: SACoverage | None = None

    @property
    def questionable_frames(self) -> list[int]:
        """Indices of the questionable frames."""
        return np.flatnonzero(self.frame_questionable).tolist()

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view for ``summary.json`` (NaN stays float; the writer makes it null)."""
        per_plane = {
            name: {
                "lost_fraction": self.lost_fraction[:, p].tolist(),
                "explained_lost_fraction": self.explained_lost_fraction[:, p].tolist(),
                "gross_error_fraction": self.gross_error_fraction[:, p].tolist(),
                "median_phase_residual_rad": self.median_phase_residual[:, p].tolist(),
            }
            for p, name in enumerate(self.planes)
        }
        return {
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "questionable_frames": self.questionable_frames,
            "solver": {"converged": self.converged, "iterations": self.iterations},
            "overall": {
                "lost_fraction": self.overall_lost,
                "explained_lost_fraction": self.overall_explained,
                "gross_error_fraction": self.overall_gross,
            },
            "per_plane": per_plane,
            "thresholds": asdict(self.thresholds),
            "sa_coverage": None if self.coverage is None else {
                **asdict(self.coverage), "limit": self.thresholds.extrapolated},
        }


def gross_error_flags(
    outliers: np.ndarray, residuals: np.ndarray, method: str, gamma: float
) -> np.ndarray:
    """Which observations a fit treats as gross errors.

    Parameters
    ----------
    outliers, residuals : ndarray of shape (F, m, k)
        :attr:`~sdm_logic.solver.Fit.outliers` and ``residuals``, mm.
    method : str
        The fit's method; for ``"l1l2"`` the flag is a non-zero sparse error.
    gamma : float
        Sparsity weight, mm: LDM and SDM-L1 flag a residual component beyond
        ``gamma / 2``, the soft threshold of SDM-L1+L2.

    Returns
    -------
    ndarray of shape (F, m), bool
    """
    if method == "l1l2":
        return np.any(outliers != 0, axis=2)
    return np.any(np.abs(residuals) > 0.5 * gamma, axis=2)


OBSERVING_COSINE = float(np.sqrt(0.5))
"""A plane observes the through-plane motion of another when the absolute cosine of the angle
between their normals is below this (45 degrees): at least 71 % of a displacement along the
other plane's normal then lies in its image plane."""


PHASE_MATCH = _CONVERGED
"""Largest phase residual of a track the tracker accepts, 0.35 rad (the tracker's own limit):
a track lost with a smaller one was dropped by the contrast floor (or left the image or the
plausible myocardium), not by a failed phase match."""


def slab_myocardium(
    ed_positions: np.ndarray,
    positions: np.ndarray,
    plane: np.ndarray,
    geometries: Sequence[PlaneGeometry],
    base: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """Fraction of each track's slab column that the fitted motion leaves below the base.

    The column is the segment of the slab (one slice thickness along the
    plane normal) through the fitted position's projection onto the plane;
    the base plane is carried by the track's own material displacement (the
    base descends at least as far as the material below it, so the fraction
    is not underestimated).  With a box slab profile the column's tag
    amplitude is this fraction of a full column's.

    Parameters
    ----------
    ed_positions : ndarray of shape (m, 3)
        ED positions of the tracks' material points, mm.
    positions : ndarray of shape (F, m, 3)
        Their fitted positions, mm.
    plane : ndarray of shape (m,), int
        Plane of each track, indexing ``geometries``.
    geometries : sequence of PlaneGeometry
        The study's planes.
    base : tuple of two ndarrays of shape (3,)
        A point of the ED base plane and its unit normal toward the base, mm.

    Returns
    -------
    ndarray of shape (F, m)
        In [0, 1]; 1 for a column wholly on the myocardium's side (every
        column of a plane parallel to the long axis below the base).
    """
    ed_positions, positions = np.asarray(ed_positions, float), np.asarray(positions, float)
    plane = np.asarray(plane)
    point, axis = (np.asarray(b, float) for b in base)
    if (positions.ndim != 3 or positions.shape[1:] != ed_positions.shape
            or ed_positions.shape != (len(plane), 3) or point.shape != (3,) or axis.shape != (3,)):
        raise InputError(f"slab_myocardium: need positions (F, m, 3), ed_positions (m, 3), plane "
                         f"(m,) and a base point and axis (3,), got {positions.shape}, "
                         f"{ed_positions.shape}, {plane.shape}, {point.shape}, {axis.shape}")
    normal = np.stack([g.normal for g in geometries])[plane]
    origin = np.stack([g.origin for g in geometries])[plane]
    half = 0.5 * np.array([g.thickness for g in geometries])[plane]
    cos = normal @ axis
    sign = np.where(cos < 0, -1.0, 1.0)
    height = (ed_positions - point) @ axis  # below the base: < 0
    offset = np.einsum("fmk,mk->fm", positions - origin, normal) * sign
    # the column's points o + s n, |s| <= half, lie below the carried base for s < edge
    edge = offset - height / np.maximum(np.abs(cos), 1e-12)
    edge = np.where(np.isnan(edge), np.inf, edge)  # an unknown position empties nothing
    return np.clip((edge + half) / (2 * half), 0.0, 1.0)


def explained_losses(
    ed_positions: np.ndarray,
    positions: np.ndarray,
    valid: np.ndarray,
    plane: np.ndarray,
    gross: np.ndarray,
    geometries: Sequence[PlaneGeometry],
    *,
    thresholds: QualityThresholds | None = None,
    base: tuple[np.ndarray, np.ndarray] | None = None,
    residual: np.ndarray | None = None,
) -> np.ndarray:
    """Lost tracks explained by the fitted motion carrying their material out of the slice.

    A tracked point follows the tag pattern of the material in its plane's
    slab; once the fit moves the point's material more than half the slice
    thickness along the plane normal, that material is no longer imaged and
    its track is lost for a physical reason.  The fitted position must lie
    beyond the slab by more than one pixel of the plane (the precision of a
    fitted position is about a pixel), and the fitted through-plane motion
    is trusted only where it is observed: in that frame, the tracks of the
    planes crossing this one (normals more than 45 degrees apart,
    :data:`OBSERVING_COSINE`) that lay in its slab at ED, i.e. the same
    material seen in-plane, must satisfy the rules of a good frame (at most
    ``thresholds.lost`` of them lost, at most ``thresholds.gross`` of the
    observed ones gross errors).  A study without crossing planes (SA-only)
    explains nothing: its through-plane motion is not observed.

    With the model's ``base`` plane and the tracks' phase ``residual``, a
    slab the base has entered empties instead of being refilled, and a track
    of it lost to the contrast floor (its phase search converged: residual
    below :data:`PHASE_MATCH`) is explained once its fitted material point
    lies beyond the slab's face (more than half the slice thickness from the
    plane, no pixel margin) and the fitted motion removed more than one pixel
    over the slice thickness of its column's myocardium since ED
    (:func:`slab_myocardium`): the partial volume of the base's exit, where the
    column's tag contrast falls with its myocardium (module docstring).

    Parameters
    ----------
    ed_positions : ndarray of shape (m, 3)
        ED positions of the tracks, mm.
    positions : ndarray of shape (F, m, 3)
        Fitted positions of the tracks' material points (the model's control
        points), mm: for a lost track, estimated from the other observations.
    valid, gross : ndarray of shape (F, m), bool
        Observed tracks; observations flagged as gross errors
        (:func:`gross_error_flags`).
    plane : ndarray of shape (m,), int
        Plane of each track, indexing ``geometries``.
    geometries : sequence of PlaneGeometry
        The study's planes (origin, normal and slice thickness, mm).
    thresholds : QualityThresholds, optional
        Limits of a good frame, applied to the crossing planes' tracks.
    base : tuple of two ndarrays of shape (3,), optional
        A point of the ED base plane and its unit normal toward the base, mm
        (the model's ``base_center`` and ``long_axis``); None: no slab is
        taken to empty.
    residual : ndarray of shape (F, m), optional
        Phase residuals of the tracks, rad (:attr:`ControlTracks.residual
        <sdm_logic.tagging.ControlTracks.residual>`); None: no loss is known
        to be a contrast loss, and no slab is taken to empty.

    Returns
    -------
    ndarray of shape (F, m), bool
        Lost tracks whose fitted position lies more than half the slice
        thickness plus one pixel from their plane, or, lost to the contrast
        floor, more than half the slice thickness in a slab the fitted motion
        emptied, in frames where their slab's through-plane motion is observed.
    """
    valid, gross, plane = np.asarray(valid, bool), np.asarray(gross, bool), np.asarray(plane)
    positions, ed_positions = np.asarray(positions, float), np.asarray(ed_positions, float)
    if positions.shape != (*valid.shape, 3) or ed_positions.shape != positions.shape[1:]:
        raise InputError(f"explained_losses: positions must be (F, m, 3) = {(*valid.shape, 3)} "
                         f"and ed_positions (m, 3), got {positions.shape} and {ed_positions.shape}")
    if residual is not None and np.shape(residual) != valid.shape:
        raise InputError(f"explained_losses: residual must be (F, m) = {valid.shape}, got "
                         f"{np.shape(residual)}")
    normal = np.stack([g.normal for g in geometries])
    origin = np.stack([g.origin for g in geometries])
    half = 0.5 * np.array([g.thickness for g in geometries])
    pixel = np.array([np.max(g.spacing) for g in geometries])
    offset = np.abs(np.nan_to_num(
        np.einsum("fmk,mk->fm", positions - origin[plane], normal[plane])))
    out = offset > half[plane] + pixel[plane]
    if base is not None and residual is not None:
        filled = slab_myocardium(ed_positions, positions, plane, geometries, base)
        at_ed = slab_myocardium(ed_positions, ed_positions[None], plane, geometries, base)
        emptied = at_ed - filled > pixel[plane] / (2 * half[plane])
        out |= emptied & (offset > half[plane]) & (np.asarray(residual) < PHASE_MATCH)
    out &= ~valid
    crossing = np.abs(normal @ normal.T) < OBSERVING_COSINE
    lim = thresholds or QualityThresholds()
    for p in np.unique(plane[out.any(axis=0)]):
        seen = crossing[p, plane] & (np.abs(geometries[p].distance(ed_positions)) <= half[p])
        out[:, plane == p] &= _good_frames(valid[:, seen], gross[:, seen], lim)[:, None]
    return out


def _good_frames(valid: np.ndarray, gross: np.ndarray, lim: QualityThresholds) -> np.ndarray:
    """(F,) frames where tracks (F, s) pass the lost and gross-error rules (False if s = 0)."""
    if valid.shape[1] == 0:
        return np.zeros(len(valid), bool)
    seen = valid.sum(axis=1)
    lost = 1 - seen / valid.shape[1]
    frac = (gross & valid).sum(axis=1) / np.maximum(seen, 1)
    return (seen > 0) & (lost <= lim.lost) & (frac <= lim.gross)


def _plane_figures(valid, plane, gross, residual, explained, planes):
    """Per frame and plane: lost, explained lost, gross-error fraction, median residual, (F, P)."""
    F = valid.shape[0]
    lost, expl = np.zeros((F, len(planes))), np.zeros((F, len(planes)))
    frac = np.full((F, len(planes)), np.nan)
    med = np.full((F, len(planes)), np.nan)
    for p, idx in enumerate(planes):
        v, g = valid[:, plane == idx], gross[:, plane == idx]
        seen = v.sum(axis=1)
        lost[:, p] = 1 - seen / v.shape[1]
        expl[:, p] = explained[:, plane == idx].mean(axis=1)
        np.divide((g & v).sum(axis=1), seen, out=frac[:, p], where=seen > 0)
        if residual is not None:
            r = np.where(v, residual[:, plane == idx], np.nan)
            has = seen > 0
            med[has, p] = np.nanmedian(r[has], axis=1)
    return lost, expl, frac, med


def _frame_ranges(frames: np.ndarray) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    runs, start = [], frames[0]
    for a, b in zip(frames, np.r_[frames[1:], -1], strict=True):
        if b != a + 1:
            runs.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(runs)


def _frame_reasons(names, figure, limit, what, unit) -> tuple[list[str], np.ndarray]:
    """Reasons and the (F,) mask of frames where any plane's ``figure`` (F, P) exceeds ``limit``."""
    over = np.nan_to_num(figure, nan=-np.inf) > limit
    reasons = []
    for p, name in enumerate(names):
        frames = np.flatnonzero(over[:, p])
        if frames.size:
            worst = frames[np.argmax(figure[frames, p])]
            reasons.append(
                f"{name}: {what} above {unit(limit)} in frame{'s' if frames.size > 1 else ''} "
                f"{_frame_ranges(frames)} (worst {unit(figure[worst, p])} in frame {worst})"
            )
    return reasons, over.any(axis=1)


def _percent(x: float) -> str:
    return f"{100 * x:.0f} %"


def _radians(x: float) -> str:
    return f"{x:.2f} rad"


def _check(valid, plane, gross, residual, plane_names, explained) -> None:
    if valid.ndim != 2 or gross.shape != valid.shape or plane.shape != valid.shape[1:]:
        raise InputError(
            f"assess: valid and gross must be (F, m) and plane (m,), got {valid.shape}, "
            f"{gross.shape} and {plane.shape}"
        )
    if explained.shape != valid.shape:
        raise InputError(f"assess: explained must be (F, m) = {valid.shape}, got "
                         f"{explained.shape}")
    if residual is not None and residual.shape != valid.shape:
        raise InputError(f"assess: residual must be (F, m) = {valid.shape}, got {residual.shape}")
    if valid.shape[1] == 0 or plane.min() < 0 or plane.max() >= len(plane_names):
        raise InputError("assess: need at least one track and plane indices into plane_names")


def assess(
    valid: np.ndarray,
    plane: np.ndarray,
    gross: np.ndarray,
    residual: np.ndarray | None,
    *,
    converged: bool,
    iterations: int,
    plane_names: list[str],
    thresholds: QualityThresholds | None = None,
    explained: np.ndarray | None = None,
    coverage: SACoverage | None = None,
) -> QualityReport:
    """Quality verdict of an analysis from its tracks and its fit.

    Parameters
    ----------
    valid : ndarray of shape (F, m), bool
        Observed (True) or lost, per frame and control track used by the model.
    plane : ndarray of shape (m,), int
        Plane of each track, indexing ``plane_names``.
    gross : ndarray of shape (F, m), bool
        Observations flagged as gross errors (:func:`gross_error_flags`).
    residual : ndarray of shape (F, m) or None
        Phase residuals of the tracks, rad.
    converged : bool
        Whether the solver converged.
    iterations : int
        Solver iterations run.
    plane_names : list of str
        Names of the study's planes.
    thresholds : QualityThresholds, optional
        Defaults documented in the module docstring.
    explained : ndarray of shape (F, m), bool, optional
        Lost tracks explained by through-plane motion out of their slice
        (:func:`explained_losses`): reported, not counted as lost.  None:
        no loss is explained.
    coverage : SACoverage, optional
        The tracked SA slices' coverage of the model (:func:`sa_coverage`):
        more than ``thresholds.extrapolated`` of the model beyond them makes a study
        that did not fail questionable.  None: not assessed.

    Returns
    -------
    QualityReport
    """
    valid, plane, gross = np.asarray(valid, bool), np.asarray(plane), np.asarray(gross, bool)
    residual = None if residual is None else np.asarray(residual, float)
    explained = np.zeros_like(valid) if explained is None else np.asarray(explained, bool)
    _check(valid, plane, gross, residual, plane_names, explained)
    explained = explained & ~valid
    lim = thresholds or QualityThresholds()
    idx = np.unique(plane)
    names = [plane_names[i] for i in idx]
    lost, expl, frac, med = _plane_figures(valid, plane, gross, residual, explained, idx)
    lost_what = "tracks lost" + (" (not explained by through-plane motion)"
                                 if explained.any() else "")
    reasons, bad = [], np.zeros(len(valid), bool)
    for figure, limit, what, unit in (
        (lost - expl, lim.lost, lost_what, _percent),
        (frac, lim.gross, "observations flagged as gross errors", _percent),
        (med, lim.residual, "median phase residual", _radians),
    ):
        more, over = _frame_reasons(names, figure, limit, what, unit)
        reasons += more
        bad |= over
    after = valid[1:]
    overall_lost = float(1 - after.mean()) if after.size else 0.0
    overall_explained = float(explained[1:].mean()) if after.size else 0.0
    overall_gross = float((gross[1:] & after).sum() / max(after.sum(), 1))
    failed = _failed_reasons(converged, iterations, overall_lost - overall_explained,
                             overall_gross, bad, lim)
    uncovered = _coverage_reasons(coverage, lim.extrapolated)
    reasons = uncovered + reasons
    verdict: Verdict = ("failed" if failed else "questionable" if bad.any() or uncovered
                        else "good")
    reasons += _explained_reasons(names, lost, expl, explained, plane, idx, lim.lost)
    return QualityReport(
        verdict, failed + reasons, names, lost, expl, frac, med, bad, bool(converged),
        int(iterations), overall_lost, overall_explained, overall_gross, lim, coverage,
    )


def _explained_reasons(names, lost, expl, explained, plane, planes, limit) -> list[str]:
    """One line per plane whose explained losses kept frames from being questionable."""
    out = []
    for p, (name, idx) in enumerate(zip(names, planes, strict=True)):
        frames = np.flatnonzero((lost[:, p] > limit) & (lost[:, p] - expl[:, p] <= limit))
        if frames.size:
            worst = frames[np.argmax(expl[frames, p])]
            out.append(
                f"{name}: {explained[frames][:, plane == idx].sum()} lost tracks in "
                f"frame{'s' if frames.size > 1 else ''} {_frame_ranges(frames)} explained by "
                "through-plane motion out of the slice, not counted as lost (up to "
                f"{_percent(expl[worst, p])} of the plane's tracks, in frame {worst})"
            )
    return out


def _failed_reasons(converged, iterations, overall_lost, overall_gross, bad, lim) -> list[str]:
    """The reasons for a failed verdict (empty when it did not fail).

    ``overall_lost`` counts the lost observations not explained by through-plane motion.
    """
    out = []
    if not converged:
        out.append(f"solver did not converge ({iterations} iterations): the motion is not a "
                   "minimum of the model energy")
    n_after = len(bad) - 1
    limit = _percent(lim.failed_fraction)
    if overall_lost > lim.failed_fraction:
        out.append(f"{_percent(overall_lost)} of all observations after ED are lost "
                   f"(limit {limit})")
    if overall_gross > lim.failed_fraction:
        out.append(f"{_percent(overall_gross)} of the observations after ED are gross errors "
                   f"(limit {limit})")
    if n_after > 0 and bad[1:].sum() > lim.failed_fraction * n_after:
        out.append(f"{bad[1:].sum()} of the {n_after} frames after ED are questionable "
                   f"(limit {limit})")
    return out
