"""EM machinery shared by the CPD variants: validation, E-step, convergence."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .._checks import check_points, check_positive
from ..errors import InputError, ParameterError
from .transforms import CPDResult

_EXP_MAX = 700.0  # exp() overflows float64 beyond ~709
_CUTOFF = 37.0  # exp(-37) < 1e-16: pairs beyond sqrt(2 sigma2 * _CUTOFF) are negligible
_SPARSE_RADIUS = 0.3  # use the sparse E-step below this cut-off radius (normalized units)


@dataclass
class _Posterior:
    """Sufficient statistics of one E-step."""

    P1: np.ndarray  # (M,) sum over data
    Pt1: np.ndarray  # (N,) sum over centroids
    PX: np.ndarray  # (M, D)
    Np: float


class _Problem:
    """Validated inputs and the E-step shared by the three variants."""

    def __init__(self, X, Y, w, x_labels, y_labels):
        X = check_points(X, "X", dim=None)
        Y = check_points(Y, "Y", dim=None)
        if X.shape[1] != Y.shape[1]:
            raise InputError(
                f"X and Y must have the same dimension, got {X.shape[1]} and {Y.shape[1]}"
            )
        # work in coordinates centered on X, scaled to unit RMS radius of X
        self.Y_raw = Y
        self.center = X.mean(axis=0)
        self.unit = float(np.sqrt(np.mean(np.sum((X - self.center) ** 2, axis=1)))) or 1.0
        self.X = (X - self.center) / self.unit
        self.Y = (Y - self.center) / self.unit
        if not 0.0 <= w < 1.0:
            raise ParameterError(f"w (outlier weight) must be in [0, 1), got {w}")
        self.w = float(w)
        self.D = self.X.shape[1]
        xl = _check_labels(x_labels, len(self.X), "x_labels")
        yl = _check_labels(y_labels, len(self.Y), "y_labels")
        missing = set(np.unique(xl)) - set(np.unique(yl))
        if missing:
            raise InputError(
                f"x_labels {sorted(missing)} have no moving point with that label in y_labels; "
                "every data label needs at least one centroid"
            )
        # one block of the posterior per label: (centroid rows, data columns, log outlier ratio)
        # with the uniform-component weight w/(1-w) * M_c / N_c (times (2 pi sigma2)^(D/2))
        self.blocks = []
        for c in np.unique(xl):
            yi, xi = np.flatnonzero(yl == c), np.flatnonzero(xl == c)
            ratio = np.log(self.w / (1 - self.w) * len(yi) / len(xi)) if self.w > 0 else None
            self.blocks.append((yi, xi, ratio))

    def initial_sigma2(self, TY: np.ndarray) -> float:
        """Mean squared distance over all (same-label) pairs, divided by D."""
        total = sum(cdist(TY[yi], self.X[xi], "sqeuclidean").sum() for yi, xi, _ in self.blocks)
        pairs = sum(len(yi) * len(xi) for yi, xi, _ in self.blocks)
        return float(total / pairs / self.D)

    def estep(self, TY: np.ndarray, sigma2: float) -> _Posterior:
        """Posterior sums for centroids ``TY`` at variance ``sigma2``.

        Pairs farther apart than ``_CUTOFF`` standard deviations beyond a data
        point's nearest centroid have posterior < 1e-16 of that centroid's and
        are skipped (sparse path) once that radius is small against the point sets.
        """
        P1, Pt1 = np.zeros(len(TY)), np.zeros(len(self.X))
        PX = np.zeros_like(TY)
        block = _block_sparse if np.sqrt(2 * sigma2 * _CUTOFF) < _SPARSE_RADIUS else _block_dense
        for yi, xi, ratio in self.blocks:
            log_c = None
            if ratio is not None:  # log of the uniform term, before the dmin shift
                log_c = ratio + 0.5 * self.D * np.log(2 * np.pi * sigma2)
            P1[yi], Pt1[xi], PX[yi] = block(TY[yi], self.X[xi], sigma2, log_c)
        return _Posterior(P1=P1, Pt1=Pt1, PX=PX, Np=float(P1.sum()))

    def weighted_residual(self, post: _Posterior, TY: np.ndarray) -> float:
        """``sum_mn P[m, n] |x_n - TY_m|^2`` from the E-step sums."""
        return float(
            post.Pt1 @ np.einsum("nd,nd->n", self.X, self.X)
            - 2 * np.sum(post.PX * TY)
            + post.P1 @ np.einsum("md,md->m", TY, TY)
        )


def _block_dense(TY, X, sigma2, log_c):
    """Posterior sums of one label block over all pairs: ``(P1, Pt1, PX)``."""
    d2 = cdist(TY, X, "sqeuclidean")
    dmin = d2.min(axis=0)
    # numerically stable: scale numerator and denominator by exp(dmin / (2 sigma2))
    K = np.exp((dmin - d2) / (2 * sigma2), out=d2)
    den = K.sum(axis=0)
    if log_c is not None:
        den += np.exp(np.minimum(log_c + dmin / (2 * sigma2), _EXP_MAX))
    K /= den
    return K.sum(axis=1), K.sum(axis=0), K @ X


def _block_sparse(TY, X, sigma2, log_c):
    """Posterior sums of one label block over the pairs within the cut-off.

    Every data point keeps its nearest centroid and all centroids with
    ``d^2 <= dmin^2 + 2 sigma2 _CUTOFF``.
    """
    tree = cKDTree(TY)
    dist, _ = tree.query(X)
    hits = tree.query_ball_point(X, np.sqrt(dist**2 + 2 * sigma2 * _CUTOFF))
    cols = np.repeat(np.arange(len(X)), [len(h) for h in hits])
    rows = np.fromiter((i for h in hits for i in h), dtype=np.intp, count=len(cols))
    dmin = dist**2
    K = np.exp((dmin[cols] - np.sum((TY[rows] - X[cols]) ** 2, axis=1)) / (2 * sigma2))
    den = np.bincount(cols, weights=K, minlength=len(X))
    if log_c is not None:
        den += np.exp(np.minimum(log_c + dmin / (2 * sigma2), _EXP_MAX))
    K /= den[cols]
    P = coo_matrix((K, (rows, cols)), shape=(len(TY), len(X))).tocsr()
    return (
        np.bincount(rows, weights=K, minlength=len(TY)),
        np.bincount(cols, weights=K, minlength=len(X)),
        P @ X,
    )


def _check_labels(labels, n: int, name: str) -> np.ndarray:
    if labels is None:
        return np.zeros(n, dtype=int)
    lab = np.asarray(labels)
    if lab.shape != (n,) or not np.issubdtype(lab.dtype, np.integer):
        raise InputError(f"{name} must be an integer array of shape ({n},), got {lab.shape}")
    return lab


def _check_iter(max_iter: int, tol: float) -> None:
    if max_iter < 1:
        raise ParameterError(f"max_iter must be >= 1, got {max_iter}")
    check_positive(tol, "tol")


def _converged(obj: list[float], sigma2: float, tol: float, sigma2_min: float) -> bool:
    if sigma2 <= sigma2_min:
        return True
    if len(obj) < 2:
        return False
    return abs(obj[-1] - obj[-2]) <= tol * max(abs(obj[-2]), 1.0)


def _sigma2_floor(prob: _Problem, sigma2_min: float | None) -> float:
    """Variance floor in normalized units (default 1e-14 of the unit RMS radius squared)."""
    return 1e-14 if sigma2_min is None else float(sigma2_min) / prob.unit**2


def _initial_sigma2(prob: _Problem, sigma2: float | None) -> float:
    """Initial variance in normalized units."""
    if sigma2 is None:
        return prob.initial_sigma2(prob.Y)
    return check_positive(sigma2, "sigma2") / prob.unit**2


def _em_linear(prob: _Problem, mstep, to_raw, sigma2, max_iter, tol, sigma2_min):
    """EM loop of the rigid and affine variants.

    ``mstep(post)`` returns ``(transform, sigma2)`` in normalized coordinates;
    ``to_raw(transform)`` expresses a transform in the input coordinates.
    """
    _check_iter(max_iter, tol)
    floor = _sigma2_floor(prob, sigma2_min)
    TY = prob.Y.copy()
    s2 = _initial_sigma2(prob, sigma2)
    transform, obj, converged = None, [], False
    for _ in range(max_iter):
        post = prob.estep(TY, s2)
        if post.Np <= 0:
            raise InputError("no data point is explained by the moving points; check alignment")
        transform, s2_new = mstep(post)
        TY = transform(prob.Y)
        resid = prob.weighted_residual(post, TY)
        s2 = max(s2_new, floor)
        obj.append(resid / (2 * s2) + 0.5 * post.Np * prob.D * np.log(s2))
        if _converged(obj, s2, tol, floor):
            converged = True
            break
    raw = to_raw(transform)
    return CPDResult(raw, raw(prob.Y_raw), s2 * prob.unit**2, len(obj), converged, np.asarray(obj))


def _centered_moments(prob: _Problem, post: _Posterior):
    mu_x = prob.X.T @ post.Pt1 / post.Np
    mu_y = prob.Y.T @ post.P1 / post.Np
    A = post.PX.T @ prob.Y - post.Np * np.outer(mu_x, mu_y)  # X^T P^T Y, centered
    Syy = (prob.Y * post.P1[:, None]).T @ prob.Y - post.Np * np.outer(mu_y, mu_y)
    xx = float(post.Pt1 @ np.einsum("nd,nd->n", prob.X, prob.X) - post.Np * mu_x @ mu_x)
    return mu_x, mu_y, A, Syy, xx
