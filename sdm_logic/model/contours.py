"""Endocardial and epicardial contour points from the ED label maps of a study.

Each labeled plane gives two closed iso-contours, found with sub-pixel marching
squares (``skimage.measure.find_contours``) on a lightly smoothed indicator
image: the *endocardium* is the boundary of the blood pool, the *epicardium* the
outer boundary of myocardium plus blood pool.  Pixel positions ``(i, j)`` are
mapped to millimeters (LPS) with :meth:`PlaneGeometry.index_to_physical`.

Short-axis planes give rings.  Long-axis planes give U-shaped profiles that close
the apex; their straight edge across the open base (where the labels stop) is no
anatomical boundary and is excluded: a long-axis contour point is dropped when
its outward normal points toward the base (angle to the long axis below
``base_angle``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.measure import find_contours

from ..errors import GeometryError, InputError
from ..imageio import CinePlane, CineStudy, PlaneGeometry

__all__ = ["Contours", "extract_contours", "estimate_long_axis"]


@dataclass(frozen=True)
class Contours:
    """Sparse ED contour points of one study.

    Attributes
    ----------
    endo, epi : ndarray of shape (Ne, 3), (Np, 3)
        Endocardial and epicardial contour points, mm LPS.
    endo_plane, epi_plane : ndarray of shape (Ne,), (Np,), int
        Index into ``planes`` of the plane each point comes from.
    planes : list of PlaneGeometry
        Geometry of the contributing planes.
    kinds : tuple of str
        ``"SA"`` or ``"LA"`` per plane.
    long_axis : ndarray of shape (3,)
        Unit long axis, apex -> base.
    pixel_spacing : float
        Smallest in-plane pixel size of the planes, mm.
    myocardium : tuple of ndarray of shape (rows, cols), bool
        ED myocardium mask of each plane (empty when the contours came without labels).
    """

    endo: np.ndarray
    epi: np.ndarray
    endo_plane: np.ndarray
    epi_plane: np.ndarray
    planes: list[PlaneGeometry]
    kinds: tuple[str, ...]
    long_axis: np.ndarray
    pixel_spacing: float
    myocardium: tuple[np.ndarray, ...] = ()

    def labeled_myocardium(self, points: np.ndarray, reach: float) -> np.ndarray:
        """Which points lie in the myocardium seen by a labeled plane.

        A point is seen when it lies within ``reach`` of a plane (and within its
        slab, half the slice thickness) and its projection falls on a pixel of
        that plane's myocardium mask.

        Parameters
        ----------
        points : ndarray of shape (k, 3)
            Positions, mm LPS.
        reach : float
            Largest distance from a plane, mm.

        Returns
        -------
        ndarray of shape (k,), bool
            False for every point when ``myocardium`` is empty.
        """
        points = np.asarray(points, float)
        seen = np.zeros(len(points), bool)
        for geo, mask in zip(self.planes, self.myocardium, strict=False):
            near = np.abs(geo.distance(points)) <= min(reach, geo.thickness / 2)
            ij = np.rint(geo.physical_to_index(points[near])).astype(int)
            rows, cols = mask.shape
            inside = (ij[:, 0] >= 0) & (ij[:, 0] < cols) & (ij[:, 1] >= 0) & (ij[:, 1] < rows)
            hit = np.zeros(len(ij), bool)
            hit[inside] = mask[ij[inside, 1], ij[inside, 0]]
            seen[np.flatnonzero(near)[hit]] = True
        return seen


@dataclass
class _PlaneContours:
    points: np.ndarray  # (K, 3)
    normals: np.ndarray  # (K, 3) outward unit normals
    plane: int


def _iso_contours(mask: np.ndarray, geo: PlaneGeometry, smooth: float) -> tuple:
    """Sub-pixel 0.5 iso-contour of a smoothed mask: points and outward normals, 3D."""
    f = ndimage.gaussian_filter(mask.astype(float), smooth, mode="constant")
    lines = find_contours(f, 0.5)
    if not lines:
        return np.zeros((0, 3)), np.zeros((0, 3))
    rc = np.concatenate(lines)  # (row, col) = (j, i)
    g_row, g_col = np.gradient(f)
    grad_j = ndimage.map_coordinates(g_row, rc.T, order=1)
    grad_i = ndimage.map_coordinates(g_col, rc.T, order=1)
    # physical gradient: d f / d(mm along i) = (df/di) / spacing_i
    grad = geo.basis @ np.vstack([grad_i / geo.spacing[0], grad_j / geo.spacing[1]])
    normals = -grad.T / np.maximum(np.linalg.norm(grad, axis=0), 1e-12)[:, None]
    return geo.index_to_physical(rc[:, ::-1]), normals


def _check_plane_labels(p: CinePlane) -> np.ndarray:
    lab = np.asarray(p.labels)
    if lab.shape != p.images.shape[1:]:
        raise GeometryError(
            f"plane {p.name}: label map shape {lab.shape} does not match the image grid "
            f"{p.images.shape[1:]}; resample the labels onto the cine grid"
        )
    return lab


def estimate_long_axis(
    normals_sa: np.ndarray, endo: np.ndarray, epi: np.ndarray, sa_rings: list[tuple[float, float]]
) -> np.ndarray:
    """Unit long axis (apex -> base) from SA normals and contour extents.

    Parameters
    ----------
    normals_sa : ndarray of shape (S, 3)
        Normals of the SA planes (may be empty: then the principal axis of ``epi``).
    endo, epi : ndarray of shape (Ne, 3), (Np, 3)
        All contour points, mm, base edges included.
    sa_rings : list of (float, float)
        Per SA plane: position of the plane along the first normal (mm) and mean
        epicardial ring radius (mm).

    Returns
    -------
    ndarray of shape (3,)

    Notes
    -----
    The direction is the mean SA normal.  Its sign is chosen so that the
    myocardium extends past the blood pool on the apex side (the apical cap)
    and not on the base side; when that is undecided (no closed apex in the
    data), the SA epicardial rings must widen toward the base.
    """
    if len(normals_sa):
        ref = normals_sa[0]
        axis = np.sum(normals_sa * np.sign(normals_sa @ ref)[:, None], axis=0)
    else:
        c = epi - epi.mean(axis=0)
        axis = np.linalg.eigh(c.T @ c)[1][:, -1]
    axis = axis / np.linalg.norm(axis)
    t_endo, t_epi = endo @ axis, epi @ axis
    if len(t_endo):
        gap_low = t_endo.min() - t_epi.min()
        gap_high = t_epi.max() - t_endo.max()
        tol = 0.1 * (t_epi.max() - t_epi.min())
        if abs(gap_low - gap_high) > tol:
            return axis if gap_low > gap_high else -axis
    if len(sa_rings) >= 2:
        t, r = np.asarray(sa_rings).T
        slope = np.polyfit(t, r, 1)[0] * np.sign(normals_sa[0] @ axis)
        if abs(slope) * np.ptp(t) > 0.05 * r.mean():
            return axis if slope > 0 else -axis
    raise GeometryError(
        "cannot tell the apex from the base: the labels show neither a closed apical "
        "cap (myocardium beyond the blood pool) nor SA rings narrowing toward the apex; "
        "add a long-axis plane with labels"
    )


def extract_contours(
    study: CineStudy, *, smooth: float = 0.7, base_angle: float = 45.0
) -> Contours:
    """Endo- and epicardial contour points of every labeled plane.

    Parameters
    ----------
    study : CineStudy
        Planes with ED label maps (``study.myocardium_label``,
        ``study.blood_pool_label``); planes without labels are skipped.
    smooth : float, default 0.7
        Gaussian smoothing of the label indicators before contouring, pixels
        (removes the pixel staircase; 0 gives the raw marching-squares contour).
    base_angle : float, default 45
        LA contour points whose outward normal is within this angle (degrees) of
        the basal direction of the long axis are dropped (the open-base edge).

    Returns
    -------
    Contours

    Raises
    ------
    InputError
        No label maps, empty label maps, no myocardium label, or fewer than two
        planes with myocardium.
    GeometryError
        A label map does not match its image grid, or apex and base cannot be told apart.
    """
    labeled = [p for p in study.planes if p.labels is not None]
    if not labeled:
        raise InputError(
            f"study {study.name}: no plane has an ED label map; attach labels "
            "(imageio.read_labels) before building the model"
        )
    maps = [_check_plane_labels(p) for p in labeled]
    if not any(np.any(m != 0) for m in maps):
        raise InputError(f"study {study.name}: the ED label maps are empty (all zero)")
    myo_lab, bp_lab = study.myocardium_label, study.blood_pool_label
    used = [(p, m) for p, m in zip(labeled, maps, strict=True) if np.any(m == myo_lab)]
    if not used:
        found = sorted(set(np.unique(np.concatenate([m.ravel() for m in maps]))) - {0})
        raise InputError(
            f"study {study.name}: no pixel has the myocardium label {myo_lab} (labels found: "
            f"{found}); set study.myocardium_label / blood_pool_label to your convention"
        )
    if len(used) < 2:
        raise InputError(
            f"study {study.name}: only one plane ({used[0][0].name}) has myocardium labels; "
            "a 3D model needs at least two labeled planes (SA slices and/or LA planes)"
        )
    endo, epi, sa_normals, rings = [], [], [], []
    for k, (p, lab) in enumerate(used):
        geo = p.geometry
        blood = lab == bp_lab
        e_pts, e_nrm = _iso_contours(blood, geo, smooth) if blood.any() else (np.zeros((0, 3)),) * 2
        o_pts, o_nrm = _iso_contours(blood | (lab == myo_lab), geo, smooth)
        endo.append(_PlaneContours(e_pts, e_nrm, k))
        epi.append(_PlaneContours(o_pts, o_nrm, k))
        if p.kind == "SA":
            sa_normals.append(geo.normal)
            r = np.linalg.norm(o_pts - o_pts.mean(axis=0), axis=1).mean() if len(o_pts) else 0.0
            rings.append((float(geo.origin @ sa_normals[0]), float(r)))
    axis = estimate_long_axis(
        np.asarray(sa_normals).reshape(-1, 3),
        np.concatenate([c.points for c in endo]),
        np.concatenate([c.points for c in epi]),
        rings,
    )
    cos_max = np.cos(np.deg2rad(base_angle))

    def keep(c: _PlaneContours) -> np.ndarray:
        if used[c.plane][0].kind == "SA":
            return np.ones(len(c.points), bool)
        return c.normals @ axis < cos_max

    def gather(cs: list[_PlaneContours]) -> tuple[np.ndarray, np.ndarray]:
        masks = [keep(c) for c in cs]
        pts = np.concatenate([c.points[m] for c, m in zip(cs, masks, strict=True)])
        idx = np.concatenate(
            [np.full(m.sum(), c.plane) for c, m in zip(cs, masks, strict=True)]
        ).astype(int)
        return pts, idx

    endo_pts, endo_idx = gather(endo)
    epi_pts, epi_idx = gather(epi)
    return Contours(
        endo=endo_pts,
        epi=epi_pts,
        endo_plane=endo_idx,
        epi_plane=epi_idx,
        planes=[p.geometry for p, _ in used],
        kinds=tuple(p.kind for p, _ in used),
        long_axis=axis,
        pixel_spacing=float(min(p.geometry.spacing.min() for p, _ in used)),
        myocardium=tuple(m == myo_lab for _, m in used),
    )
