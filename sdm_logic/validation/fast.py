"""Fast path of the validation: SDM-L1+L2 solved for many samples at once.

Kept beside the solver on the strength of a measurement: it computes what
:meth:`~sdm_logic.solver.SparseDeformableModel.fit` computes (the same
minimizer, tested against it in ``tests/test_validation.py``) but stops
earlier at the same ``tol`` and takes no energy per iteration.
:func:`fista_l1l2` solves Eq. 5 by accelerated proximal gradient (FISTA with
adaptive restart).  Its step is the paper's alternation step; the momentum
changes only how fast the unique minimizer is reached.

Measured side by side in one process (``benchmarks/README.md``, "Validation
solver"; ``tol = 1e-4``, 2 cores at load 10-15): on the full ``sdm validate``
workload (59 calls x 1000 samples, one run) 397 s here against 650 s for
``fit``; its 29 L1+L2 calls on an idle machine 62.6 s against 137.6 s
(medians of 3; 1367 against 1831 iterations);
1034 against 1330 iterations on 10 samples, 1183 against 1579 on 50
(where ``fit``, which keeps BLAS to one thread, was faster in wall time:
10.0 s against 16.5 s); on one sample of pipeline size (n = 4531) 16 against
28 iterations, 1.3-1.7x faster, as close to a ``tol = 1e-10`` solution.
SDM-L1 needs no twin: ``fit(method="l1")`` runs on a factorization at
another ``lam`` (the ADMM penalty, :data:`~.experiments.L1_ADMM_PENALTY`).
"""

from __future__ import annotations

import numpy as np

from ..solver import NormalSystem
from ..solver.iterations import shrink

__all__ = ["fista_l1l2"]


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
