"""Deformation gradients, Green-Lagrange strain and the cylindrical cardiac frame.

See :mod:`sdm_logic.strain` for the estimator and the conventions.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp

from .._checks import check_points
from ..errors import GraphError, InputError
from ..graph import NeighborGraph

__all__ = ["COMPONENTS", "cardiac_frame", "deformation_gradients", "green_lagrange", "to_cardiac"]

#: Strain component names, in the order of the last axis of :attr:`Strain.values`.
COMPONENTS = ("Err", "Ecc", "Ell", "Erc", "Erl", "Ecl")
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
LPS_ANTERIOR = np.array([0.0, -1.0, 0.0])


def unit_vector(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    norm = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(norm) or norm == 0:
        raise InputError(f"{name} must be a finite non-zero (3,) vector, got {v!r}")
    return v / norm


def vector3(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be a finite (3,) position in mm, got {v!r}")
    return v


def _basis(d: np.ndarray, order: int) -> np.ndarray:
    """Fit basis of scaled offsets ``d`` (E, 3): ``d`` (order 1) plus its 6 halved products."""
    if order == 1:
        return d
    quad = d[:, [0, 1, 2, 0, 0, 1]] * d[:, [0, 1, 2, 1, 2, 2]] / 2
    return np.concatenate([d, quad], axis=1)


def _moments(phi: np.ndarray, rows: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Normal matrices ``A_i = sum_j w_ij phi phi^T``, shape (n, p, p)."""
    cols = np.arange(len(rows))
    A = np.empty((n, phi.shape[1], phi.shape[1]))
    for a in range(phi.shape[1]):  # row a of every A_i: one sparse (n, E) @ (E, p) product
        A[:, a] = sp.csr_matrix((weights * phi[:, a], (rows, cols)), shape=(n, len(rows))) @ phi
    return A


def _degenerate(A: np.ndarray, rcond: float) -> np.ndarray:
    ev = np.linalg.eigvalsh(A)
    return ev[:, 0] <= rcond * ev[:, -1]


def _two_ring(graph: NeighborGraph, ref: np.ndarray, rows: np.ndarray):
    """Edges and Gaussian weights from ``rows`` to their neighbors and neighbors' neighbors."""
    adj = sp.csr_matrix(
        (np.ones(len(graph.edges)), (graph.edges[:, 0], graph.edges[:, 1])),
        shape=(graph.n_points,) * 2,
    )
    sub = adj[rows]
    ring = (sub + sub @ adj).tocoo()
    src, dst = rows[ring.row], ring.col
    keep = src != dst
    src, dst = src[keep], dst[keep]
    d = np.linalg.norm(ref[dst] - ref[src], axis=1)
    h = graph.median_distance
    return np.column_stack([src, dst]), np.exp(-(d**2) / (2 * h**2))


def deformation_gradients(
    reference: np.ndarray,
    positions: np.ndarray,
    graph: NeighborGraph,
    *,
    order: Literal[1, 2] = 1,
    rcond: float = 1e-6,
) -> np.ndarray:
    """Weighted least-squares deformation gradient at every point and frame.

    Parameters
    ----------
    reference : ndarray of shape (n, 3)
        Reference positions ``X``, mm.
    positions : ndarray of shape (F, n, 3) or (n, 3)
        Deformed positions ``x``, mm.
    graph : NeighborGraph
        Neighborhoods and weights ``w_ij`` over the ``n`` points.
    order : {1, 2}, default 1
        1: the linear fit of the module docstring.  2: fit
        ``dx = F dX + H(dX, dX) / 2`` (9 unknowns per coordinate) and keep
        ``F``; exact for quadratic motions and second-order accurate on
        irregular neighborhoods (also at the wall surfaces), with slightly
        more noise.  Points whose quadratic system is degenerate (e.g.
        lattice neighborhoods) use the linear fit.
    rcond : float, default 1e-6
        A neighborhood with ``lambda_min(A_i) < rcond * lambda_max(A_i)``
        (offsets scaled by the median edge length) is degenerate: linear
        fits widen it to its two-ring (module docstring), quadratic fits fall
        back to linear.

    Returns
    -------
    F : ndarray of shape (F, n, 3, 3) or (n, 3, 3)
        ``dx/dX``, dimensionless; exact for affine motions.

    Raises
    ------
    InputError
        If shapes disagree with each other or the graph, or values are not finite.
    GraphError
        If a neighborhood stays degenerate after widening to the two-ring.
    """
    ref = check_points(reference, "reference")
    pos = np.asarray(positions, dtype=float)
    single = pos.ndim == 2
    pos = pos[None] if single else pos
    if pos.ndim != 3 or pos.shape[1:] != ref.shape:
        raise InputError(
            f"positions must have shape (F, {len(ref)}, 3) like reference, got {pos.shape}"
        )
    if not np.all(np.isfinite(pos)):
        raise InputError("positions contain NaN or inf; fill or drop those frames first")
    if graph.n_points != len(ref):
        raise InputError(
            f"graph has {graph.n_points} points but reference has {len(ref)}; "
            "pass the graph built on these points"
        )
    if order not in (1, 2):
        raise InputError(f"order must be 1 (linear) or 2 (quadratic fit), got {order!r}")
    n, nf = len(ref), len(pos)
    h = graph.median_distance
    edges, weights = graph.edges, graph.weights
    A = _moments((ref[edges[:, 1]] - ref[edges[:, 0]]) / h, edges[:, 0], weights, n)
    bad = np.flatnonzero(_degenerate(A, rcond))
    if bad.size:
        keep = ~np.isin(edges[:, 0], bad)
        ring_edges, ring_w = _two_ring(graph, ref, bad)
        edges = np.concatenate([edges[keep], ring_edges])
        weights = np.concatenate([weights[keep], ring_w])
        A = _moments((ref[edges[:, 1]] - ref[edges[:, 0]]) / h, edges[:, 0], weights, n)
        still = np.flatnonzero(_degenerate(A, rcond))
        if still.size:
            raise GraphError(
                f"{still.size} point(s) (e.g. index {still[0]}) have coplanar neighborhoods "
                "even with their two-ring; rebuild the graph with more `neighbors` or a "
                "larger `radius`, or remove isolated surface sheets"
            )
    i, j = edges.T
    phi = _basis((ref[j] - ref[i]) / h, order)
    if order == 2:
        A = _moments(phi, i, weights, n)
    # B_i = sum_j w (x_j - x_i) phi^T = (M_b x)_i - x_i (sum_j w phi_b), one sparse
    # matrix M_b[i, j] = sum w phi_b per basis function b, all frames at once.
    flat = pos.transpose(1, 0, 2).reshape(n, nf * 3)
    B = np.empty((n, nf, 3, phi.shape[1]))
    for b in range(phi.shape[1]):
        wp = weights * phi[:, b]
        M = sp.csr_matrix((wp, (i, j)), shape=(n, n))
        c = np.bincount(i, weights=wp, minlength=n)
        B[..., b] = (M @ flat - flat * c[:, None]).reshape(n, nf, 3)
    # G A = B with F = the first three columns of G (over h): F = B K, K = A^-1[:, :3]
    p = phi.shape[1]
    linear = _degenerate(A, rcond) if order == 2 else np.ones(n, bool)
    K = np.zeros((n, p, 3))
    K[linear, :3] = np.linalg.inv(A[linear, :3, :3])
    K[~linear] = np.linalg.solve(A[~linear], np.broadcast_to(np.eye(p)[:, :3], (1, p, 3)))
    F = (B.reshape(n, nf * 3, p) @ K).reshape(n, nf, 3, 3).transpose(1, 0, 2, 3) / h
    return F[0] if single else F


def green_lagrange(F: np.ndarray) -> np.ndarray:
    """Green-Lagrange strain tensors of deformation gradients.

    Parameters
    ----------
    F : ndarray of shape (..., 3, 3)
        Deformation gradients, dimensionless.

    Returns
    -------
    E : ndarray of shape (..., 3, 3)
        ``(F^T F - I) / 2``, symmetric.
    """
    F = np.asarray(F, dtype=float)
    return 0.5 * (np.swapaxes(F, -1, -2) @ F - np.eye(3))


def cardiac_frame(points: np.ndarray, apex: np.ndarray, long_axis: np.ndarray) -> np.ndarray:
    """Cylindrical cardiac frame at reference points.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        Reference positions, mm.
    apex : ndarray of shape (3,)
        A point on the long axis, mm.
    long_axis : ndarray of shape (3,)
        Direction apex -> base (normalized here).

    Returns
    -------
    Q : ndarray of shape (n, 3, 3)
        Columns radial, circumferential, longitudinal.  Points on the axis
        (distance < 1e-9 of the cloud size) have no radial direction; they get
        patient-anterior (or LPS ``+x`` when the axis is antero-posterior)
        projected perpendicular to the axis.
    """
    pts = check_points(points)
    ax = unit_vector(long_axis, "long_axis")
    rel = pts - vector3(apex, "apex")
    radial = rel - np.outer(rel @ ax, ax)
    rho = np.linalg.norm(radial, axis=1)
    scale = max(float(np.ptp(pts, axis=0).max()), 1e-300)
    on_axis = rho <= 1e-9 * scale
    if np.any(on_axis):
        fallback = LPS_ANTERIOR if abs(ax @ LPS_ANTERIOR) < 0.99 else np.array([1.0, 0, 0])
        fallback = fallback - (fallback @ ax) * ax
        radial[on_axis] = fallback
        rho[on_axis] = np.linalg.norm(fallback)
    radial /= rho[:, None]
    circ = np.cross(ax, radial)
    return np.stack([radial, circ, np.broadcast_to(ax, radial.shape)], axis=-1)


def to_cardiac(E: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The 6 cardiac components of strain tensors.

    Parameters
    ----------
    E : ndarray of shape (..., n, 3, 3)
        Strain tensors in LPS.
    Q : ndarray of shape (n, 3, 3)
        Cardiac frames from :func:`cardiac_frame`.

    Returns
    -------
    ndarray of shape (..., n, 6)
        ``Q^T E Q`` components in :data:`COMPONENTS` order.
    """
    Ec = np.swapaxes(Q, -1, -2) @ E @ Q
    return np.stack([Ec[..., a, b] for a, b in _PAIRS], axis=-1)
