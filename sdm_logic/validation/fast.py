"""Fast path of the validation: SDM-L1+L2 and SDM-L1 solved faster for many samples.

Kept apart from the solver on purpose: it computes exactly what
:meth:`~sdm_logic.solver.SparseDeformableModel.fit` computes (tested against
it in ``tests/test_validation.py``) and exists only because Fig. 2 needs
thousands of samples per setting.

- :func:`fista_l1l2` solves Eq. 5 by accelerated proximal gradient (FISTA with
  adaptive restart) instead of the plain alternation of Eq. 6-8.  Its step is
  the paper's alternation step; the momentum changes only how fast the unique
  minimizer is reached, which matters for small ``gamma`` where the plain
  scheme needs thousands of iterations.
- :func:`admm_l1` solves Eq. 4 with any weight ``lam`` by the solver's own
  ADMM, with the penalty taken from the factorization it is given instead of
  from ``lam`` (the solver's ``rho / 2 = lam`` is slow for small ``lam``).
"""

from __future__ import annotations

import numpy as np

from ..solver import NormalSystem
from ..solver.iterations import shrink, solve_l1

__all__ = ["fista_l1l2", "admm_l1"]


def _observations(system: NormalSystem, points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Observed control displacements ``Y`` (3m, S), one column per sample, mm."""
    disp = np.asarray(targets, dtype=float) - points[system.control_idx]
    return np.ascontiguousarray(np.transpose(disp, (1, 2, 0)).reshape(-1, len(disp)))


def fista_l1l2(
    system: NormalSystem,
    points: np.ndarray,
    targets: np.ndarray,
    gamma: float,
    *,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Positions minimizing Eq. 5 for many samples, by FISTA with adaptive restart.

    Eliminating ``T`` leaves ``lam [(y + e)^T (I - H) (y + e) + gamma |e|_1]``
    in the outlier vector ``e`` (``H = G_c``); its proximal-gradient step with
    step ``1 / (2 lam)`` is the alternation of Eq. 6-8,
    ``e <- shrink(H (y + e) - y, gamma / 2)``.  FISTA takes that step from an
    extrapolated point and restarts the momentum of a sample whenever it points
    uphill (O'Donoghue and Candes 2015).  Stops when every sample's step is
    below ``1e-2 tol sqrt(3m) max|y|``, the rule the solver's ADMM uses.

    Parameters
    ----------
    system : NormalSystem
        Factorized system of a fully observed control set.
    points : ndarray of shape (n, 3)
        Reference positions, mm.
    targets : ndarray of shape (S, m, 3)
        Observed control positions, mm.
    gamma : float
        Sparsity weight, mm (> 0).
    tol : float
        Relative tolerance.
    max_iter : int
        Iteration cap.

    Returns
    -------
    positions : ndarray of shape (S, n, 3)
        Deformed positions, mm.
    outliers : ndarray of shape (S, m, 3)
        Sparse gross-error estimate ``e``, mm (as :attr:`Fit.outliers`).
    n_iter : int
        Iterations run.
    converged : bool
        Whether every sample met the stopping rule.

    References
    ----------
    Yu et al., IPMI 2013, Eq. 5-8; Beck and Teboulle, SIAM J. Imaging Sci. 2009.
    """
    Y = _observations(system, points, targets)
    limit = 1e-2 * tol * np.sqrt(Y.shape[0]) * np.maximum(np.abs(Y).max(axis=0), 1e-12)
    e = np.zeros_like(Y)
    w = e
    t = np.ones(Y.shape[1])
    converged, n_iter = False, 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (n_iter is returned)
        e_new = shrink(system.predict(Y + w) - Y, gamma / 2, None)
        step = e_new - w
        if np.all(np.linalg.norm(step, axis=0) <= limit):
            e, converged = e_new, True
            break
        uphill = np.einsum("qr,qr->r", step, e_new - e) < 0
        t_new = np.where(uphill, 1.0, (1 + np.sqrt(1 + 4 * t**2)) / 2)
        beta = np.where(uphill, 0.0, (t - 1) / t_new)
        w = e_new + beta * (e_new - e)
        e, t = e_new, t_new
    outliers = np.transpose(e.reshape(-1, 3, e.shape[1]), (2, 0, 1))
    return points + system.displacements(Y + e), outliers, n_iter, converged


def admm_l1(
    system: NormalSystem,
    points: np.ndarray,
    targets: np.ndarray,
    lam: float,
    *,
    tol: float,
    max_iter: int,
) -> tuple[np.ndarray, int, bool]:
    """Positions minimizing Eq. 4, ``||K T||^2 + lam ||D_c T - V'_c||_1``, for many samples.

    ADMM on ``z = D_c T - V'_c`` with penalty ``rho`` has the T-step
    ``min ||K T||^2 + (rho / 2) ||D_c T - V'_c - z + u||^2`` and the z-step
    ``shrink(., lam / rho)``.  :func:`~sdm_logic.solver.iterations.solve_l1`
    takes ``rho / 2`` from the factorization's stiffness ``system.lam``, so
    giving it the entry weight ``lam / system.lam`` solves Eq. 4 with weight
    ``lam`` and ``rho / 2 = system.lam`` (same minimizer; the penalty only sets
    the speed: see :data:`~sdm_logic.validation.experiments.L1_ADMM_PENALTY`).

    Parameters
    ----------
    system : NormalSystem
        Factorized system of a fully observed control set (any ``lam``).
    points : ndarray of shape (n, 3)
        Reference positions, mm.
    targets : ndarray of shape (S, m, 3)
        Observed control positions, mm.
    lam : float
        Weight of the L1 term of Eq. 4, mm (> 0).
    tol : float
        Relative tolerance (the solver's ADMM stopping rule).
    max_iter : int
        Iteration cap.

    Returns
    -------
    positions : ndarray of shape (S, n, 3)
        Deformed positions, mm.
    n_iter : int
        Iterations run.
    converged : bool
        Whether the stopping rule was met.

    References
    ----------
    Yu et al., IPMI 2013, Eq. 4; Boyd et al., Found. Trends Mach. Learn. 2011, Sec. 6.
    """
    Y = _observations(system, points, targets)
    sol = solve_l1(system, Y, lam / system.lam, None, tol=tol, max_iter=max_iter)
    return points + system.displacements(sol.S), len(sol.energy), sol.converged
