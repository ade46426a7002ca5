"""Strain of a meshless model's motion: the :class:`Strain` record and :func:`compute`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from .._checks import check_points
from ..errors import InputError
from ..graph import NeighborGraph
from .aha import aha_segments
from .gradient import (
    cardiac_frame,
    deformation_gradients,
    green_lagrange,
    to_cardiac,
    unit_vector,
    vector3,
)

__all__ = ["ModelLike", "Strain", "compute"]


class ModelLike(Protocol):
    """What :func:`compute` needs of a :class:`~sdm_logic.model.MeshlessModel`."""

    points: np.ndarray
    graph: NeighborGraph
    apex: np.ndarray
    base_center: np.ndarray
    long_axis: np.ndarray


@dataclass(frozen=True)
class Strain:
    """Strain of every model point in every frame.

    Attributes
    ----------
    values : ndarray of shape (F, n, 6)
        Green-Lagrange strain in the cardiac frame, :data:`COMPONENTS` order, dimensionless.
    frame : ndarray of shape (n, 3, 3)
        Columns radial, circumferential, longitudinal unit vectors (reference configuration).
    segments : ndarray of shape (n,), int
        AHA segment 1..17 of every point (0 = none).
    F_grad : ndarray of shape (F, n, 3, 3)
        Deformation gradients relative to the reference frame.
    reference : int
        Index of the reference frame (``E = 0`` there).
    """

    values: np.ndarray
    frame: np.ndarray
    segments: np.ndarray
    F_grad: np.ndarray
    reference: int = 0


def _affine_fit(src: np.ndarray, dst: np.ndarray):
    """Least-squares affine map ``dst ~ src @ M.T + t``."""
    Xh = np.column_stack([src, np.ones(len(src))])
    sol, *_ = np.linalg.lstsq(Xh, dst, rcond=None)
    return sol[:3].T, sol[3]


def compute(
    model: ModelLike,
    positions: np.ndarray,
    *,
    reference: int = 0,
    rv_insertion: np.ndarray | None = None,
    apex_cap: float | None = None,
    order: Literal[1, 2] = 1,
    rcond: float = 1e-6,
) -> Strain:
    """Strain of a meshless model's motion.

    Parameters
    ----------
    model : MeshlessModel
        Uses ``points`` (ED), ``graph``, ``apex``, ``base_center``, ``long_axis``
        and, if present, ``endo`` (for the apical cap).
    positions : ndarray of shape (F, n, 3)
        Model point positions per frame, mm.
    reference : int, default 0
        Reference frame (ED).  For another frame the apex and base are carried
        by the least-squares affine map of the model points from ED to it.
    rv_insertion : ndarray of shape (3,), optional
        Anterior RV insertion point at ED, mm; default in the module docstring.
    apex_cap : float, optional
        See :func:`aha_segments`; default: where the cavity closes, the most
        apical endocardial point of ``model.endo``, else 0.1.
    order : {1, 2}, default 1
        Linear or quadratic local fit, see :func:`deformation_gradients`.
    rcond : float, default 1e-6
        See :func:`deformation_gradients`.

    Returns
    -------
    Strain
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3:
        raise InputError(f"positions must be (F, n, 3), got shape {pos.shape}")
    if not -len(pos) <= reference < len(pos):
        raise InputError(f"reference frame {reference} is outside 0..{len(pos) - 1}")
    reference %= len(pos)
    ed = check_points(model.points, "model.points")
    apex, base = vector3(model.apex, "model.apex"), vector3(model.base_center, "base_center")
    ax = unit_vector(model.long_axis, "model.long_axis")
    if apex_cap is None:
        endo = getattr(model, "endo", None)
        length = (base - apex) @ ax
        apex_cap = 0.1
        if endo is not None and endo.n_points:
            apex_cap = float(np.clip((np.asarray(endo.points) - apex) @ ax / length, 0, 1).min())
    segments = aha_segments(ed, apex, base, ax, rv_insertion=rv_insertion, apex_cap=apex_cap)
    ref = pos[reference]
    if reference:
        M, t = _affine_fit(ed, ref)
        apex, ax = M @ apex + t, M @ ax
    Q = cardiac_frame(ref, apex, ax)
    F = deformation_gradients(ref, pos, model.graph, order=order, rcond=rcond)
    values = to_cardiac(green_lagrange(F), Q)
    return Strain(values=values, frame=Q, segments=segments, F_grad=F, reference=reference)
