"""Register the LV template to sparse contour points (coarse to fine CPD).

1. *Moments*: the long axis comes with the contours (SA plane normals, sign from
   the apical cap); the axis line passes through the centroid of the
   epicardial points, the apex is the most apical epicardial point, the base
   the most basal contour point, the radius a high percentile of the
   epicardial distances from the axis.  The template is mapped onto that box.
2. *Rigid* CPD with scale, 3. *affine* CPD (both on a coarser template and
   thinner data), 4. *non-rigid* CPD with a Gaussian kernel (width ``beta``
   times the epicardial radius, low-rank kernel).  The composed transformation
   is applied to finer template surfaces for the output.

Slices that stop short of the apex leave the apical template unobserved: it is
placed by the template's profile through the most apical ring (see
:func:`_apical_extent`), left out of the mixture (equally weighted mixture
components would otherwise be pulled into the data, folding the surface onto
the slice rings) and carried by the registration.  The non-rigid displacement
of points other than the mixture centroids is the kernel-weighted mean of the
centroids' displacements: the Gaussian-kernel expansion itself, solved with
the small regularization of a converged fit, oscillates away from its centers.

Endo- and epicardium are registered jointly: one transformation moves both
template surfaces, and labels restrict endocardial template points to
endocardial contour points (and epi to epi).  A kernel wider than the wall
moves the two surfaces coherently, so they do not cross.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..cpd import CPDResult, register_affine, register_nonrigid, register_rigid
from .contours import Contours
from .template import LVTemplate

if TYPE_CHECKING:
    import pyvista as pv

__all__ = ["SurfaceFit", "fit_surfaces", "cardiac_frame_basis"]


@dataclass
class SurfaceFit:
    """Template surfaces fitted to contour points.

    Attributes
    ----------
    endo, epi : pyvista.PolyData
        Fitted surfaces, extending above the base plane (uncut).
    origin : ndarray of shape (3,)
        A point on the long axis (centroid of the epicardial points), mm.
    axis : ndarray of shape (3,)
        Unit long axis apex -> base.
    t_base : float
        Position of the base plane along ``axis`` (``x @ axis``), mm.
    radius : float
        Estimated epicardial radius, mm.
    stages : dict
        ``{"rigid"|"affine"|"nonrigid": (sigma2 mm^2, iterations, converged)}``.
    """

    endo: pv.PolyData
    epi: pv.PolyData
    origin: np.ndarray
    axis: np.ndarray
    t_base: float
    radius: float
    stages: dict


def cardiac_frame_basis(axis: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal basis ``(3, 3)`` whose third column is ``axis``."""
    axis = axis / np.linalg.norm(axis)
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = np.cross(helper, axis)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(axis, e1), axis])


def _thin(points: np.ndarray, cell: float) -> np.ndarray:
    """Keep one point per cube of side ``cell`` (the first in input order)."""
    keys = np.floor(points / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def fit_surfaces(
    contours: Contours,
    *,
    template: LVTemplate,
    beta: float,
    lam: float,
    w: float,
    rank: int,
    seed: int,
    data_spacing: float,
    fit_subdivisions: int = 3,
    out_subdivisions: int = 4,
    progress: Callable[[float], None] | None = None,
) -> SurfaceFit:
    """Fit the template's endo/epi surfaces to the contour points.

    Parameters
    ----------
    contours : Contours
    template : LVTemplate
    beta : float
        Kernel width of the non-rigid stage, in units of the epicardial radius.
    lam, w : float
        CPD smoothness weight and outlier weight.
    rank : int
        Rank of the low-rank kernel approximation.
    seed : int
        Seed of the randomized eigendecomposition.
    data_spacing : float
        Contour points are thinned to about one per cube of this side, mm.
    fit_subdivisions, out_subdivisions : int
        Template resolution during fitting and of the output surfaces.
    progress : callable, optional
        ``progress(fraction)`` after the rigid and affine stages and after every
        non-rigid iteration (the bulk of the work, fractions 0.05-1 of the
        iteration budget); an exception it raises aborts.

    Returns
    -------
    SurfaceFit
    """
    axis = contours.long_axis
    E = cardiac_frame_basis(axis)
    t_epi = contours.epi @ axis
    t_all = np.concatenate([contours.endo @ axis, t_epi])
    origin = contours.epi.mean(axis=0)
    origin = origin - (origin @ axis) * axis  # the axis line, parametrized by x @ axis
    radial = contours.epi - origin - np.outer(t_epi, axis)
    radius = float(np.percentile(np.linalg.norm(radial, axis=1), 90))
    t_base = float(t_all.max())
    t_apex, s_z = _apical_extent(
        template, np.linalg.norm(radial, axis=1), t_epi, t_base, radius, data_spacing
    )

    def init(p: np.ndarray) -> np.ndarray:
        """Template frame -> mm: radius and apex-base box of the data."""
        local = np.column_stack(
            [radius * p[:, 0], radius * p[:, 1], t_apex + s_z * (p[:, 2] - template.apex[2])]
        )
        return origin + local @ E.T

    def point_sets(subdivisions: int, spacing: float) -> dict:
        """Template points (moved by ``init``) and thinned data, labeled 0 endo / 1 epi.

        Template points more than ``spacing`` beyond the most apical data are left out.
        """
        endo_t, epi_t = template.surfaces(subdivisions, extended=False)
        x_endo, x_epi = _thin(contours.endo, spacing), _thin(contours.epi, spacing)
        Y = init(np.vstack([endo_t.points, epi_t.points]))
        observable = Y @ axis >= t_epi.min() - spacing
        return {
            "X": np.vstack([x_endo, x_epi]),
            "Y": Y[observable],
            "x_labels": np.repeat([0, 1], [len(x_endo), len(x_epi)]),
            "y_labels": np.repeat([0, 1], [endo_t.n_points, epi_t.n_points])[observable],
            "w": w,
        }

    # rigid and affine on a coarser template and data; their transforms apply to any points
    coarse = point_sets(fit_subdivisions - 1, data_spacing)
    report = progress or (lambda fraction: None)
    report(0.0)  # contours and coarse point sets ready
    rig = register_rigid(**coarse, scale=True, max_iter=30, tol=1e-5)
    report(0.02)
    aff = register_affine(**{**coarse, "Y": rig.moved}, max_iter=30, tol=1e-5)
    report(0.04)
    fine = point_sets(fit_subdivisions, data_spacing)
    fine["Y"] = aff.transform(rig.transform(fine["Y"]))
    iterations = 150
    non = register_nonrigid(
        **fine, beta=beta * radius, lam=lam, rank=rank, seed=seed, max_iter=iterations, tol=1e-5,
        callback=None if progress is None else lambda k: progress(0.05 + 0.95 * k / iterations),
    )
    stages = {name: _summary(r) for name, r in (("rigid", rig), ("affine", aff), ("nonrigid", non))}

    def warp(p: np.ndarray, label: int) -> np.ndarray:
        """Template points of one surface (0 endo, 1 epi) to mm, carried by that surface."""
        q = aff.transform(rig.transform(init(p)))
        own = fine["y_labels"] == label
        return q + _carried(fine["Y"][own], (non.moved - fine["Y"])[own], q)

    endo_f, epi_f = template.surfaces(out_subdivisions)
    endo_f.points = warp(np.asarray(endo_f.points), 0)
    epi_f.points = warp(np.asarray(epi_f.points), 1)
    return SurfaceFit(endo_f, epi_f, origin, axis, t_base, radius, stages)


def _apical_extent(
    template: LVTemplate,
    r_epi: np.ndarray,
    t_epi: np.ndarray,
    t_base: float,
    radius: float,
    band: float,
) -> tuple[float, float]:
    """Apex position along the axis and axial scale of the template's placement, mm.

    Parameters
    ----------
    template : LVTemplate
    r_epi, t_epi : ndarray of shape (Np,)
        Epicardial contour points: distance from the axis and position along it, mm.
    t_base : float
        Base plane along the axis, mm.
    radius : float
        Epicardial radius, mm.
    band : float
        The most apical points are those within ``band`` of the lowest, mm.

    Returns
    -------
    t_apex, s_z : float
        The template's apex goes to ``t_apex``, one template unit along the
        axis to ``s_z`` mm.

    Notes
    -----
    When the most apical points pass within a quarter radius of the axis (a
    long-axis profile, a small apical disc), the apex is there and the
    template spans it to the base.  Otherwise the slices stop short of the
    apex (a ring round its blood pool): the template's epicardial spheroid is
    placed so that its apical half has the median radius of those points at
    their level and its base plane is the data's; the axial scale is kept
    within 0.6 to 1.6 times ``radius`` (the template's proportions within 1.6).
    """
    t_low = float(t_epi.min())
    apical = t_epi <= t_low + band
    if r_epi[apical].min() < 0.25 * radius:
        return t_low, (t_base - t_low) / template.length
    a, c = template.epi_axes
    rho = min(float(np.median(r_epi[apical])) / (a * radius), 0.95)
    z_low = -c * np.sqrt(1 - rho**2)
    s_z = float(np.clip((t_base - t_low) / (template.base - z_low), 0.6 * radius, 1.6 * radius))
    return t_low - s_z * (z_low - template.apex[2]), s_z


def _carried(centers: np.ndarray, moves: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Displacements ``(k, 3)`` of points: Gaussian-weighted mean of the centers' ``moves``.

    The kernel width is the median distance of a center to its nearest other
    center; far from every center the nearest centers' displacement is kept.
    """
    h = float(np.median(cKDTree(centers).query(centers, k=2)[0][:, 1]))
    d2 = cdist(points, centers, "sqeuclidean")
    g = np.exp(-(d2 - d2.min(axis=1, keepdims=True)) / (2 * h**2))
    return (g @ moves) / g.sum(axis=1, keepdims=True)


def _summary(r: CPDResult) -> tuple[float, int, bool]:
    return float(r.sigma2), int(r.n_iter), bool(r.converged)
