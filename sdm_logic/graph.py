"""Meshless neighborhoods and their weights.

The internal energy of the sparse deformable model (Eq. 1 of the paper) couples
each point to its neighbors.  Neighborhoods here are *symmetric*
(``j in N(i)`` iff ``i in N(j)``): with directed k-NN rows the normal matrix of
the model has free local modes and is singular.

Weights are Gaussian in the edge length,

.. math:: w_{ij} = \\exp\\left(-\\frac{d_{ij}^2}{2 h^2}\\right),

with ``h`` the median edge length of the graph, so that weights are
dimensionless, close to 1 for typical edges and smaller for long ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ._checks import check_points
from .errors import GraphError, InputError

__all__ = ["NeighborGraph", "build_graph"]


@dataclass(frozen=True)
class NeighborGraph:
    """A symmetric neighbor graph over ``n`` points.

    Attributes
    ----------
    edges : ndarray of shape (E, 2), int
        Directed edges ``(i, j)``; each undirected edge appears in both directions.
    distances : ndarray of shape (E,)
        Edge lengths, mm.
    weights : ndarray of shape (E,)
        Dimensionless weights ``w_ij`` (module docstring).
    n_points : int
        Number of points.
    """

    edges: np.ndarray
    distances: np.ndarray
    weights: np.ndarray
    n_points: int

    @property
    def median_distance(self) -> float:
        """Median neighbor distance, mm."""
        return float(np.median(self.distances))

    def degree(self) -> np.ndarray:
        """Number of neighbors of every point, ndarray of shape (n,)."""
        return np.bincount(self.edges[:, 0], minlength=self.n_points)

    def adjacency(self) -> sp.csr_matrix:
        """Weighted adjacency matrix, sparse (n, n), symmetric."""
        i, j = self.edges.T
        return sp.csr_matrix((self.weights, (i, j)), shape=(self.n_points,) * 2)


_TIE_DECIMALS = 8
"""Distances equal to this many digits of the typical spacing are ties (see :func:`_nearest`)."""


def _nearest(tree: cKDTree, pts: np.ndarray, k: int) -> np.ndarray:
    """Indices (n, k) of each point's ``k`` nearest other points, ties broken by index.

    On a regular lattice many neighbors are exactly equidistant; which of them
    a k-d tree returns depends on rounding, so the same cloud in other units
    (x10) would get another graph.  Distances are compared rounded to
    ``_TIE_DECIMALS`` digits of the median nearest-neighbor distance, and
    equal ones are taken in index order; more candidates are fetched until no
    row's tie group is cut.
    """
    n = len(pts)
    q = min(n, 2 * k + 1)
    while True:
        dist, idx = tree.query(pts, k=q)
        if np.any(dist[:, 1] == 0):
            raise InputError("points: duplicate points found; remove repeated positions")
        unit = float(np.median(dist[:, 1]))
        key = np.round(dist / unit, _TIE_DECIMALS)
        cut = q < n and bool(np.any(key[:, k] == key[:, q - 1]))
        if not cut:
            break
        q = min(n, 2 * q)
    order = np.lexsort((idx, key), axis=1)
    ranked = np.take_along_axis(idx, order, axis=1)
    ranked = ranked[ranked != np.arange(n)[:, None]].reshape(n, q - 1)
    return ranked[:, :k]


def build_graph(
    points: np.ndarray, *, neighbors: int = 12, radius: float | None = None
) -> NeighborGraph:
    """Symmetric neighbor graph of a point cloud.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        Point positions, mm.
    neighbors : int, default 12
        ``k`` of the k-nearest-neighbor graph, symmetrized (an edge exists when
        either end point has the other among its ``k`` nearest).  Ignored when
        ``radius`` is given.
    radius : float, optional
        If given, connect all pairs closer than ``radius`` (mm) instead.

    Returns
    -------
    NeighborGraph

    Raises
    ------
    GraphError
        If the graph is not connected (the motion of a separate component
        would not be determined by the others), or a point has no neighbor.
    InputError
        If ``points`` is malformed or has duplicate points.
    """
    pts = check_points(points)
    n = len(pts)
    if n < 5:
        raise InputError(f"points: need at least 5 points for a meshless model, got {n}")
    tree = cKDTree(pts)
    if radius is not None:
        if radius <= 0:
            raise GraphError(f"radius must be positive (mm), got {radius}")
        pairs = tree.query_pairs(radius, output_type="ndarray")
    else:
        if not 3 <= neighbors < n:
            raise GraphError(f"neighbors must be in [3, {n - 1}] for {n} points, got {neighbors}")
        rows = np.repeat(np.arange(n), neighbors)
        pairs = np.column_stack([rows, _nearest(tree, pts, neighbors).ravel()])
    pairs = np.sort(pairs, axis=1)
    pairs = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
    edges = np.concatenate([pairs, pairs[:, ::-1]])
    dist = np.linalg.norm(pts[edges[:, 0]] - pts[edges[:, 1]], axis=1)
    if np.any(dist == 0):
        raise InputError("points: duplicate points found; remove repeated positions")
    if np.any(np.bincount(edges[:, 0], minlength=n) == 0):
        raise GraphError(f"radius {radius} mm leaves isolated points; use a larger radius")
    adj = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    n_comp, _ = connected_components(adj, directed=False)
    if n_comp > 1:
        raise GraphError(
            f"the neighbor graph has {n_comp} disconnected components; increase "
            "`neighbors` (or `radius`) or remove separate point clusters"
        )
    h = float(np.median(dist))
    weights = np.exp(-(dist**2) / (2 * h**2))
    return NeighborGraph(edges=edges, distances=dist, weights=weights, n_points=n)
