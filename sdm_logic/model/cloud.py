"""Dense point cloud, control-point insertion and tetrahedra of the myocardium.

Points form a cubic lattice of side ``spacing`` aligned with the cardiac frame
(layers perpendicular to the long axis).  A lattice point is kept when it lies
inside the fitted wall by at least ``inset * spacing`` from both surfaces and
below the base plane by as much, a margin against surface errors that would
otherwise put boundary points outside the true wall.  It is also kept when a
labeled plane sees myocardium there (``seen``): the fitted surfaces interpolate
between sparse slices and may miss part of the wall a slice shows (a ring the
fit folds onto, an apical slice cutting the wall obliquely), and the labels are
the data.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ..errors import GeometryError, InputError, ParameterError
from .fit import SurfaceFit, cardiac_frame_basis

if TYPE_CHECKING:
    import pyvista as pv

__all__ = ["wall_depth", "lattice_points", "insert_controls", "tetrahedra"]


def _signed_distance(surface: pv.PolyData, points: np.ndarray) -> np.ndarray:
    """Signed distance to a surface, positive on the side its normals point to, mm.

    Distance to the tangent plane at the nearest vertex (a KD-tree query instead
    of an exact point-to-triangle search; its error grows with the squared
    vertex spacing over the curvature radius).  Measured against the exact
    distance on the phantom's fitted surfaces, within 0.3 mm of them: 99th
    percentile 0.01 mm, at most 0.05 mm (near the base, where the fit stretches
    the template most).
    """
    normals = surface.compute_normals(
        cell_normals=False, split_vertices=False, consistent_normals=False
    ).point_data["Normals"]
    vertices = np.asarray(surface.points, float)
    _, nearest = cKDTree(vertices).query(points)
    return np.einsum("ij,ij->i", np.asarray(points) - vertices[nearest], normals[nearest])


def wall_depth(fit: SurfaceFit, points: np.ndarray) -> np.ndarray:
    """Depth of points inside the fitted wall, mm; negative outside.

    Parameters
    ----------
    fit : SurfaceFit
    points : ndarray of shape (k, 3)

    Returns
    -------
    ndarray of shape (k,)
        ``min(distance beyond the endocardium, distance inside the epicardium,
        distance below the base plane)``.
    """
    d_endo = _signed_distance(fit.endo, points)  # > 0 in the wall (endo normals face the wall)
    d_epi = -_signed_distance(fit.epi, points)  # > 0 inside the epicardium
    d_base = fit.t_base - points @ fit.axis
    return np.minimum(np.minimum(d_endo, d_epi), d_base)


Seen = Callable[[np.ndarray], np.ndarray]
"""``seen(points (k, 3) mm) -> (k,) bool``: points in myocardium a labeled plane shows."""


def _kept(fit: SurfaceFit, pts: np.ndarray, depth: float, seen: Seen | None) -> np.ndarray:
    """Points at least ``depth`` inside the fitted wall, or seen as myocardium."""
    keep = wall_depth(fit, pts) >= depth
    if seen is not None:
        keep[~keep] = seen(pts[~keep])
    return keep


def lattice_points(
    fit: SurfaceFit,
    spacing: float,
    inset: float,
    *,
    max_points: int = 50_000,
    seen: Seen | None = None,
) -> np.ndarray:
    """Cubic-lattice points inside the fitted wall or seen as myocardium, (n, 3), mm.

    Parameters
    ----------
    fit : SurfaceFit
    spacing : float
        Lattice side, mm.
    inset : float
        Points keep ``inset * spacing`` from the fitted surfaces and the base.
    max_points : int, default 50000
    seen : callable, optional
        Points it accepts are kept wherever they lie below the base plane
        (two extra lattice layers below the fitted apex are searched).

    Raises
    ------
    ParameterError
        If the spacing would give more than ``max_points`` points.
    """
    E = cardiac_frame_basis(fit.axis)
    epi = np.asarray(fit.epi.points)
    t = epi @ fit.axis
    below = t <= fit.t_base
    rel = (epi[below] - fit.origin) @ E
    r_max = float(np.max(np.hypot(rel[:, 0], rel[:, 1])))
    c = np.arange(-np.ceil(r_max / spacing), np.ceil(r_max / spacing) + 1) * spacing
    t_top = fit.t_base - spacing / 2
    t_low = t[below].min() - (0 if seen is None else 2 * spacing)
    z = t_top - np.arange(int(np.ceil((t_top - t_low) / spacing)) + 1) * spacing
    gx, gy, gz = np.meshgrid(c, c, z, indexing="ij")
    local = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
    local = local[np.hypot(local[:, 0], local[:, 1]) <= r_max + spacing]
    pts = fit.origin + local @ E.T
    pts = _without_sheets(pts[_kept(fit, pts, inset * spacing, seen)], spacing)
    if len(pts) > max_points:
        raise ParameterError(
            f"spacing {spacing:.3g} mm gives {len(pts)} points (> {max_points}); "
            "use a larger spacing"
        )
    return pts


def _without_sheets(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Remove lattice points whose neighbors within two spacings all lie in one plane.

    A wall thinner than the lattice (where the fitted surfaces fold between
    sparse slices) leaves such one-layer sheets; they hold no volume, and no
    deformation gradient can be fitted on them.  Removal repeats until none is left.
    """
    while len(pts):
        tree = cKDTree(pts)
        pairs = tree.query_pairs(2 * spacing + 1e-9 * spacing, output_type="ndarray")
        d = (pts[pairs[:, 1]] - pts[pairs[:, 0]]) / spacing
        A = np.zeros((len(pts), 3, 3))
        outer = d[:, :, None] * d[:, None, :]
        np.add.at(A, pairs[:, 0], outer)
        np.add.at(A, pairs[:, 1], outer)
        flat = np.linalg.eigvalsh(A)[:, 0] <= 1e-6 * np.maximum(np.trace(A, axis1=1, axis2=2), 1)
        if not flat.any():
            break
        pts = pts[~flat]
    return pts


def insert_controls(
    lattice: np.ndarray,
    control_points: np.ndarray | None,
    spacing: float,
    *,
    min_gap: float = 0.3,
    max_dropped: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Append control points to the lattice, removing lattice points next to them.

    Control points farther than two spacings from every lattice point lie
    beyond the model's myocardium; up to a fraction ``max_dropped`` of them are
    dropped (not inserted), more are an error.

    Parameters
    ----------
    lattice : ndarray of shape (k, 3)
    control_points : ndarray of shape (m, 3) or None
        ED control point positions, mm.
    spacing : float
        Lattice spacing, mm.
    min_gap : float, default 0.3
        Lattice points closer than ``min_gap * spacing`` to a control point are removed.
    max_dropped : float, default 0
        Largest fraction of the control points that may be dropped as off the model.

    Returns
    -------
    points : ndarray of shape (n, 3)
    control_idx : ndarray of shape (m - d,), int
        Rows of ``points`` holding the kept control points, in their given order.
    dropped : ndarray of shape (m,), bool
        Control points left out (beyond the model's myocardium).

    Raises
    ------
    InputError
        Malformed or duplicate control points.
    GeometryError
        More than ``max_dropped`` of the control points farther than two
        spacings from the model's myocardium.
    """
    if not 0 <= max_dropped < 1:
        raise ParameterError(f"max_dropped must be in [0, 1) (a fraction), got {max_dropped}")
    none = np.zeros(0, dtype=int)
    if control_points is None:
        return lattice, none, np.zeros(0, bool)
    ctrl = np.asarray(control_points, dtype=float)
    if ctrl.ndim != 2 or ctrl.shape[1] != 3 or not np.all(np.isfinite(ctrl)):
        raise InputError(
            f"control_points must be a finite (m, 3) array of ED positions in mm, got {ctrl.shape}"
        )
    if len(ctrl) == 0:
        return lattice, none, np.zeros(0, bool)
    pairs = cKDTree(ctrl).query_pairs(1e-9 * spacing, output_type="ndarray")
    if len(pairs):
        i, j = pairs[0]
        raise InputError(f"control_points: rows {i} and {j} coincide; remove duplicates")
    d, _ = cKDTree(lattice).query(ctrl)
    far = d > 2 * spacing
    if far.sum() > max_dropped * len(ctrl):
        raise GeometryError(
            f"control_points: {far.sum()} of {len(ctrl)} points lie up to {d.max():.2f} mm from "
            f"the myocardium of the model (> 2 spacings; at most {max_dropped:.0%} may be "
            "dropped); they must be ED positions in the myocardium, in the same LPS space as "
            "the images"
        )
    ctrl = ctrl[~far]
    near, _ = cKDTree(ctrl).query(lattice, distance_upper_bound=min_gap * spacing)
    kept = lattice[~np.isfinite(near)]
    return np.vstack([kept, ctrl]), np.arange(len(kept), len(kept) + len(ctrl)), far


def tetrahedra(
    points: np.ndarray,
    fit: SurfaceFit,
    spacing: float,
    *,
    max_edge: float = 2.0,
    seen: Seen | None = None,
) -> np.ndarray:
    """Tetrahedra of the myocardium from a Delaunay triangulation of the points.

    Delaunay tetrahedra are kept when their centroid lies inside the fitted
    wall (or is accepted by ``seen``, as in :func:`lattice_points`), their
    longest edge is at most ``max_edge * spacing`` and their volume is not
    degenerate; vertices are ordered for positive volume (VTK_TETRA).

    Returns
    -------
    ndarray of shape (c, 4), int
    """
    tets = Delaunay(points).simplices
    p = points[tets]  # (c, 4, 3)
    edges = p[:, [1, 2, 3, 2, 3, 3]] - p[:, [0, 0, 0, 1, 1, 2]]
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    vol = _signed_volume(points, tets)
    tets = tets[(longest <= max_edge * spacing) & (np.abs(vol) > 1e-3 * spacing**3)]
    inside = np.nextafter(0.0, 1.0)  # depth > 0: strictly inside the fitted wall
    tets = tets[_kept(fit, points[tets].mean(axis=1), inside, seen)]
    flip = _signed_volume(points, tets) < 0
    tets[flip] = tets[flip][:, [0, 2, 1, 3]]
    return tets


def _signed_volume(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume ``(c,)`` of tetrahedra ``(c, 4)``, mm^3."""
    p = points[tets]
    e = p[:, 1:] - p[:, :1]
    return np.einsum("ij,ij->i", e[:, 0], np.cross(e[:, 1], e[:, 2])) / 6
