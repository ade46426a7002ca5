"""Linear algebra of the sparse deformable model: ``K``, ``D``, observations, one factorization.

Unknowns are the per-point affine transforms ``T`` of shape ``(4n, 3)``
(Sec. 2 of the paper); the three output coordinates share the normal matrix
``A = K^T K + lam D_c^T D_c`` of size ``4n``, which is factorized **once** per
control set and ``lam``.  Homogeneous coordinates are taken in *normalized*
coordinates ``((x - c) / s, 1)``: a reparametrization of ``T`` that leaves
``K T`` and ``D T`` (every energy and deformed position) unchanged and cuts the
condition number of ``A`` by orders of magnitude
(``benchmarks/README.md``, *Solver conditioning*).

Everything the iterations need lives in control space.  With the factor, the
*response* ``G_c = lam D_c A^-1 D_c^T`` (m, m) maps control targets to fitted
control positions; it is formed when it fits in memory, from the forward
sweep of the factor over the sparse columns of ``D_c^T``
(:meth:`~sdm_logic.solver.multifrontal.NestedDissectionCholesky.inverse_gram`),
and then every iteration, frame and sample costs dense products only; the
positions of all points take one multi-column solve at the end.

Partial observations (a control point seen along ``k < 3`` orthonormal
directions ``B``, unseen along their complement ``N``) are exact without a
larger system: ``||B^T (x - y)||^2 = min_w ||x - (B B^T y + N w)||^2``, so the
unseen components ``w`` are extra unknowns of a full-observation problem.
Eliminating ``T`` leaves the quadratic ``lam u^T (I - H) u`` in
``u = B s + N w`` (``H = G_c`` per coordinate), minimized in closed form by
``w = -(N^T (I - H) N)^-1 N^T (I - H) B s``.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from ..errors import ObservabilityError, ParameterError
from ..graph import NeighborGraph
from .multifrontal import NestedDissectionCholesky, Throttle, limited_blas

__all__ = ["normalize", "build_K", "build_D", "NormalSystem"]

DENSE_BYTES = 512 * 2**20
"""Memory allowed for the dense response ``G_c`` (bytes)."""

OPERATOR_BLAS_THREADS = min(2, os.cpu_count() or 1)
"""BLAS threads of the two large products forming ``H_q`` (a triangular solve with
``p`` right-hand sides and ``W^T W``, ``q^2 p`` multiply-adds): unlike the many small
fronts and the iterations' products, one large call splits evenly.  On 2 cores, measured
(``benchmarks/README.md``): ``W^T W`` of the human phantom's size 5.8 s against 11.0 s at
load 7, the whole ``H_q`` 10.1-11.9 s against 11.6-12.3 s at load 5; ``H_q`` changes by
rounding (9e-19), the fitted positions by 6e-13 mm."""


def normalize(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Homogeneous coordinates of points centered and scaled to unit RMS radius.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        Positions, mm.

    Returns
    -------
    vh : ndarray of shape (n, 4)
        ``((x - c) / s, 1)``.
    c : ndarray of shape (3,)
        Centroid, mm.
    s : float
        RMS distance from the centroid, mm.
    """
    c = points.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((points - c) ** 2, axis=1))))
    vh = np.column_stack([(points - c) / s, np.ones(len(points))])
    return vh, c, s


def build_K(vh: np.ndarray, graph: NeighborGraph) -> sp.csr_matrix:
    """Internal-energy matrix ``K`` of Eq. 1-2, sparse ``(E, d n)``.

    Row ``e`` for the directed edge ``(i, j)`` is ``w_ij (v_i^T`` in block ``i``
    ``- v_i^T`` in block ``j)``, so ``(K T)_e = w_ij (T_i - T_j)^T v_i`` and
    ``||K T||^2`` is Eq. 1.  ``vh`` has ``d`` columns: 4 for the paper's
    ``(x, 1)``; any other embedding of the points works the same (the
    benchmarks measure one).
    """
    i, j = graph.edges.T
    n_edges, d = len(i), vh.shape[1]
    wv = graph.weights[:, None] * vh[i]  # (E, d)
    rows = np.repeat(np.arange(n_edges), 2 * d)
    cols = np.concatenate([d * i[:, None] + np.arange(d), d * j[:, None] + np.arange(d)], axis=1)
    vals = np.concatenate([wv, -wv], axis=1)
    return sp.csr_matrix(
        (vals.ravel(), (rows, cols.ravel())), shape=(n_edges, d * graph.n_points)
    )


def build_D(vh: np.ndarray, idx: np.ndarray | None = None) -> sp.csr_matrix:
    """Position matrix ``D`` (or its control rows ``D_c``), sparse ``(len(idx), d n)``.

    ``(D T)_r = T_{idx_r}^T v_{idx_r}``: the deformed position of point ``idx_r``.
    """
    n, d = vh.shape
    idx = np.arange(n) if idx is None else np.asarray(idx)
    rows = np.repeat(np.arange(len(idx)), d)
    cols = (d * idx[:, None] + np.arange(d)).ravel()
    return sp.csr_matrix((vh[idx].ravel(), (rows, cols)), shape=(len(idx), d * n))


def _complements(basis: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Unit vectors completing each control point's observed directions, (m, 3, 3).

    Slot ``j`` of point ``c`` holds an unobserved direction where ``mask`` is
    False (padding slots are filled first), zero otherwise.
    """
    m = len(basis)
    N = np.zeros((m, 3, 3))
    for k in range(1, 4):  # points with k observed directions, vectorized per k
        sel = np.flatnonzero(mask.sum(axis=1) == k)
        if k == 3 or sel.size == 0:
            continue
        Bk = np.stack([basis[c][:, mask[c]] for c in sel])  # (s, 3, k)
        proj = np.eye(3) - Bk @ np.swapaxes(Bk, 1, 2)
        u, _, _ = np.linalg.svd(proj)
        N[sel, :, : 3 - k] = u[:, :, : 3 - k]
    return N


class NormalSystem:
    """The factorized normal equations of Eq. 6 for one control set.

    Works with *displacement transforms* ``t = T - T_id`` (``T_id`` maps every
    point to itself and ``K T_id = 0``): for observed displacements ``s`` it
    solves ``min_t ||K t||^2 + lam ||B^T (D_c t) - s||^2 + rho ||t||^2``.  This
    is Eq. 6 shifted by the identity (same energies and positions);
    ``rho`` is a tiny ridge for numerical safety.

    Parameters
    ----------
    K : sparse (E, d n)
        Internal-energy matrix.
    vh : ndarray of shape (n, d)
        Normalized homogeneous coordinates (``d = 4``: ``(x, 1)``; a wider
        embedding keeps the point's coordinates ``x`` in its first three
        columns).
    control_idx : ndarray of shape (m,)
        Control point indices.
    basis : ndarray of shape (m, 3, k) or None
        Observed unit directions (zero columns are padding); None = x, y, z.
    lam : float
        Stiffness weight of the external energy.
    ridge : float
        Ridge relative to the mean diagonal of the normal matrix.
    dense : bool, optional
        Form the dense response ``G_c`` (default: when it fits in ``DENSE_BYTES``).
    progress : callable, optional
        ``progress(fraction)`` during the factorization (to 0.5), the dense
        response (to 0.9) and between the later dense steps, at most every
        0.25 s; an exception it raises (a cancellation) aborts.
    """

    def __init__(
        self,
        K: sp.csr_matrix,
        vh: np.ndarray,
        control_idx: np.ndarray,
        basis: np.ndarray | None,
        lam: float,
        ridge: float,
        dense: bool | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> None:
        n, m = len(vh), len(control_idx)
        self.n, self.m, self.lam = n, m, lam
        self.control_idx = control_idx
        self.partial = basis is not None
        if basis is None:
            basis = np.broadcast_to(np.eye(3), (m, 3, 3))
        self.mask = np.linalg.norm(basis, axis=1) > 0.5  # (m, k) observed slots
        obs_c, obs_slot = np.nonzero(self.mask)
        self.obs_point = obs_c  # (q,) control number of each observation, sorted
        self.directions = basis[obs_c, :, obs_slot]  # (q, 3)
        self.q = len(obs_c)
        # observation vectors are then plain (point, axis) displacements: no scatter/gather
        self._axis_aligned = self.q == 3 * m and np.array_equal(
            self.directions, np.tile(np.eye(3), (m, 1))
        )
        tick = Throttle(progress)
        self.D = build_D(vh)
        self.Dc = build_D(vh, control_idx)
        A = (K.T @ K + lam * (self.Dc.T @ self.Dc)).tocsr()
        self.rho = ridge * float(A.diagonal().mean())
        tick(0.0)
        half = None if progress is None else (lambda f: progress(0.5 * f))
        self._factor = NestedDissectionCholesky(A + self.rho * sp.eye(A.shape[0]), vh[:, :3],
                                                block=vh.shape[1], progress=half)
        fits = m * m * 8 <= DENSE_BYTES
        if dense is None:
            dense = fits
        if self.partial and not dense:
            raise ParameterError(
                f"{m} partially observed control points need a {m} x {m} dense response "
                f"(over {DENSE_BYTES // 2**20} MB): use fewer control points"
            )
        self.Gc: np.ndarray | None = None
        if dense:
            self.Gc = lam * self._factor.inverse_gram(
                self.Dc.T, None if progress is None else lambda f: progress(0.5 + 0.4 * f))
        self._unseen = bool(np.any(self.mask.sum(axis=1) < 3))
        if self._unseen:
            tick(0.9)
            self._prepare_unseen(basis)
            tick(0.95)
        self.Hq: np.ndarray | None = None
        if dense and not self._axis_aligned and self.q**2 * 8 <= DENSE_BYTES:
            self._form_observation_operator()

    def _solve(self, b: np.ndarray) -> np.ndarray:
        """Solve ``A x = b`` for ``b`` of shape (d n, r): d = 4 for the paper's transforms."""
        return self._factor.solve(b)

    def _prepare_unseen(self, basis: np.ndarray) -> None:
        N = _complements(basis, self.mask)
        un_c, un_slot = np.nonzero(np.linalg.norm(N, axis=1) > 0.5)
        self._un_point = un_c
        self._un_dirs = N[un_c, :, un_slot]  # (p, 3)
        # M = N^T (I - H) N with H = Gc per coordinate
        M = np.eye(len(un_c)) - self._coupling(un_c, self._un_dirs, un_c, self._un_dirs)
        try:
            self._M = la.cho_factor(M)
        except la.LinAlgError:
            raise ObservabilityError(
                "the unobserved (through-plane) motion of some control points is not "
                "determined by the model; add observations from other planes"
            ) from None

    def _coupling(
        self, pa: np.ndarray, da: np.ndarray, pb: np.ndarray, db: np.ndarray
    ) -> np.ndarray:
        """Fit response between directions ``da`` at control points ``pa`` and ``db`` at ``pb``.

        ``G_c[pa, pb] (da . db)``: ``H = G_c`` acts on each coordinate alike.
        """
        return self.Gc[np.ix_(pa, pb)] * (da @ db.T)

    def _form_observation_operator(self) -> None:
        """``H_q`` (q, q) with ``predict(S) = H_q S``: one product per iteration.

        ``H_q = B^T H B + Y M^-1 Y^T`` with ``Y = B^T H N`` (the unseen
        components ``w = M^-1 Y^T s`` eliminated, module docstring).
        """
        c, d = self.obs_point, self.directions
        Hq = self._coupling(c, d, c, d)
        if self._unseen:
            Y = self._coupling(c, d, self._un_point, self._un_dirs)
            L, lower = self._M
            with limited_blas(OPERATOR_BLAS_THREADS):
                W = la.solve_triangular(L, Y.T, lower=lower, trans="T" if not lower else 0,
                                        check_finite=False)
                Hq += W.T @ W  # numpy's A^T A: a symmetric rank-k update
        self.Hq = Hq

    @property
    def dense_observations(self) -> bool:
        """Whether :meth:`observation_block` is available (dense responses)."""
        return self.Hq is not None or (self.Gc is not None and not self._unseen)

    def observation_block(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Block ``H_q[rows][:, cols]`` of the observation-space fit.

        From ``H_q`` when it is formed, else from ``G_c`` (no component is
        unseen); needs :attr:`dense_observations`.
        """
        if self.Hq is not None:
            return self.Hq[np.ix_(rows, cols)]
        c, d = self.obs_point, self.directions
        return self._coupling(c[rows], d[rows], c[cols], d[cols])

    def reweighted(self, mu: float):
        """``predict`` of the fit with external weight ``mu`` instead of ``lam``, or None.

        In observation space the fit is ``H = lam (Q + lam I)^-1`` for the
        internal-energy form ``Q``, so ``H_mu = mu H (lam I + (mu - lam) H)^-1``
        (``mu > 0``; the matrix is SPD because ``0 <= H < I``): one dense
        Cholesky instead of a new sparse factorization.  Available with the
        dense responses only.

        Returns
        -------
        callable or None
            ``S (q, r) -> model observations (q, r)`` under weight ``mu``.
        """
        if self.Hq is not None:
            H = self.Hq
        elif self._axis_aligned and self.Gc is not None:
            H = self.Gc
        else:
            return None
        M = self.lam * np.eye(len(H)) + (mu - self.lam) * H
        Hmu = mu * la.cho_solve(la.cho_factor(M, check_finite=False), H, check_finite=False)
        if H is self.Hq:
            return lambda S: Hmu @ S
        m = self.m
        return lambda S: (Hmu @ S.reshape(m, -1)).reshape(S.shape)

    # -- control-space operators ---------------------------------------------
    def _respond(self, u: np.ndarray) -> np.ndarray:
        """Fitted control displacements ``H u`` for control targets ``u`` (m, 3, r)."""
        m, _, r = u.shape
        if self.Gc is not None:
            return (self.Gc @ u.reshape(m, 3 * r)).reshape(m, 3, r)
        rhs = self.lam * (self.Dc.T @ u.reshape(m, 3 * r))
        return (self.Dc @ self._solve(rhs)).reshape(m, 3, r)

    def _full_targets(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full 3D control targets ``u`` (m, 3, r) and their response ``H u``."""
        r = S.shape[1]
        if self._axis_aligned:
            u = S.reshape(self.m, 3, r)
        else:
            u = np.zeros((self.m, 3, r))
            np.add.at(u, self.obs_point, self.directions[:, :, None] * S[:, None, :])
        Hu = self._respond(u)
        if self._unseen:
            resid = u - Hu
            rhs = -np.einsum("pd,pdr->pr", self._un_dirs, resid[self._un_point])
            w = la.cho_solve(self._M, rhs, check_finite=False)
            un = np.zeros_like(u)
            np.add.at(un, self._un_point, self._un_dirs[:, :, None] * w[:, None, :])
            u = u + un
            Hu = Hu + self._respond(un)
        return u, Hu

    def predict(self, S: np.ndarray) -> np.ndarray:
        """Model observations, (q, r), for observed displacement vectors ``S`` (q, r)."""
        if self.Hq is not None:
            # H_q is symmetric as formed, so H_q S = (S^T H_q)^T: OpenBLAS runs this shape of a
            # few columns 13-30 % faster (benchmarks/README.md, "Session 9"; rounding 1e-15)
            return (S.T @ self.Hq).T
        _, Hu = self._full_targets(S)
        if self._axis_aligned:
            return Hu.reshape(self.q, -1)
        return np.einsum("qd,qdr->qr", self.directions, Hu[self.obs_point])

    def displacements(self, S: np.ndarray) -> np.ndarray:
        """Displacements of all points, (r, n, 3), mm, for ``S`` of shape (q, r)."""
        X = self.D @ self._transform_columns(S)
        return np.moveaxis(X.reshape(self.n, 3, S.shape[1]), 2, 0)

    def transforms(self, S: np.ndarray) -> np.ndarray:
        """Displacement transforms ``T - T_id`` in normalized coordinates, (r, d n, 3)."""
        t = self._transform_columns(S)
        return np.moveaxis(t.reshape(-1, 3, S.shape[1]), 2, 0)

    def _transform_columns(self, S: np.ndarray) -> np.ndarray:
        """The fitted transforms (d n, 3r) of observed displacement vectors ``S`` (q, r)."""
        u, _ = self._full_targets(S)
        return self._solve(self.lam * (self.Dc.T @ u.reshape(self.m, 3 * S.shape[1])))

    def quadratic_min(self, S: np.ndarray, P: np.ndarray) -> np.ndarray:
        """``min_t ||K t||^2 + lam ||B^T D_c t - s||^2 + rho ||t||^2`` per column, (r,).

        With ``P = predict(S)`` the normal equations give the minimum as
        ``lam s.(s - P)`` (module docstring), so no transform is needed.
        """
        return self.lam * np.einsum("qr,qr->r", S, S - P)
