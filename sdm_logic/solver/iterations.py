"""The three estimators on a factorized :class:`~sdm_logic.solver.system.NormalSystem`.

All iterations run in *observation space*: vectors of shape ``(q, r)`` with one
row per observed direction and one column per frame or sample.  Each step needs
one call of ``system.predict`` (a triangular solve, or a dense product once the
response operator is formed), never a new factorization.

References
----------
Yu, Zhang, Huang, Metaxas, Axel. Sparse Deformable Models with Application to
Cardiac Motion Analysis. IPMI 2013: Eq. 3 (LDM), Eq. 4 (L1), Eq. 5-8 (L1+L2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .system import NormalSystem

__all__ = ["Solution", "solve_ldm", "solve_l1l2", "solve_l1", "shrink"]


@dataclass
class Solution:
    """Observation-space result of one estimator.

    Attributes
    ----------
    S : ndarray of shape (q, r)
        Observation vectors whose least-squares fit is the answer
        (``Y + e`` for L1+L2, ``Y + z - u`` for ADMM, ``Y`` for LDM).
    P : ndarray of shape (q, r)
        Model observations at the answer.
    e : ndarray of shape (q, r)
        Sparse error estimate (zeros for LDM).
    energy : ndarray of shape (n_iter,)
        Objective after every iteration, summed over columns.
    converged : bool
        Whether the stopping rule was met before ``max_iter``.
    """

    S: np.ndarray
    P: np.ndarray
    e: np.ndarray
    energy: np.ndarray
    converged: bool


def shrink(r: np.ndarray, tau: np.ndarray, groups: np.ndarray | None) -> np.ndarray:
    """Soft thresholding (Eq. 8) or, with ``groups``, block soft thresholding.

    Parameters
    ----------
    r : ndarray of shape (q, r)
        Residuals.
    tau : ndarray broadcastable to (q, r)
        Thresholds (``gamma / 2`` for Eq. 7; 0 for a missing observation,
        whose residual the error term then absorbs whole; inf for no error).
        With ``groups`` the threshold of a group is that of its first row.
    groups : ndarray of shape (g,) or None
        Start row of every group (control point) of consecutive rows; the rows
        of a group shrink together by their Euclidean norm.
    """
    tau = np.broadcast_to(tau, r.shape)
    if groups is None:
        return np.sign(r) * np.maximum(np.abs(r) - tau, 0.0)
    norms = _group_norms(r, groups)
    with np.errstate(invalid="ignore"):
        scale = np.maximum(1.0 - tau[groups] / np.maximum(norms, 1e-300), 0.0)
    return r * np.repeat(scale, np.diff(np.append(groups, len(r))), axis=0)


def _group_norms(r: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Euclidean norm of every group of rows, (g, r)."""
    return np.sqrt(np.add.reduceat(r**2, groups, axis=0))


def _penalty(e: np.ndarray, weight: np.ndarray, groups: np.ndarray | None) -> np.ndarray:
    """Weighted L1 (or group L2,1) norm of every column, (r,); zero entries cost nothing."""
    weight = np.broadcast_to(weight, e.shape)
    if groups is None:
        mag, w = np.abs(e), weight
    else:
        mag, w = _group_norms(e, groups), weight[groups]
    return np.where(mag > 0, w * mag, 0.0).sum(axis=0)


def solve_ldm(system: NormalSystem, Y: np.ndarray) -> Solution:
    """Laplacian deformable model, Eq. 3, all observations present: one least-squares solve."""
    P = system.predict(Y)
    energy = system.quadratic_min(Y, P).sum()
    return Solution(Y, P, np.zeros_like(Y), np.array([energy]), True)


def solve_l1l2(
    system: NormalSystem,
    Y: np.ndarray,
    tau: np.ndarray,
    groups: np.ndarray | None,
    *,
    tol: float,
    max_iter: int,
) -> Solution:
    """L2 + sparse outlier model, Eq. 5, by the alternating scheme of Eq. 6-8.

    Alternates the least-squares step (Eq. 6) with the soft threshold of the
    residual at ``tau = gamma / 2`` (Eq. 7-8).  Each pair of steps cannot
    increase the objective ``||K T||^2 + lam (||D_c T - V' - e||^2 + gamma
    ||e||_1)``.  The scheme is proximal gradient descent on ``e`` and converges
    linearly, so the iteration stops when the decrease still to come,
    extrapolated from the last two decreases, falls below ``tol`` relative to
    the objective in every column (see :func:`_remaining`).

    ``tau`` may vary per entry: 0 marks missing observations (no data term),
    ``inf`` entries carry no error term (plain least squares, used for LDM
    with missing observations).
    """
    lam = system.lam
    gamma = np.where(np.isfinite(tau), 2 * tau, 0.0)
    e = np.zeros_like(Y)
    energies, prev, prev_drop = [], None, None
    converged = False
    for _ in range(max_iter):
        S = Y + e
        P = system.predict(S)
        cols = system.quadratic_min(S, P) + lam * _penalty(e, gamma, groups)
        energies.append(cols.sum())
        e = shrink(P - Y, tau, groups)
        if prev is not None:
            drop = prev - cols
            if np.all(_remaining(drop, prev_drop) <= tol * np.abs(cols)):
                converged = True
                break
            prev_drop = drop
        prev = cols
    return Solution(S, P, e, np.array(energies), converged)


def _remaining(drop: np.ndarray, prev_drop: np.ndarray | None) -> np.ndarray:
    """Decrease still to come under linear convergence, per column.

    With decreases ``d_k`` shrinking by the ratio ``q = d_k / d_(k-1)`` the
    rest of the series is ``d_k q / (1 - q)``; the first step (no ratio yet)
    and ratios near 1 are bounded by ``d_k`` times a large factor, so they do
    not stop the iteration early.
    """
    if prev_drop is None:
        return np.where(drop > 0, np.inf, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.clip(np.where(prev_drop > 0, drop / prev_drop, 0.0), 0.0, 0.99)
    return np.maximum(drop, 0.0) * np.maximum(q / (1.0 - q), 1.0)


def solve_l1(
    system: NormalSystem,
    Y: np.ndarray,
    weight: np.ndarray,
    groups: np.ndarray | None,
    *,
    tol: float,
    max_iter: int,
    relax: float = 1.6,
) -> Solution:
    """L1 model, Eq. 4, by ADMM on the residual ``z = D_c T - V'``.

    With the penalty ``rho_admm / 2 = lam`` the T-update of ADMM is exactly the
    least-squares problem of the shared normal matrix, so no other
    factorization is needed.  The z-update is a soft threshold at 1/2 (block
    threshold with ``groups``); over-relaxation ``relax`` in (1, 2) speeds it
    up (Boyd et al. 2011, Sec. 3.4.3).  Stops when the primal residual
    ``||P - Y - z||`` and the dual residual ``||z - z_prev||`` both fall below
    ``tol / 100`` relative to the size of the observations: measured against a
    conic solver, this leaves a relative objective error of about ``tol / 25``.
    ``weight`` (broadcastable to ``Y``) is 1 for observed and 0 for missing
    entries, which then carry no data term.
    """
    lam = system.lam
    z = np.zeros_like(Y)
    u = np.zeros_like(Y)
    energies = []
    limit = 1e-2 * tol * np.sqrt(Y.shape[0]) * max(float(np.abs(Y).max()), 1e-12)
    converged = False
    for _ in range(max_iter):
        S = Y + z - u
        P = system.predict(S)
        obj = system.quadratic_min(S, P) - lam * np.sum((P - S) ** 2, axis=0)
        energies.append(float((obj + lam * _penalty(P - Y, weight, groups)).sum()))
        Pr = relax * P + (1.0 - relax) * (Y + z)
        z_prev = z
        z = shrink(Pr - Y + u, 0.5 * weight, groups)
        u = u + Pr - Y - z
        r_pri = np.linalg.norm(P - Y - z, axis=0)
        r_dual = np.linalg.norm(z - z_prev, axis=0)
        if np.all(r_pri <= limit) and np.all(r_dual <= limit):
            converged = True
            break
    return Solution(S, P, P - Y, np.array(energies), converged)
