"""AHA 17-segment labels of model points.

Definition and sector direction: :mod:`sdm_logic.strain`.
"""

from __future__ import annotations

import numpy as np

from .._checks import check_points
from ..errors import GeometryError
from .gradient import LPS_ANTERIOR, unit_vector, vector3

__all__ = ["aha_segments"]


def _default_insertion_direction(ax: np.ndarray) -> np.ndarray:
    ant = LPS_ANTERIOR - (LPS_ANTERIOR @ ax) * ax
    if np.linalg.norm(ant) < 0.1:
        raise GeometryError(
            "the long axis is nearly antero-posterior, so no default anterior direction "
            "exists; pass rv_insertion (the anterior RV insertion point, mm LPS)"
        )
    ant /= np.linalg.norm(ant)
    # rotate 30 degrees toward the septum = right-handed about -ax
    t = np.deg2rad(30.0)
    return ant * np.cos(t) + np.cross(-ax, ant) * np.sin(t)


def aha_segments(
    points: np.ndarray,
    apex: np.ndarray,
    base_center: np.ndarray,
    long_axis: np.ndarray,
    *,
    rv_insertion: np.ndarray | None = None,
    apex_cap: float = 0.1,
) -> np.ndarray:
    """AHA 17-segment label of every point.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        ED positions, mm LPS.
    apex, base_center : ndarray of shape (3,)
        LV apex and center of the base plane, mm.
    long_axis : ndarray of shape (3,)
        Direction apex -> base.
    rv_insertion : ndarray of shape (3,), optional
        Anterior RV insertion point, mm; default: module docstring.
    apex_cap : float, default 0.1
        Axial coordinate (fraction of apex-base distance) where the cavity
        ends; points more apical are segment 17.

    Returns
    -------
    segments : ndarray of shape (n,), int
        1..17, numbering and sector direction as in the module docstring.

    Raises
    ------
    GeometryError
        If the base is not above the apex along ``long_axis``, ``apex_cap`` is
        outside ``[0, 1)``, or the insertion point lies on the long axis.
    """
    pts = check_points(points)
    ax = unit_vector(long_axis, "long_axis")
    apex = vector3(apex, "apex")
    length = (vector3(base_center, "base_center") - apex) @ ax
    if not length > 0:
        raise GeometryError(
            "base_center must lie toward the base from apex along long_axis "
            f"(got {length:.3g} mm); check the long-axis direction (apex -> base)"
        )
    if not 0 <= apex_cap < 1:
        raise GeometryError(f"apex_cap must be in [0, 1), got {apex_cap}")
    if rv_insertion is None:
        e0 = _default_insertion_direction(ax)
    else:
        rel = vector3(rv_insertion, "rv_insertion") - apex
        e0 = rel - (rel @ ax) * ax
        if np.linalg.norm(e0) < 1e-6 * length:
            raise GeometryError("rv_insertion lies on the long axis; give a point on the wall")
        e0 /= np.linalg.norm(e0)
    e1 = np.cross(-ax, e0)  # 90 degrees toward the septum
    rel = pts - apex
    s = (rel @ ax) / length
    theta = np.rad2deg(np.arctan2(rel @ e1, rel @ e0)) % 360.0
    six = np.floor(theta / 60.0).astype(int) % 6  # 0 = anteroseptal ... 5 = anterior
    ring_pos = (six + 1) % 6 + 1  # 1 anterior, 2 anteroseptal, ..., 6 anterolateral
    four = np.floor(((theta - 15.0) % 360.0) / 90.0).astype(int)  # 0 septal ... 3 anterior
    apical = (four + 1) % 4 + 13
    third = np.clip(np.floor((s - apex_cap) / (1 - apex_cap) * 3), 0, 2).astype(int)
    seg = np.where(third == 2, ring_pos, np.where(third == 1, ring_pos + 6, apical))
    return np.where(s < apex_cap, 17, seg).astype(int)
