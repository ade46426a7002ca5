"""The meshless LV model: :func:`build_model` and :class:`MeshlessModel`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import GeometryError, InputError, ParameterError
from ..graph import NeighborGraph, build_graph
from ..imageio import CineStudy
from .cloud import insert_controls, lattice_points, tetrahedra
from .contours import Contours, extract_contours
from .fit import fit_surfaces
from .template import LVTemplate

if TYPE_CHECKING:
    import pyvista as pv

__all__ = ["MeshlessModel", "build_model"]

MAX_POINTS = 50_000
"""Refuse clouds larger than this (the solver's normal matrix is 4n x 4n)."""

MAX_DROPPED = 0.05
"""Largest fraction of the control points that may lie beyond the model and be dropped."""


@dataclass
class MeshlessModel:
    """Meshless ED model of the LV myocardium.

    Attributes
    ----------
    points : ndarray of shape (n, 3)
        ED positions, mm LPS.
    control_idx : ndarray of shape (m,), int
        Rows of ``points`` holding the given control points, in their order.
    graph : NeighborGraph
        Symmetric neighbor graph of ``points``.
    cells : ndarray of shape (c, 4), int
        Tetrahedra covering the myocardium (VTK_TETRA, positive volume).
    endo, epi : pyvista.PolyData
        Fitted ED surfaces (triangles), cut at the base plane.
    apex : ndarray of shape (3,)
        Epicardial apex, mm.
    base_center : ndarray of shape (3,)
        Center of the base plane on the long axis, mm.
    long_axis : ndarray of shape (3,)
        Unit vector apex -> base.
    spacing : float
        Target point spacing, mm.
    contours : Contours
        The contour points the surfaces were fitted to.
    fit_info : dict
        Per CPD stage ``(sigma2 mm^2, iterations, converged)``.
    dropped_controls : ndarray of shape (m_given,), bool
        Given control points left out, beyond the model's myocardium (more
        than two spacings from the fitted wall and from every labeled
        myocardium pixel); ``control_idx`` holds the others.
    """

    points: np.ndarray
    control_idx: np.ndarray
    graph: NeighborGraph
    cells: np.ndarray
    endo: pv.PolyData
    epi: pv.PolyData
    apex: np.ndarray
    base_center: np.ndarray
    long_axis: np.ndarray
    spacing: float
    contours: Contours
    fit_info: dict = field(default_factory=dict)
    dropped_controls: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @property
    def n_points(self) -> int:
        """Number of model points."""
        return len(self.points)


def _apex(epi: pv.PolyData, base_center: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Where the long axis leaves the fitted epicardium at the apical end, mm."""
    length = float(np.ptp(np.asarray(epi.points) @ axis))
    hits, _ = epi.ray_trace(base_center, base_center - 2 * length * axis)
    if len(hits) == 0:
        raise GeometryError(
            "the fitted epicardium does not close the apex (the long axis does not cross it); "
            "check the labels of the apical slices and long-axis planes"
        )
    return hits[np.argmin(hits @ axis)]


def build_model(
    study_or_contours: CineStudy | Contours,
    control_points: np.ndarray | None = None,
    spacing: float | None = None,
    *,
    neighbors: int = 12,
    inset: float = 0.35,
    smooth: float = 0.7,
    beta: float = 1.2,
    lam: float = 2.0,
    w: float = 0.01,
    rank: int = 120,
    seed: int = 0,
    template: LVTemplate | None = None,
    progress: Callable[[float], None] | None = None,
) -> MeshlessModel:
    """Build the meshless ED model of the LV from sparse contours.

    Parameters
    ----------
    study_or_contours : CineStudy or Contours
        A study with ED label maps (contours are extracted with
        :func:`extract_contours`) or contour points.
    control_points : ndarray of shape (m, 3), optional
        ED control points (e.g. ``ControlTracks.ed_positions``) inserted as
        model points, mm LPS.  Up to :data:`MAX_DROPPED` of them may lie
        beyond the model's myocardium: they are left out
        (``MeshlessModel.dropped_controls``).
    spacing : float, optional
        Target point spacing, mm; default 2.5 in-plane pixels.
    neighbors : int, default 12
        ``k`` of the neighbor graph.
    inset : float, default 0.35
        Lattice points keep ``inset * spacing`` from the fitted surfaces and the base.
    smooth : float, default 0.7
        Label smoothing before contouring, pixels (study input only).
    beta : float, default 1.2
        Non-rigid CPD kernel width, in units of the epicardial radius.
    lam : float, default 2
        Non-rigid CPD smoothness weight (dimensionless).
    w : float, default 0.01
        CPD outlier weight.
    rank : int, default 120
        Rank of the low-rank CPD kernel.
    seed : int, default 0
        Seed of the randomized kernel eigendecomposition.
    template : LVTemplate, optional
        Template shape; default :class:`LVTemplate()`.
    progress : callable, optional
        ``progress(fraction)`` during the surface fit, the long step (after every
        non-rigid CPD iteration), and after each later step; an exception it
        raises (a cancellation) aborts the build.

    Returns
    -------
    MeshlessModel

    Raises
    ------
    InputError
        Unusable labels (see :func:`extract_contours`) or control points.
    GeometryError
        Labels off their image grid, apex/base undecidable, more than
        :data:`MAX_DROPPED` of the control points off the model.
    ParameterError
        Non-positive spacing or a cloud over ``MAX_POINTS`` points.
    """
    if isinstance(study_or_contours, CineStudy):
        contours = extract_contours(study_or_contours, smooth=smooth)
    elif isinstance(study_or_contours, Contours):
        contours = study_or_contours
    else:
        raise InputError(
            "study_or_contours must be a CineStudy with ED labels or a Contours, got "
            f"{type(study_or_contours).__name__}"
        )
    if spacing is None:
        spacing = 2.5 * contours.pixel_spacing
    if not spacing > 0:
        raise ParameterError(f"spacing must be positive (mm), got {spacing}")
    box = float(np.prod(np.ptp(contours.epi, axis=0)))  # ~4x the wall volume
    if box / spacing**3 > 4 * MAX_POINTS:
        raise ParameterError(
            f"spacing {spacing:.3g} mm would give about {box / spacing**3 / 4:.0f} points "
            f"(> {MAX_POINTS}); use a larger spacing"
        )
    if not 0 <= inset < 1:
        raise ParameterError(f"inset must be in [0, 1) (fraction of the spacing), got {inset}")
    fit = fit_surfaces(
        contours,
        template=template or LVTemplate(),
        beta=beta,
        lam=lam,
        w=w,
        rank=rank,
        seed=seed,
        data_spacing=2 * contours.pixel_spacing,
        progress=None if progress is None else lambda f: progress(0.9 * f),
    )
    step = progress or (lambda fraction: None)

    def seen(points: np.ndarray) -> np.ndarray:
        return contours.labeled_myocardium(points, reach=spacing)

    lattice = lattice_points(fit, spacing, inset, max_points=MAX_POINTS, seen=seen)
    step(0.92)
    if len(lattice) < 2 * neighbors:
        raise ParameterError(
            f"spacing {spacing:.3g} mm leaves only {len(lattice)} points in the wall; "
            "use a smaller spacing"
        )
    points, control_idx, dropped = insert_controls(
        lattice, control_points, spacing, max_dropped=MAX_DROPPED
    )
    step(0.94)
    graph = build_graph(points, neighbors=neighbors)
    step(0.96)
    cells = tetrahedra(points, fit, spacing, seen=seen)
    base_center = fit.origin + fit.t_base * fit.axis
    endo = fit.endo.clip(normal=fit.axis, origin=base_center, invert=True)
    epi = fit.epi.clip(normal=fit.axis, origin=base_center, invert=True)
    apex = _apex(epi, base_center, fit.axis)
    return MeshlessModel(
        points=points,
        control_idx=control_idx,
        graph=graph,
        cells=cells,
        endo=endo,
        epi=epi,
        apex=apex,
        base_center=base_center,
        long_axis=fit.axis.copy(),
        spacing=float(spacing),
        contours=contours,
        fit_info=fit.stages,
        dropped_controls=dropped,
    )
