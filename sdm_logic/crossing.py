"""What a tracked tag point observes: the crossing of its ED tag line with the imaging plane.

Tags are laid as planes perpendicular to the imaging plane, so the material that
carries the tag phases seen at an ED pixel ``X`` is the line ``X + s N`` along the
plane normal ``N`` (the intersection of the two tag planes of a grid; a line in
the one tag plane of stripes).  At frame ``t`` the image shows where that
deformed line crosses the fixed plane, which is not the material point ``X``:
``X`` has moved through the plane by ``dz = N . (x - X)``, and the crossing is the
material point ``X + s N`` with ``N . (x + s F N - X) = 0`` (``x`` the position
of ``X``, ``F`` the deformation gradient there), in-plane offset ``s (F N - (N . F
N) N)`` from ``x``.  With through-plane motion and twist that offset is about as
large as the tracking error (mouse phantom at end-systole: 0.04 mm of a 0.049 mm
median error); :func:`material_targets` removes it from the observations,
given a fit that estimates ``x`` and ``F``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .imageio import PlaneGeometry
from .model import MeshlessModel
from .strain.gradient import deformation_gradients

__all__ = ["material_targets"]

_MIN_ALONG = 0.5  # least N . F N: the tag line must still cross the plane steeply


def material_targets(
    geometries: Sequence[PlaneGeometry],
    plane: np.ndarray,
    model: MeshlessModel,
    targets: np.ndarray,
    positions: np.ndarray,
) -> np.ndarray:
    """Observations of the control points moved from the tag-line crossing to the ED point.

    Parameters
    ----------
    geometries : sequence of PlaneGeometry
        The study's planes (their normals ``N``).
    plane : ndarray of shape (m,), int
        Plane of each control point's track, indexing ``geometries``, in the
        order of ``model.control_idx``.
    model : MeshlessModel
        The ED model (points, neighbor graph, control rows).
    targets : ndarray of shape (F, m, 3)
        Tracked positions of the control points, mm (NaN: not observed).
    positions : ndarray of shape (F, n, 3)
        A fit of the model points to ``targets``, mm: the through-plane motion
        and deformation gradients the correction needs.

    Returns
    -------
    targets : ndarray of shape (F, m, 3)
        ``targets`` minus each point's in-plane offset of its crossing (module
        docstring); unchanged where the deformed tag line is no longer steep
        (``N . F N < 0.5``).
    """
    idx = model.control_idx
    grads = deformation_gradients(model.points, positions, model.graph)[:, idx]
    normals = np.stack([g.normal for g in geometries])[plane]
    g = np.einsum("fmab,mb->fma", grads, normals)  # F N
    along = np.einsum("fma,ma->fm", g, normals)
    through = np.einsum("fma,ma->fm", positions[:, idx] - model.points[idx], normals)
    steep = along > _MIN_ALONG
    s = np.where(steep, -through / np.where(steep, along, 1.0), 0.0)  # 0: left alone
    return targets - s[..., None] * (g - along[..., None] * normals)
