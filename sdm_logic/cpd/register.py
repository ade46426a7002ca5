"""Rigid, affine and non-rigid CPD (Myronenko and Song 2010, Figs. 2-4)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.distance import cdist

from .._checks import check_positive
from ..errors import InputError
from ._em import (
    _centered_moments,
    _check_iter,
    _converged,
    _em_linear,
    _initial_sigma2,
    _Posterior,
    _Problem,
    _sigma2_floor,
)
from .transforms import AffineTransform, CPDResult, NonrigidTransform, RigidTransform

__all__ = ["register_rigid", "register_affine", "register_nonrigid"]


def register_rigid(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    scale: bool = True,
    w: float = 0.0,
    x_labels: np.ndarray | None = None,
    y_labels: np.ndarray | None = None,
    sigma2: float | None = None,
    max_iter: int = 150,
    tol: float = 1e-8,
    sigma2_min: float | None = None,
) -> CPDResult:
    """Rigid (optionally similarity) CPD registration of ``Y`` onto ``X``.

    Parameters
    ----------
    X : ndarray of shape (N, D)
        Fixed data points.
    Y : ndarray of shape (M, D)
        Moving points (mixture centroids).
    scale : bool, default True
        Estimate an isotropic scale ``s``; ``False`` keeps ``s = 1``.
    w : float, default 0
        Weight of the uniform outlier component, in [0, 1).
    x_labels, y_labels : ndarray of int, optional
        Point labels; data points are explained only by centroids with the same label.
    sigma2 : float, optional
        Initial variance; default the mean squared distance over all pairs / D.
    max_iter : int, default 150
        Maximum EM iterations.
    tol : float, default 1e-8
        Convergence test on the relative change of the EM objective.
    sigma2_min : float, optional
        Stop once ``sigma2`` falls below this (the point sets coincide); default
        1e-14 times the mean squared radius of ``X``.

    Returns
    -------
    CPDResult
        With a :class:`RigidTransform`.

    References
    ----------
    Myronenko and Song 2010, Fig. 2.
    """
    prob = _Problem(X, Y, w, x_labels, y_labels)

    def mstep(post: _Posterior):
        mu_x, mu_y, A, Syy, xx = _centered_moments(prob, post)
        U, _, Vt = np.linalg.svd(A)
        C = np.eye(prob.D)
        C[-1, -1] = np.linalg.det(U @ Vt)
        R = U @ C @ Vt
        tr_ar = float(np.trace(A.T @ R))
        s = tr_ar / float(np.trace(Syy)) if scale else 1.0
        t = mu_x - s * R @ mu_y
        s2 = (xx - 2 * s * tr_ar + s**2 * float(np.trace(Syy))) / (post.Np * prob.D)
        return RigidTransform(R=R, s=s, t=t), s2

    def to_raw(tr: RigidTransform) -> RigidTransform:
        t = prob.center + prob.unit * tr.t - tr.s * tr.R @ prob.center
        return RigidTransform(R=tr.R, s=tr.s, t=t)

    return _em_linear(prob, mstep, to_raw, sigma2, max_iter, tol, sigma2_min)


def register_affine(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    w: float = 0.0,
    x_labels: np.ndarray | None = None,
    y_labels: np.ndarray | None = None,
    sigma2: float | None = None,
    max_iter: int = 150,
    tol: float = 1e-8,
    sigma2_min: float | None = None,
) -> CPDResult:
    """Affine CPD registration of ``Y`` onto ``X``.

    Parameters are those of :func:`register_rigid` (without ``scale``).

    Returns
    -------
    CPDResult
        With an :class:`AffineTransform`.

    References
    ----------
    Myronenko and Song 2010, Fig. 3.
    """
    prob = _Problem(X, Y, w, x_labels, y_labels)

    def mstep(post: _Posterior):
        mu_x, mu_y, A, Syy, xx = _centered_moments(prob, post)
        B = np.linalg.solve(Syy.T, A.T).T  # A Syy^-1
        t = mu_x - B @ mu_y
        s2 = (xx - float(np.trace(A @ B.T))) / (post.Np * prob.D)
        return AffineTransform(B=B, t=t), s2

    def to_raw(tr: AffineTransform) -> AffineTransform:
        return AffineTransform(B=tr.B, t=prob.center + prob.unit * tr.t - tr.B @ prob.center)

    return _em_linear(prob, mstep, to_raw, sigma2, max_iter, tol, sigma2_min)


def _low_rank_kernel(
    G: np.ndarray, rank: int, seed: int, checkpoint: Callable[[], None]
) -> tuple[np.ndarray, np.ndarray]:
    """Leading eigenpairs ``(Q (M, k), lam (k,))`` of a PSD kernel matrix, randomized.

    Range finder with two power iterations (Halko, Martinsson and Tropp 2011,
    Alg. 4.4), seeded by ``seed``; ``checkpoint()`` runs after each product with ``G``.
    """
    rng = np.random.default_rng(seed)
    M = G.shape[0]
    Z = G @ rng.standard_normal((M, min(M, rank + 10)))
    checkpoint()
    for _ in range(2):
        Z, _ = np.linalg.qr(Z)
        Z = G @ Z
        checkpoint()
    Q0, _ = np.linalg.qr(Z)
    lam, U = np.linalg.eigh(Q0.T @ G @ Q0)
    order = np.argsort(lam)[::-1][:rank]
    lam, Q = lam[order], Q0 @ U[:, order]
    keep = lam > 1e-12 * lam[0]
    return Q[:, keep], lam[keep]


def register_nonrigid(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    beta: float,
    lam: float = 2.0,
    w: float = 0.0,
    x_labels: np.ndarray | None = None,
    y_labels: np.ndarray | None = None,
    rank: int | None = None,
    seed: int = 0,
    sigma2: float | None = None,
    max_iter: int = 150,
    tol: float = 1e-6,
    sigma2_min: float | None = None,
    callback: Callable[[int], None] | None = None,
) -> CPDResult:
    """Non-rigid (coherent) CPD registration of ``Y`` onto ``X``.

    The displacement field is ``v(z) = sum_m G(z, y_m) W_m`` with a Gaussian
    kernel of width ``beta``, regularized by ``lam/2 tr(W^T G W)`` (motion
    coherence), in the normalized coordinates of the module docstring, so
    ``lam`` is dimensionless as in [1]_.

    Parameters
    ----------
    X : ndarray of shape (N, D)
        Fixed data points.
    Y : ndarray of shape (M, D)
        Moving points (mixture centroids).
    beta : float
        Kernel width, units of the points (e.g. mm).
    lam : float, default 2
        Smoothness weight (larger = stiffer).
    w, x_labels, y_labels, sigma2, max_iter, sigma2_min
        As in :func:`register_rigid`.
    rank : int, optional
        Use the ``rank`` leading eigenvectors of the kernel matrix (fast, Sec. 5
        of [1]_); default: the exact kernel (an ``(M, M)`` solve per iteration).
    seed : int, default 0
        Seed of the randomized eigendecomposition (``rank`` given).
    tol : float, default 1e-6
        Convergence test on the relative change of the EM objective.
    callback : callable, optional
        ``callback(0)`` at the set-up checkpoints (kernel built, each product of
        its low-rank form), then ``callback(k)`` after EM iteration ``k``; an
        exception it raises (e.g. a cancellation) aborts the registration.

    Returns
    -------
    CPDResult
        With a :class:`NonrigidTransform`.

    References
    ----------
    .. [1] Myronenko and Song 2010, Fig. 4 and Sec. 5.
    """
    check_positive(beta, "beta (kernel width)")
    check_positive(lam, "lam (smoothness weight)")
    _check_iter(max_iter, tol)
    prob = _Problem(X, Y, w, x_labels, y_labels)
    Yn, unit = prob.Y, prob.unit
    def setup() -> None:
        if callback is not None:
            callback(0)

    G = np.exp(-cdist(Yn, Yn, "sqeuclidean") / (2 * (beta / unit) ** 2))
    setup()
    low = None if rank is None or rank >= len(Yn) else _low_rank_kernel(G, int(rank), seed, setup)
    floor = _sigma2_floor(prob, sigma2_min)
    s2 = _initial_sigma2(prob, sigma2)
    W = np.zeros_like(Yn)
    TY, obj, converged = Yn.copy(), [], False
    for _ in range(max_iter):
        post = prob.estep(TY, s2)
        if post.Np <= 0:
            raise InputError("no data point is explained by the moving points; check alignment")
        c = lam * s2
        rhs = post.PX - post.P1[:, None] * Yn  # (dP1 G + c I) W = PX - dP1 Y
        if low is None:
            W = np.linalg.solve(post.P1[:, None] * G + c * np.eye(len(Yn)), rhs)
            GW = G @ W
        else:
            Q, ev = low  # Woodbury on G ~ Q diag(ev) Q^T; keep W in span(Q) (Nystrom-consistent)
            inner = c * np.diag(1.0 / ev) + Q.T @ (post.P1[:, None] * Q)
            W = (rhs - post.P1[:, None] * (Q @ np.linalg.solve(inner, Q.T @ rhs))) / c
            W = Q @ (Q.T @ W)
            GW = Q @ (ev[:, None] * (Q.T @ W))
        TY = Yn + GW
        resid = prob.weighted_residual(post, TY)
        s2 = max(resid / (post.Np * prob.D), floor)
        energy = resid / (2 * s2) + 0.5 * post.Np * prob.D * np.log(s2)
        obj.append(energy + 0.5 * lam * np.sum(W * GW))
        if callback is not None:
            callback(len(obj))
        if _converged(obj, s2, tol, floor):
            converged = True
            break
    transform = NonrigidTransform(centers=prob.Y_raw, weights=W * unit, beta=float(beta))
    return CPDResult(
        transform, transform(prob.Y_raw), s2 * unit**2, len(obj), converged, np.asarray(obj)
    )
