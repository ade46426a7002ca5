"""Sparse Cholesky by geometric nested dissection and dense multifrontal elimination.

The normal matrix of the model couples the 4 x 4 blocks of neighboring points
only, so its graph is the point neighbor graph, and the points have
coordinates.  Recursive plane cuts give a nested-dissection ordering directly:
of a few candidate cuts of a point set along its principal axes, take the one
through the fewest graph edges, make a vertex separator of it by a minimum
vertex cover of the cut edges (Koenig), recurse on both halves.  The
elimination tree is the dissection tree; each tree node is eliminated as a
dense *frontal matrix* (Duff & Reid's multifrontal method) with LAPACK/BLAS-3
kernels, and the Schur complement it leaves (its *update matrix*) is added into
its parent's front.  Solves run the two triangular sweeps over the same tree,
many right-hand sides at once.

Measured against CHOLMOD's simplicial factorization (``cholespy``) on the
model's matrices: 3-4x faster factorization, 2-2.5x faster many-column solves
(``benchmarks/README.md``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.linalg.blas import dsyrk, dtrsm
from scipy.linalg.lapack import dpotrf
from scipy.sparse.csgraph import maximum_bipartite_matching
from threadpoolctl import ThreadpoolController

from ..errors import InputError, ObservabilityError

__all__ = ["NestedDissectionCholesky", "limited_blas"]

LEAF_POINTS = 32
"""Points per leaf of the dissection tree."""

BLAS_THREADS = 1
"""BLAS threads of the dense kernels.  One: the fronts are too small for threads to pay
off, and busy-waiting BLAS threads on a loaded machine made the factorization 10x slower
(``benchmarks/README.md``)."""

_BLAS = ThreadpoolController()


def limited_blas(threads: int = BLAS_THREADS) -> contextlib.AbstractContextManager:
    """Context manager running BLAS with ``threads`` (default :data:`BLAS_THREADS`) threads.

    Also makes results independent of the caller's thread settings (a threaded
    matrix product may round differently).
    """
    return _BLAS.limit(limits=threads, user_api="blas")


@dataclass
class _Front:
    """One node of the elimination tree.

    During the dissection ``own`` holds point indices; after the symbolic phase
    the front eliminates the permuted unknowns ``start:stop`` and its Schur
    complement reaches the later permuted unknowns ``update`` (sorted).
    ``L_oo`` (o, o) lower-triangular and ``L_uo`` (u, o) are its columns of the
    factor.
    """

    own: np.ndarray
    children: list[int] = field(default_factory=list)
    start: int = 0
    stop: int = 0
    update: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    L_oo: np.ndarray | None = None
    L_uo: np.ndarray | None = None


PROGRESS_INTERVAL = 0.25
"""Wall time, s, between two progress reports of a long solver loop."""


class Throttle:
    """Calls ``callback(fraction)`` at most every :data:`PROGRESS_INTERVAL` s (None: never).

    Long loops call it every step; an exception the callback raises (a
    cancellation) propagates out of the loop.
    """

    def __init__(self, callback: Callable[[float], None] | None):
        self.callback = callback
        self._last = time.monotonic()

    def __call__(self, fraction: float) -> None:
        if (self.callback is not None
                and time.monotonic() - self._last >= PROGRESS_INTERVAL):
            self.callback(fraction)
            self._last = time.monotonic()


def _vertex_cover(cross: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Minimum vertex cover of a bipartite graph (Koenig's theorem).

    ``cross`` (p, q) links left vertex ``i`` to right vertex ``j``; returns
    boolean masks of the covering left and right vertices.
    """
    match = maximum_bipartite_matching(cross, perm_type="column")  # right partner of each left
    owner = np.full(cross.shape[1], -1)
    owner[match[match >= 0]] = np.flatnonzero(match >= 0)
    cross_t = cross.T.tocsr()
    seen_left = match < 0  # alternating search from the unmatched left vertices
    seen_right = np.zeros(cross.shape[1], dtype=bool)
    frontier = seen_left
    while frontier.any():
        reach = (cross_t @ frontier.astype(float) > 0) & ~seen_right
        seen_right |= reach
        back = owner[reach]
        frontier = np.zeros_like(seen_left)
        frontier[back[back >= 0]] = True
        frontier &= ~seen_left
        seen_left = seen_left | frontier
    return ~seen_left, seen_right


CUTS = (0.4, 0.45, 0.5, 0.55, 0.6)
"""Fractions of the points on the left of the candidate cuts along each principal axis."""


def _bisect(coords: np.ndarray, adjacency: sp.csr_matrix, idx: np.ndarray) -> np.ndarray:
    """Small vertex separator of ``idx`` from plane cuts along its principal axes.

    Each candidate cut (three axes, fractions ``CUTS``) is scored by the
    number of edges it cuts; the best one becomes a vertex separator by a
    minimum vertex cover of its cut edges.  Returns ``(sep, right)`` stacked
    as a (2, len(idx)) boolean array over ``idx``.
    """
    x = coords[idx] - coords[idx].mean(axis=0)
    sub = adjacency[idx][:, idx].tocoo()
    best, best_cut = None, np.inf
    for axis in np.linalg.svd(x, full_matrices=False)[2]:
        rank = np.empty(len(idx), dtype=np.intp)
        rank[np.argsort(x @ axis, kind="stable")] = np.arange(len(idx))
        for frac in CUTS:
            right = rank >= int(frac * len(idx))  # ties split by rank, never empty
            cut = np.count_nonzero(right[sub.row] & ~right[sub.col])
            if cut < best_cut:
                best, best_cut = right, cut
    right = best
    left_i, right_i = np.flatnonzero(~right), np.flatnonzero(right)
    cover_l, cover_r = _vertex_cover(sub.tocsr()[left_i][:, right_i].tocsr())
    sep = np.zeros(len(idx), dtype=bool)
    sep[left_i[cover_l]] = True
    sep[right_i[cover_r]] = True
    return np.stack([sep, right])


def _kd_order(x: np.ndarray, size: int = 8) -> np.ndarray:
    """Order of points by recursive median splits along their widest axis (a k-d tree).

    Separator points in this order make the part of a separator next to any
    later subdomain a few contiguous runs, so updates are added by slices.
    """
    if len(x) <= size:
        return np.arange(len(x))
    axis = np.argmax(np.ptp(x, axis=0))
    order = np.argsort(x[:, axis], kind="stable")
    half = len(x) // 2
    lo, hi = order[:half], order[half:]
    return np.concatenate([lo[_kd_order(x[lo], size)], hi[_kd_order(x[hi], size)]])


def _dissect(coords: np.ndarray, adjacency: sp.csr_matrix, leaf: int) -> list[_Front]:
    """Nested-dissection tree of the points, fronts in postorder (children first).

    ``own`` holds *point* indices here; the caller expands them to unknowns.
    """
    fronts: list[_Front] = []

    def visit(idx: np.ndarray) -> int:
        if len(idx) == 0:
            return -1
        if len(idx) <= leaf:
            fronts.append(_Front(own=idx))
            return len(fronts) - 1
        sep, right = _bisect(coords, adjacency, idx)
        children = [visit(idx[~right & ~sep]), visit(idx[right & ~sep])]
        own = idx[sep][_kd_order(coords[idx[sep]])]
        fronts.append(_Front(own=own, children=[c for c in children if c >= 0]))
        return len(fronts) - 1

    visit(np.arange(len(coords)))
    return fronts


def _extend_add(F: np.ndarray, C: np.ndarray, pos: np.ndarray) -> None:
    """``F[pos, pos] += C`` on the lower triangle, by runs of consecutive positions.

    ``pos`` is increasing, so a child's update lands in a few contiguous
    blocks of its parent's front; adding them by slices avoids fancy indexing.
    """
    cut = np.flatnonzero(np.diff(pos) != 1) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [len(pos)]])
    for i, (a, b) in enumerate(zip(starts, stops, strict=True)):
        for c, d in zip(starts[: i + 1], stops[: i + 1], strict=True):
            F[pos[a] : pos[a] + b - a, pos[c] : pos[c] + d - c] += C[a:b, c:d]


class NestedDissectionCholesky:
    """Cholesky factor ``P A P^T = L L^T`` of a block-sparse SPD matrix over a point cloud.

    Parameters
    ----------
    A : sparse matrix of shape (b n, b n)
        Symmetric positive definite; unknowns ``b i .. b i + b - 1`` belong to
        point ``i`` and blocks couple neighboring points only.
    coords : ndarray of shape (n, 3)
        Point positions (any unit) used for the dissection.
    block : int, default 4
        Unknowns per point ``b``.
    leaf : int, default LEAF_POINTS
        Points per leaf of the dissection tree.
    progress : callable, optional
        ``progress(fraction of fronts eliminated)``, at most every 0.25 s; an
        exception it raises (a cancellation) aborts the factorization.

    Raises
    ------
    ObservabilityError
        If a pivot of the elimination is not positive (the matrix is singular:
        the observations do not determine every transform).
    """

    def __init__(
        self,
        A: sp.spmatrix,
        coords: np.ndarray,
        *,
        block: int = 4,
        leaf: int = LEAF_POINTS,
        progress: Callable[[float], None] | None = None,
    ) -> None:
        n = len(coords)
        if A.shape != (block * n, block * n):
            raise InputError(f"A has shape {A.shape}, expected {(block * n, block * n)}")
        self.shape = A.shape
        self.block = block
        coo = sp.coo_matrix(A)
        pattern = sp.csr_matrix(
            (np.ones(coo.nnz), (coo.row // block, coo.col // block)), shape=(n, n)
        )
        pattern.setdiag(0)
        pattern.eliminate_zeros()
        fronts = _dissect(np.asarray(coords, float), pattern, leaf)
        point_order = np.concatenate([f.own for f in fronts])
        rank = np.empty(n, dtype=np.intp)
        rank[point_order] = np.arange(n)
        self.perm = (block * point_order[:, None] + np.arange(block)).ravel()
        self._fronts = fronts
        self._symbolic(pattern, rank)
        with limited_blas():
            self._numeric(sp.csc_matrix(A)[self.perm][:, self.perm].tocsc(),
                          Throttle(progress))

    def _symbolic(self, pattern: sp.csr_matrix, rank: np.ndarray) -> None:
        """Update sets of every front (permuted unknowns), from the point graph."""
        b = self.block
        update_points: list[np.ndarray] = []
        start = 0
        for f in self._fronts:
            stop = start + len(f.own)
            cand = [rank[pattern[f.own].indices]] + [update_points[c] for c in f.children]
            pts = np.unique(np.concatenate(cand))
            update_points.append(pts[pts >= stop])
            f.start, f.stop = b * start, b * stop
            f.update = (b * update_points[-1][:, None] + np.arange(b)).ravel()
            start = stop

    def _numeric(self, A: sp.csc_matrix, progress: Throttle) -> None:
        """Multifrontal elimination of the lower triangle of the permuted matrix ``A``."""
        A = sp.tril(A, format="csc")
        local = np.full(A.shape[0], -1, dtype=np.intp)  # unknown -> row of the current front
        updates: dict[int, np.ndarray] = {}
        for t, f in enumerate(self._fronts):
            progress(t / len(self._fronts))
            o, u = f.stop - f.start, len(f.update)
            local[f.start : f.stop] = np.arange(o)
            local[f.update] = np.arange(o, o + u)
            F = np.zeros((o + u, o + u))
            lo, hi = A.indptr[f.start], A.indptr[f.stop]
            cols = np.repeat(np.arange(o), np.diff(A.indptr[f.start : f.stop + 1]))
            F[local[A.indices[lo:hi]], cols] = A.data[lo:hi]
            for c in f.children:
                if c in updates:  # a child with no later unknowns leaves no update
                    _extend_add(F, updates.pop(c), local[self._fronts[c].update])
            if o == 0:  # an empty separator (disconnected halves) passes the updates on
                if u:
                    updates[t] = F
                continue
            L_oo, info = dpotrf(F[:o, :o], lower=1, clean=1, overwrite_a=1)
            if info != 0:
                raise ObservabilityError(
                    "the normal matrix is singular: the control points do not determine "
                    "every transform; use a ridge > 0 or more control points"
                )
            L_uo = dtrsm(1.0, L_oo, F[o:, :o], side=1, lower=1, trans_a=1)
            if u:  # lower triangle only: the parent reads no upper triangle
                updates[t] = dsyrk(-1.0, L_uo, beta=1.0, c=F[o:, o:], lower=1, overwrite_c=1)
            f.L_oo, f.L_uo = L_oo, np.ascontiguousarray(L_uo)
        self._active = [f for f in self._fronts if f.stop > f.start]

    def inverse_gram(
        self, B: sp.spmatrix, progress: Callable[[float], None] | None = None
    ) -> np.ndarray:
        """``B^T A^-1 B`` for a sparse ``B`` whose columns each touch one point's unknowns.

        ``A^-1 = P^T L^-T L^-1 P``, so the result is ``W^T W`` with
        ``W = L^-1 P B``: the forward sweep only.  A column nonzero in one front
        stays zero outside that front and its ancestors, so each front sweeps
        only the columns of its subtree (a contiguous range once the columns are
        sorted by front) and adds its rows' share ``W_f^T W_f`` to the result:
        about a tenth of the work of :meth:`solve` on the dense columns of ``B``
        for the model's control points.

        Parameters
        ----------
        B : sparse matrix of shape (N, m)
            Every column's nonzeros lie in the unknowns of one point.
        progress : callable, optional
            ``progress(fraction of fronts swept)``, at most every 0.25 s; an
            exception it raises (a cancellation) aborts.

        Returns
        -------
        ndarray of shape (m, m)
            Symmetric positive semi-definite.
        """
        B = sp.csc_matrix(B)
        rank = np.empty(len(self.perm), dtype=np.intp)
        rank[self.perm] = np.arange(len(self.perm))
        owner = np.empty(len(self.perm), dtype=np.intp)  # permuted unknown -> its front
        for t, f in enumerate(self._fronts):
            owner[f.start : f.stop] = t
        if B.shape[0] != len(self.perm):
            raise InputError(f"B has {B.shape[0]} rows, expected {len(self.perm)}")
        first = np.diff(B.indptr) > 0
        col_front = np.full(B.shape[1], len(self._fronts))  # empty columns: no front
        col_front[first] = owner[rank[B.indices[B.indptr[:-1][first]]]]
        point = B.indices // self.block
        if np.any(point != np.repeat(point[B.indptr[:-1][first]], np.diff(B.indptr)[first])):
            raise InputError("B: the nonzeros of every column must lie in one point's unknowns")
        order = np.argsort(col_front, kind="stable")
        gram = np.zeros((B.shape[1], B.shape[1]))
        with limited_blas():
            self._gram_sweep(B[:, order], rank, col_front[order], gram, Throttle(progress))
        out = np.empty_like(gram)
        out[np.ix_(order, order)] = gram
        return out

    def _gram_sweep(self, B: sp.csc_matrix, rank: np.ndarray, col_front: np.ndarray,
                    gram: np.ndarray, progress: Throttle) -> None:
        """Forward sweep of the columns of ``B`` (sorted by front) into ``gram`` (in place)."""
        lo = np.arange(len(self._fronts))  # first front of every subtree (postorder)
        local = np.full(len(self.perm), -1, dtype=np.intp)
        updates: dict[int, tuple[int, np.ndarray]] = {}
        for t, f in enumerate(self._fronts):
            progress(t / len(self._fronts))
            for c in f.children:
                lo[t] = min(lo[t], lo[c])
            a, b = np.searchsorted(col_front, [lo[t], t + 1])
            o, u = f.stop - f.start, len(f.update)
            local[f.start : f.stop] = np.arange(o)
            local[f.update] = np.arange(o, o + u)
            X = np.zeros((o + u, b - a))
            own = B[:, np.searchsorted(col_front, t) : b].tocoo()
            X[local[rank[own.row]], own.col + (b - a - own.shape[1])] = own.data
            for c in f.children:
                if c in updates:
                    ca, U = updates.pop(c)
                    X[local[self._fronts[c].update], ca - a : ca - a + U.shape[1]] += U
            if o:
                y = dtrsm(1.0, f.L_oo, X[:o], lower=1)
                gram[a:b, a:b] += y.T @ y
                if u:
                    X[o:] -= f.L_uo @ y
            if u and b > a:
                updates[t] = (a, X[o:])

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve ``A x = b``.

        Parameters
        ----------
        b : ndarray of shape (N,) or (N, r)

        Returns
        -------
        x : ndarray, same shape as ``b``
        """
        with limited_blas():
            return self._solve(b)

    def _solve(self, b: np.ndarray) -> np.ndarray:
        vec = np.ndim(b) == 1
        x = np.asarray(b, dtype=float)[self.perm]
        if vec:
            x = x[:, None]
        fronts = self._active
        for f in fronts:  # forward: L y = P b
            y = dtrsm(1.0, f.L_oo, x[f.start : f.stop], lower=1)
            x[f.start : f.stop] = y
            if len(f.update):
                x[f.update] -= f.L_uo @ y
        for f in reversed(fronts):  # backward: L^T (P x) = y
            rhs = x[f.start : f.stop]
            if len(f.update):
                rhs -= f.L_uo.T @ x[f.update]
            x[f.start : f.stop] = dtrsm(1.0, f.L_oo, rhs, lower=1, trans_a=1)
        out = np.empty_like(x)
        out[self.perm] = x
        return out[:, 0] if vec else out
