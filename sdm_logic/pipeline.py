"""End-to-end analysis: cine study -> tag tracks -> meshless model -> motion -> strain.

Every arrow of the data flow in ``docs/architecture.md`` is one call here; the
parameters travel in one :class:`SDMParameters`.  The sparse deformable model
is factorized once per study and serves every frame (and every method, in
:func:`compare_methods`).  This module only computes: the VTK datasets and
files of a result are built by :mod:`sdm_logic.results`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np

from ._checks import check_choice, check_dense_spacing, check_nonnegative, check_positive
from .crossing import material_targets
from .errors import CancelledError, InputError, ParameterError
from .imageio import CineStudy
from .model import MeshlessModel, build_model
from .quality import QualityReport, assess, explained_losses, gross_error_flags, sa_coverage
from .solver import METHODS, Fit, Method, SparseDeformableModel
from .solver.multifrontal import limited_blas
from .strain import Strain, StrainCurves, compute, curves
from .tagging import (
    ControlTracks,
    TagOptions,
    TagSpec,
    TrackingOptions,
    study_lattices,
    track_study,
)

__all__ = [
    "SDMParameters",
    "AnalysisResult",
    "Progress",
    "analyze",
    "compare_methods",
    "control_observations",
]

Progress = Callable[[float, str], "bool | None"]
"""Progress callback ``progress(fraction in [0, 1], message)``; returning False cancels."""


@dataclass(frozen=True)
class SDMParameters:
    """All parameters of an analysis, with their defaults.

    Attributes
    ----------
    method : {"ldm", "l1", "l1l2"}, default "l1l2"
        Eq. 3, 4 or 5 of the paper.
    lam : float, default 10.0
        Stiffness weight ``lambda`` of the external energy, dimensionless: the
        affine transforms act on coordinates normalized by the model's RMS
        radius and the neighbor weights are relative to its median edge, so
        ``||K T||^2`` and ``||D_c T - V'_c||^2`` are both mm^2 and a study in
        other units (every length x10) gets the same fit, scaled.  The paper
        gives no value; 10 is measured on the phantom
        (``benchmarks/bench_accuracy.py``): at 1 the internal energy smooths the
        transmural gradient away (radial strain) and SDM-L1+L2 takes true
        thickening for outliers, above ~30 the fit follows tracking noise and
        LDM's missing-data iterations slow.
    gamma : float or None, default None
        Sparsity weight of Eq. 5, mm; None = one tenth of the median neighbor
        distance of the model (paper, Sec. 3.1).
    group : bool, default False
        Reject a control point's error as a whole (group sparsity).
    neighbors : int, default 12
        k of the symmetrized k-NN neighbor graph of the model.
    spacing : float or None, default None
        Model point spacing, mm; None = chosen from the image resolution.
    reference_frame : int, default 0
        Frame of the reference configuration for strain (end-diastole).
    dense_spacing : float, "auto" or None, default "auto"
        Grid step of the dense HARP pixel tracks added as two-direction control
        observations, mm (``track_plane``'s ``dense_spacing``); ``"auto"`` = 3/7
        of each plane's detected tag spacing
        (:data:`~sdm_logic.tagging.tracking.DENSE_STEP_TAGS`), rounded to whole
        pixels; None = tag intersections and tag lines only.  A mouse wall is
        ~1 mm thick: the tag points alone under-sample the transmural gradient
        and radial strain comes out about half the truth; measured on the
        phantom (``benchmarks/bench_accuracy.py``), 0.3 mm (3/7 of its 0.7 mm
        tags, 3 pixels) recovers it (peak Err error -0.03 against -0.21) at a
        lower mean deformation error, 0.4 mm does not.  Tags are laid about as
        far apart as the wall is thick, so a step in tag spacings samples the
        wall alike at any heart size.
    tags : TagOptions or mapping of str to TagOptions, optional
        What is known of the tags (spacing mm, angles deg, grid or stripes), for
        every plane or by plane name (``"LA2"``) or kind (``"SA"``, ``"LA"``);
        None: detected per plane from the ED spectrum
        (:mod:`sdm_logic.tagging.geometry`).
    tracking : TrackingOptions
        How the tags are tracked in every plane
        (:class:`~sdm_logic.tagging.TrackingOptions`); a dict of its fields is
        converted (:meth:`~sdm_logic.tagging.TrackingOptions.from_dict`, e.g.
        the ``tracking`` entry of ``summary.json``).
    """

    method: Method = "l1l2"
    lam: float = 10.0
    gamma: float | None = None
    group: bool = False
    neighbors: int = 12
    spacing: float | None = None
    reference_frame: int = 0
    dense_spacing: float | Literal["auto"] | None = "auto"
    tags: TagSpec = None
    tracking: TrackingOptions = field(default_factory=TrackingOptions)

    def __post_init__(self) -> None:
        check_choice(self.method, METHODS, "method")
        check_positive(self.lam, "lam")
        check_nonnegative(self.gamma, "gamma", unit="mm", optional=True)
        check_positive(self.spacing, "spacing", unit="mm", optional=True)
        check_dense_spacing(self.dense_spacing)
        if not isinstance(self.tracking, TrackingOptions):
            object.__setattr__(self, "tracking", TrackingOptions.from_dict(self.tracking))
        if not (self.tags is None or isinstance(self.tags, TagOptions) or (
            isinstance(self.tags, dict) and all(isinstance(v, TagOptions)
                                                for v in self.tags.values())
        )):
            raise ParameterError(
                "tags must be None, a TagOptions or a dict of plane name/kind to TagOptions"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view for ``summary.json``."""
        return asdict(self)


@dataclass
class AnalysisResult:
    """Everything an analysis produced.

    Attributes
    ----------
    study : CineStudy
        The input.
    params : SDMParameters
        Parameters used.
    tracks : ControlTracks
        All tracked control points (including those not used).
    used : ndarray of shape (m_all,), bool
        Tracks that entered the model (valid at end-diastole).
    model : MeshlessModel
        The ED meshless model; ``model.control_idx`` are the used tracks.
    fit : Fit
        Solver result: ``positions`` (F, n, 3) mm, ``outliers`` (F, m, k) mm.
    strain : Strain
        Strain of every model point in every frame.
    curves : StrainCurves
        Global, mid-ventricular and per-segment curves with peaks.
    timings : dict of str to float
        Seconds per stage.
    notes : list of str
        Caveats of this analysis (e.g. no long-axis planes).
    tag_geometry : dict of str to dict
        Per plane name, the tags tracked (``TagLattice.describe``: pattern,
        spacings mm, angles deg in the image and normals in LPS, peak ratios).
    quality : QualityReport
        Verdict on the reliability of the analysis (computed on first access,
        :func:`sdm_logic.quality.assess`).
    """

    study: CineStudy
    params: SDMParameters
    tracks: ControlTracks
    used: np.ndarray
    model: MeshlessModel
    fit: Fit
    strain: Strain
    curves: StrainCurves
    timings: dict[str, float]
    notes: list[str]
    tag_geometry: dict[str, dict] = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        """Model point positions per frame, (F, n, 3), mm."""
        return self.fit.positions

    @property
    def frame_times(self) -> np.ndarray:
        """Frame times, (F,), s."""
        return self.study.frame_times

    def outlier_magnitude(self) -> np.ndarray:
        """Norm of each used control point's sparse error per frame, (F, m), mm."""
        return np.linalg.norm(self.fit.outliers, axis=2)

    def gross_errors(self) -> np.ndarray:
        """Number of control points with a non-zero sparse error, per frame, (F,)."""
        return (self.outlier_magnitude() > 0).sum(axis=1)

    @cached_property
    def quality(self) -> QualityReport:
        """Quality verdict: lost tracks, gross errors, phase residuals, solver convergence.

        Lost tracks whose material the fit moved out of their slice (out of a
        slab the base has entered: beyond its face), where the crossing planes
        observe that motion, are explained, not counted
        (:func:`sdm_logic.quality.explained_losses`); a model mostly beyond its
        tracked SA slices is questionable (:func:`sdm_logic.quality.sa_coverage`).
        """
        fit, tracks, used, ctrl = self.fit, self.tracks, self.used, self.model.control_idx
        gamma = fit.gamma if np.isfinite(fit.gamma) else 0.1 * self.model.graph.median_distance
        residual = None if tracks.residual is None else tracks.residual[:, used]
        valid, plane = tracks.valid[:, used], tracks.plane[used]
        gross = gross_error_flags(fit.outliers, fit.residuals, fit.method, gamma)
        explained = explained_losses(
            self.model.points[ctrl], fit.positions[:, ctrl], valid, plane, gross,
            [p.geometry for p in self.study.planes],
            base=(self.model.base_center, self.model.long_axis), residual=residual,
        )
        sa = [n for n, p in enumerate(self.study.planes) if p.kind == "SA"]
        coverage = sa_coverage(self.model.points, [self.study.planes[n].geometry for n in sa],
                               np.isin(sa, plane))
        return assess(
            valid,
            plane,
            gross,
            residual,
            converged=fit.converged,
            iterations=fit.n_iter,
            plane_names=[p.name or f"plane {n}" for n, p in enumerate(self.study.planes)],
            explained=explained,
            coverage=coverage,
        )


def _report(progress: Progress | None, fraction: float, message: str) -> None:
    if progress is not None and progress(float(fraction), message) is False:
        raise CancelledError(f"analysis cancelled at: {message}")


def _stage(progress: Progress | None, lo: float, hi: float, message: str):
    """``progress`` over ``[lo, hi]`` as a ``callback(fraction of the stage)``, or None."""
    if progress is None:
        return None
    return lambda done: _report(progress, lo + (hi - lo) * done, message)


def control_observations(
    study: CineStudy, tracks: ControlTracks
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Observation bases of the tracks, and which tracks to use.

    With long-axis planes the in-plane bases of the tracker are used as they
    are.  Without them the through-plane (longitudinal) motion is unobserved;
    it is then *inferred* as zero through-plane displacement of every SA
    control point (the basis gains the plane normal), and a note says so.

    Returns
    -------
    basis : ndarray of shape (m_all, 3, k)
    used : ndarray of shape (m_all,), bool
        Tracks valid at end-diastole.
    notes : list of str
    """
    used = tracks.valid[0].copy()
    basis = tracks.basis
    notes: list[str] = []
    if not study.la_planes:
        normals = np.stack([study.planes[p].geometry.normal for p in tracks.plane])
        basis = np.concatenate([basis, normals[:, :, None]], axis=2)
        notes.append(
            "no long-axis planes: through-plane motion is not observed and is inferred as "
            "zero through-plane displacement of the SA control points; Ell, Erl and Ecl "
            "are not measured"
        )
    return basis, used, notes


def _check_study(study: CineStudy) -> None:
    if not isinstance(study, CineStudy):
        raise InputError(f"study must be a CineStudy, got {type(study).__name__}")
    if not study.sa_planes:
        raise InputError(f"study {study.name}: needs short-axis planes")
    missing = [p.name for p in study.planes if p.labels is None]
    if missing:
        raise InputError(f"study {study.name}: planes {missing} have no ED label map")


def _drop_off_model(used: np.ndarray, dropped: np.ndarray) -> list[str]:
    """Unmark (in place) the used tracks the model left out; a note when there are any."""
    if not dropped.any():
        return []
    used[np.flatnonzero(used)[dropped]] = False
    return [
        f"{dropped.sum()} of {len(dropped)} tracked points lie beyond the model's myocardium "
        "(more than two model spacings from the fitted wall and the labeled myocardium) and "
        "were dropped"
    ]


def _prepare(
    study: CineStudy, params: SDMParameters, progress: Progress | None, timings: dict
) -> tuple[ControlTracks, np.ndarray, np.ndarray, MeshlessModel, list[str], dict]:
    _check_study(study)
    _report(progress, 0.0, "tracking tags")
    t0 = time.perf_counter()
    lattices = study_lattices(study, params.tags)
    planes = {p.name: p for p in study.planes}
    geometry = {
        name: lat.describe(planes[name].geometry.spacing, planes[name].geometry.basis)
        for name, lat in lattices.items()
    }

    def tracking_progress(fraction: float, message: str):
        return None if progress is None else progress(0.45 * fraction, message)

    tracks = track_study(
        study, options=params.tracking, lattices=lattices, dense_spacing=params.dense_spacing,
        progress=tracking_progress,
    )
    timings["tracking"] = time.perf_counter() - t0
    basis, used, notes = control_observations(study, tracks)
    tracked = {study.planes[n].name for n in np.unique(tracks.plane)}
    small = [p.name for p in study.planes if p.labels is not None and p.name not in tracked
             and (p.labels == study.myocardium_label).any()]
    if small:
        notes.append(f"planes {small}: too little myocardium to show tags (apical cap or a "
                     "grazing slice); not tracked")
    _report(progress, 0.5, "building the meshless model")
    t0 = time.perf_counter()
    model = build_model(
        study,
        control_points=tracks.ed_positions[used],
        spacing=params.spacing,
        neighbors=params.neighbors,
        progress=_stage(progress, 0.5, 0.6, "building the meshless model"),
    )
    timings["model"] = time.perf_counter() - t0
    notes += _drop_off_model(used, model.dropped_controls)
    return tracks, basis, used, model, notes, geometry


def _fit(
    sdm: SparseDeformableModel,
    system,
    study: CineStudy,
    model: MeshlessModel,
    tracks: ControlTracks,
    used: np.ndarray,
    params: SDMParameters,
) -> Fit:
    """The method's fit; with long-axis planes (through-plane motion observed) a second
    one to the observations moved from the tag-line crossings to the ED points
    (:mod:`sdm_logic.crossing`), started from the first."""
    valid = tracks.valid[:, used]
    targets = np.where(valid[:, :, None], tracks.positions[:, used], np.nan)

    def fit(observed: np.ndarray, start: Fit | None = None) -> Fit:
        return sdm.fit(model.control_idx, observed, method=params.method, lam=params.lam,
                       gamma=params.gamma, group=params.group, valid=valid, system=system,
                       start=start)

    first = fit(targets)
    if not study.la_planes:
        return first
    geometries = [p.geometry for p in study.planes]
    moved = material_targets(geometries, tracks.plane[used], model, targets, first.positions)
    return fit(moved, start=first)


def compare_methods(
    study: CineStudy,
    params: SDMParameters | None = None,
    *,
    methods: tuple[str, ...] = METHODS,
    progress: Progress | None = None,
) -> dict[str, AnalysisResult]:
    """Analyze one study with several methods sharing tracks, model and factorization.

    Returns
    -------
    dict of method name to AnalysisResult
    """
    params = params or SDMParameters()
    # one BLAS thread for the whole analysis: busy-waiting BLAS threads slowed the CPD surface
    # fit 5x under load, and the results do not depend on the caller's thread settings
    with limited_blas():
        return _compare_methods(study, params, methods, progress)


def _compare_methods(
    study: CineStudy, params: SDMParameters, methods: tuple[str, ...], progress: Progress | None
) -> dict[str, AnalysisResult]:
    timings: dict[str, float] = {}
    tracks, basis, used, model, notes, geometry = _prepare(study, params, progress, timings)
    factorizing = "factorizing the sparse deformable model"
    _report(progress, 0.6, factorizing)
    t0 = time.perf_counter()
    sdm = SparseDeformableModel(model.points, graph=model.graph)
    system = sdm.system(model.control_idx, lam=params.lam, basis=basis[used],
                        progress=_stage(progress, 0.6, 0.65, factorizing))
    timings["factorization"] = time.perf_counter() - t0
    results = {}
    for k, method in enumerate(methods):
        _report(progress, 0.65 + 0.3 * k / len(methods), f"deforming the model ({method})")
        p = replace(params, method=method)
        t0 = time.perf_counter()
        fit = _fit(sdm, system, study, model, tracks, used, p)
        t_fit = time.perf_counter() - t0
        t0 = time.perf_counter()
        strain = compute(
            model, fit.positions, reference=p.reference_frame, rv_insertion=study.rv_insertion
        )
        crv = curves(strain, frame_times=study.frame_times)
        t_strain = time.perf_counter() - t0
        results[method] = AnalysisResult(
            study, p, tracks, used, model, fit, strain, crv,
            {**timings, "motion": t_fit, "strain": t_strain}, list(notes), geometry,
        )
    _report(progress, 1.0, "done")
    return results


def analyze(
    study: CineStudy, params: SDMParameters | None = None, *, progress: Progress | None = None
) -> AnalysisResult:
    """Full analysis of one cine study.

    Parameters
    ----------
    study : CineStudy
        SA planes (and optional LA planes) with ED label maps.
    params : SDMParameters, optional
        Defaults: SDM-L1+L2, ``lam = 10``, default ``gamma``.
    progress : callable, optional
        ``progress(fraction, message)``; returning False cancels the analysis
        (:class:`~sdm_logic.errors.CancelledError`).

    Returns
    -------
    AnalysisResult

    References
    ----------
    Yu et al., IPMI 2013, Sec. 2.3 (the system) and Sec. 3.2 (strain).
    """
    params = params or SDMParameters()
    return compare_methods(study, params, methods=(params.method,), progress=progress)[
        params.method
    ]
