"""Fixtures shared by the tests and the benchmarks (in the manner of ``numpy.testing``).

Nothing here is used by an analysis; ``import sdm_logic`` does not load it.

- :func:`make_lv_model`: an analytic thick-walled LV (truncated spheroids), a
  jittered point lattice as a :class:`~sdm_logic.model.MeshlessModel`, for
  strain, VTK and report checks against exact motions such as :func:`twist`.
- :func:`shuffled_frames` and :func:`untagged_from`: studies corrupted in time
  or in tag content, which the quality verdict must never call good.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage
from scipy.spatial import Delaunay

from .graph import build_graph
from .imageio import CineStudy
from .model import MeshlessModel

if TYPE_CHECKING:
    import pyvista as pv

__all__ = [
    "A_IN", "C_IN", "A_OUT", "C_OUT", "in_wall", "make_lv_model",
    "oblique_rotation", "rotation", "shuffled_frames", "twist", "untagged_from",
]

A_IN, C_IN, A_OUT, C_OUT = 2.2, 6.0, 3.4, 7.2  # mm: semi-axes of the endo / epi spheroids


def rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation matrices about unit ``axis`` by ``angle`` (rad), shape (..., 3, 3)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angle, float)[..., None, None]
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def oblique_rotation() -> np.ndarray:
    """Rotation taking +z to a typical LPS apex->base direction (right, posterior, superior)."""
    target = np.array([-0.45, 0.35, 0.82])
    target /= np.linalg.norm(target)
    axis = np.cross([0.0, 0, 1], target)
    return rotation(axis, np.arccos(target[2]))


def in_wall(p: np.ndarray) -> np.ndarray:
    """Inside the truncated thick-walled spheroid (local frame: base z = 0, apex z = -C_OUT)."""
    rho2 = p[..., 0] ** 2 + p[..., 1] ** 2
    outer = rho2 / A_OUT**2 + p[..., 2] ** 2 / C_OUT**2 <= 1
    inner = rho2 / A_IN**2 + p[..., 2] ** 2 / C_IN**2 < 1
    return outer & ~inner & (p[..., 2] <= 0)


def _surface(a: float, c: float, R: np.ndarray, origin: np.ndarray) -> pv.PolyData:
    import pyvista as pv

    surf = pv.ParametricEllipsoid(a, a, c, u_res=36, v_res=24).clip("z", invert=True)
    surf = surf.triangulate().clean()
    surf.points = surf.points.astype(float) @ R.T + origin
    return surf


def make_lv_model(
    spacing: float = 0.45, *, seed: int = 0, oblique: bool = True
) -> MeshlessModel:
    """Jittered-lattice LV wall, tetrahedra of its Delaunay mesh inside the wall, surfaces.

    Parameters
    ----------
    spacing : float
        Lattice spacing, mm.
    seed : int
        Seed of the jitter (20 % of the spacing).
    oblique : bool
        Long axis along a typical LPS apex-to-base direction instead of +z.

    Returns
    -------
    MeshlessModel
        Control points every 7th point; 12-neighbor graph; no ``contours`` (None:
        not built from images).
    """
    rng = np.random.default_rng(seed)
    g = np.arange(-A_OUT - spacing, A_OUT + spacing, spacing)
    z = np.arange(-C_OUT - spacing, 0 + 1e-9, spacing)
    local = np.stack(np.meshgrid(g, g, z, indexing="ij"), -1).reshape(-1, 3)
    local = local + rng.uniform(-0.2, 0.2, local.shape) * spacing
    local = local[in_wall(local)]
    tets = Delaunay(local).simplices
    tets = tets[in_wall(local[tets].mean(axis=1))]
    R = oblique_rotation() if oblique else np.eye(3)
    origin = np.array([10.0, -5.0, 3.0])
    points = local @ R.T + origin
    return MeshlessModel(
        points=points,
        control_idx=np.arange(0, len(points), 7),
        graph=build_graph(points, neighbors=12),
        cells=tets,
        endo=_surface(A_IN, C_IN, R, origin),
        epi=_surface(A_OUT, C_OUT, R, origin),
        apex=origin + R @ [0, 0, -C_OUT],
        base_center=origin.copy(),
        long_axis=R[:, 2].copy(),
        spacing=spacing,
        contours=None,
    )


def twist(X: np.ndarray, apex: np.ndarray, axis: np.ndarray, kappa: float) -> np.ndarray:
    """Pure twist about the long axis: rotation by ``kappa * s`` at ``s`` mm above the apex.

    ``X`` is (n, 3) mm, ``axis`` a unit vector, ``kappa`` in rad/mm; returns (n, 3) mm.
    """
    s = (X - apex) @ axis
    return apex + np.einsum("nij,nj->ni", rotation(axis, kappa * s), X - apex)


def shuffled_frames(study: CineStudy, seed: int = 0) -> CineStudy:
    """The study with its frames after ED in a seeded random order (never the identity)."""
    rng = np.random.default_rng(seed)
    order = np.r_[0, 1 + rng.permutation(study.n_frames - 1)]
    if np.array_equal(order, np.arange(study.n_frames)):
        order[1:] = order[1:][::-1]
    return replace(study, planes=[replace(p, images=p.images[order]) for p in study.planes])


def untagged_from(
    study: CineStudy,
    start: int,
    period_px: float,
    *,
    stop: int | None = None,
    planes: Sequence[int] | None = None,
) -> CineStudy:
    """The study with its tags blurred away from frame ``start`` on (up to ``stop``, exclusive).

    A Gaussian of one tag period (``period_px``, pixels) leaves the tags below 1e-8
    of their contrast.  ``planes`` (indices into ``study.planes``) limits the
    damage to those planes; None blurs every plane.
    """
    chosen = range(len(study.planes)) if planes is None else planes
    out = []
    for k, p in enumerate(study.planes):
        images = p.images
        if k in chosen:
            images = images.copy()
            images[start:stop] = ndimage.gaussian_filter(
                images[start:stop], (0, period_px, period_px))
        out.append(replace(p, images=images))
    return replace(study, planes=out)
