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
import scipy.linalg as la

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


def solve_ldm(
    system: NormalSystem,
    Y: np.ndarray,
    missing: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    max_iter: int = 500,
    start: np.ndarray | None = None,
) -> Solution:
    """Laplacian deformable model, Eq. 3: one least-squares solve.

    ``missing`` (q, r) marks observations without a data term.  Their model
    values ``s_J`` must equal their own fit, ``s_J = (H_q s)_J``, so per column
    ``(I - H_JJ) s_J = H_JO y_O`` (O: the observed entries; a small dense
    system) fills them in exactly;
    ``e`` then holds the filled-in values.  Without the dense responses the
    missing entries are filled by the iterations of :func:`solve_l1l2`
    (``tau`` 0 on missing, inf on observed entries; ``tol``, ``max_iter``,
    ``start``: the first filled-in values).
    """
    S = Y.copy()
    if missing is not None and missing.any():
        if not system.dense_observations:
            tau = np.where(missing, 0.0, np.inf)
            return solve_l1l2(system, Y, tau, None, tol=tol, max_iter=max_iter, start=start)
        for col in np.flatnonzero(missing.any(axis=0)):
            J, seen = np.flatnonzero(missing[:, col]), np.flatnonzero(~missing[:, col])
            rhs = system.observation_block(J, seen) @ Y[seen, col]
            S[J, col] = np.linalg.solve(np.eye(len(J)) - system.observation_block(J, J), rhs)
    P = system.predict(S)
    energy = system.quadratic_min(S, P).sum()
    return Solution(S, P, S - Y, np.array([energy]), True)


def solve_l1l2(
    system: NormalSystem,
    Y: np.ndarray,
    tau: np.ndarray,
    groups: np.ndarray | None,
    *,
    tol: float,
    max_iter: int,
    start: np.ndarray | None = None,
) -> Solution:
    """L2 + sparse outlier model, Eq. 5, by the alternating scheme of Eq. 6-8, accelerated.

    Eliminating ``T`` leaves ``lam [(y + e)^T (I - H) (y + e) + gamma |e|_1]``
    in the outlier vector ``e``; the paper's alternation (least-squares step,
    Eq. 6, then the soft threshold of the residual at ``tau = gamma / 2``,
    Eq. 7-8) is its proximal-gradient step.  Here that step is taken from an
    extrapolated point (monotone FISTA, Beck & Teboulle 2009): a step is kept
    only if it does not raise the objective, otherwise the momentum restarts
    and the next step is the plain alternation from the last kept point, which
    cannot raise it either; so the energy never increases.  Because the
    model fit is linear in ``y + e``, the fit at the extrapolated point is the
    same combination of fits already computed: one least-squares solve per
    iteration, as in the plain alternation.  The columns (frames) are
    independent problems: each stops once its proximal step ``z - w`` is small
    against its energy, ``1e4 lam ||z - w||^2 <= tol |F|``, and later
    iterations fit only the columns still running; measured (``benchmarks/README.md``),
    ``tol = 1e-6`` then leaves the objective within 2e-11 relative and the
    positions within 4e-6 mm of a ``tol = 1e-13`` solution.  Once a column's
    support (its nonzero errors, the missing entries among them) has stayed the
    same for :data:`STABLE_SUPPORT` iterations, the minimizer with that support is
    solved for directly (:class:`_SupportStep`) and kept if it lowers the energy:
    on the human phantom 60 + 29 iterations instead of 178 + 145 for the two fits
    of ``sdm run``, and positions within 6e-4 mm of a ``tol = 1e-12`` solution
    instead of 9.8e-3 mm (``benchmarks/README.md``, "Session 10").

    ``tau`` may vary per entry: 0 marks missing observations (no data term),
    ``inf`` entries carry no error term (plain least squares, used for LDM
    with missing observations).  ``start`` (q, r) is the first iterate of ``e``
    (default zeros), e.g. the answer of a problem with nearly the same ``Y``:
    the problem is convex, so it changes the iterations, not the minimizer.
    """
    lam = system.lam
    tau = np.broadcast_to(tau, Y.shape)
    gamma = np.where(np.isfinite(tau), 2 * tau, 0.0)

    def energy(e: np.ndarray, P: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return (system.quadratic_min(Y[:, cols] + e, P)
                + lam * _penalty(e, gamma[:, cols], groups))

    every = np.arange(Y.shape[1])
    # kept point (no error on entries without an error term), its fit and energy per column
    x = np.zeros_like(Y) if start is None else np.where(np.isfinite(tau), start, 0.0)
    Px = system.predict(Y + x)
    Fx = energy(x, Px, every)
    x_prev, Px_prev = x.copy(), Px.copy()
    w, Pw = x.copy(), Px.copy()  # extrapolated point and its fit
    t = np.ones(Y.shape[1])
    plain = np.ones(Y.shape[1], dtype=bool)  # columns whose step starts at the kept point
    active = np.ones(Y.shape[1], dtype=bool)  # columns not yet converged
    energies = [Fx.sum()]
    step = _SupportStep(system, Y, tau) if groups is None and system.dense_observations else None
    for _ in range(max_iter - 1):
        c = np.flatnonzero(active)
        z = shrink(Pw[:, c] - Y[:, c], tau[:, c], groups)
        Pz = system.predict(Y[:, c] + z)
        Fz = energy(z, Pz, c)
        keep = (Fz <= Fx[c]) | plain[c]  # a plain step cannot raise the energy (beyond rounding)
        x_prev[:, c], Px_prev[:, c] = x[:, c], Px[:, c]
        x[:, c], Px[:, c] = np.where(keep, z, x[:, c]), np.where(keep, Pz, Px[:, c])
        Fx[c] = np.where(keep, Fz, Fx[c])
        energies.append(Fx.sum())
        # a column is done once its own proximal step is small: it is then left as it is
        active[c] = 1e4 * lam * np.sum((z - w[:, c]) ** 2, axis=0) > tol * np.abs(Fx[c])
        if not active.any():
            break
        _extrapolate(active, c, keep, t, plain, (x, x_prev, z, w), (Px, Px_prev, Pz, Pw))
        if step is not None:
            step.attempt(c, z, Pz, active, (x, Px, Fx, w, Pw, t, plain), energy)
    return Solution(Y + x, Px, x, np.array(energies), not active.any())


STABLE_SUPPORT = 2
"""Iterations a column's support must stay the same before :class:`_SupportStep` tries it:
on the human phantom (``benchmarks/README.md``, "Session 10") 1 and 2 cost the same CPU
time, 3 and 5 6 % more (later steps, more iterations)."""


class _SupportStep:
    """The exact minimizer of a column once its support has settled (an active-set step).

    With the nonzero entries ``A`` of the column's proximal point ``z`` and their
    signs ``s``, the minimizer with that support and those signs is ``z + d`` with
    ``(I - H)_AA d_A = -g_A - tau_A s_A``, ``g = (I - H)(y + z) = y + z - H (y + z)``
    (the optimality condition of Eq. 5 on ``A``; a dense Cholesky of the size of
    ``A``; missing entries, ``tau = 0``, are always in ``A``).  Where the signs and
    the thresholds off ``A`` hold there, it is the column's minimizer and the next
    proximal step leaves it (to rounding), so the usual stopping rule ends the column.
    A column is tried once per settled support, and its candidate is kept only where it
    lowers the column's energy (the momentum then restarts from it), so the energy
    still never increases whatever the candidate.  Needs the dense observation blocks
    and per-entry thresholds (no ``groups``).
    """

    def __init__(self, system: NormalSystem, Y: np.ndarray, tau: np.ndarray) -> None:
        self.system, self.Y, self.tau = system, Y, tau
        self.support = np.zeros(Y.shape, dtype=bool)  # each column's last proximal support
        self.stable = np.zeros(Y.shape[1], dtype=int)  # iterations it has stayed the same

    def attempt(self, c, z, Pz, active, state, energy) -> None:
        """Record the supports of the columns ``c`` (proximal points ``z``, fits ``Pz``)
        and step the active ones whose support has just settled.

        ``state`` is ``(x, Px, Fx, w, Pw, t, plain)`` of :func:`solve_l1l2`,
        updated in place where a candidate is kept; ``energy(e, P, cols)`` as there.
        """
        nz = z != 0
        same = np.all(nz == self.support[:, c], axis=0)
        self.stable[c] = np.where(same, self.stable[c] + 1, 0)
        self.support[:, c] = nz
        ready = np.flatnonzero(active[c] & (self.stable[c] == STABLE_SUPPORT) & nz.any(axis=0))
        steps = [(k, self._step(z[:, k], Pz[:, k], c[k])) for k in ready]
        steps = [(c[k], d) for k, d in steps if d is not None]
        if not steps:
            return
        cols = np.array([col for col, _ in steps])
        cand = np.stack([d for _, d in steps], axis=1)
        P = self.system.predict(self.Y[:, cols] + cand)
        F = energy(cand, P, cols)
        x, Px, Fx, w, Pw, t, plain = state
        better = F < Fx[cols]
        for kept, new in ((x, cand), (Px, P), (w, cand), (Pw, P)):
            kept[:, cols] = np.where(better, new, kept[:, cols])
        Fx[cols] = np.where(better, F, Fx[cols])
        t[cols] = np.where(better, 1.0, t[cols])
        plain[cols] |= better

    def _step(self, z: np.ndarray, Pz: np.ndarray, col: int) -> np.ndarray | None:
        """Candidate ``z + d`` of column ``col``, (q,); None if ``(I - H)_AA`` is not
        numerically positive definite."""
        A = np.flatnonzero(z)
        g = self.Y[A, col] + z[A] - Pz[A]
        M = -self.system.observation_block(A, A)
        M[np.diag_indices_from(M)] += 1.0
        try:
            factor = la.cho_factor(M, check_finite=False)
        except la.LinAlgError:
            return None
        out = z.copy()
        out[A] -= la.cho_solve(factor, g + self.tau[A, col] * np.sign(z[A]), check_finite=False)
        return out


def _extrapolate(active, c, keep, t, plain, points, fits) -> None:
    """FISTA momentum of the active columns ``c`` (in place): ``w`` and ``Pw`` from x, z.

    ``points`` and ``fits`` are ``(x, x_prev, z, w)`` and the same for the fits;
    ``z`` holds the columns ``c`` only.  ``t`` and ``plain`` are updated.
    """
    on = active[c]
    cols, kept = c[on], keep[on]
    t_next = np.where(kept, (1 + np.sqrt(1 + 4 * t[cols] ** 2)) / 2, 1.0)
    a = np.where(kept, t[cols] / t_next, 0.0)  # toward z; zero restarts from x
    b = np.where(kept, (t[cols] - 1) / t_next, 0.0)  # momentum of the kept points
    for x, x_prev, z, w in (points, fits):
        x_c = x[:, cols]
        w[:, cols] = x_c + a * (z[:, on] - x_c) + b * (x_c - x_prev[:, cols])
    t[cols], plain[cols] = t_next, ~kept


BALANCE_AT = 20
"""ADMM iteration at which SDM-L1 rebalances its penalty once (see :func:`solve_l1`)."""


def solve_l1(
    system: NormalSystem,
    Y: np.ndarray,
    weight: np.ndarray,
    groups: np.ndarray | None,
    *,
    tol: float,
    max_iter: int,
    relax: float = 1.6,
    start: np.ndarray | None = None,
) -> Solution:
    """L1 model, Eq. 4, by ADMM on the residual ``z = D_c T - V'``.

    The T-update with penalty ``rho / 2 = mu`` is the least-squares fit with
    external weight ``mu``; it starts at ``mu = lam``, exactly the shared
    normal matrix.  The z-update is a soft threshold at ``lam / (2 mu)``
    (block threshold with ``groups``); over-relaxation ``relax`` in (1, 2)
    speeds it up (Boyd et al. 2011, Sec. 3.4.3).  At iteration
    :data:`BALANCE_AT`, if the primal residual and the change of ``z`` differ by
    more than 2x, the penalty is rebalanced once, ``mu <- lam r_pri / r_dual``
    within [0.1, 10] ``lam`` (residual balancing, Boyd et al. Sec. 3.4.1), when
    the dense responses give the new fit without a factorization
    (:meth:`NormalSystem.reweighted`); measured: 111 iterations instead of 237
    on the default phantom (1221 partially observed control points), 34
    instead of 143 on a fully observed shell (the tests' problem).  Stops
    when the primal residual ``||P - Y - z||`` and the dual residual
    ``||z - z_prev||`` both fall below ``tol / 100`` relative to the size of
    the observations: measured against a conic solver, this leaves a relative
    objective error of about ``tol / 25``.  ``weight`` (broadcastable to
    ``Y``) scales the data term of every entry: Eq. 4 with weight ``lam_1``
    on observed entries is ``weight = lam_1 / lam`` there and 0 on missing
    ones (no data term).  So any ``lam_1`` runs on one factorization, whose
    ``lam`` is then only the initial penalty; it sets the speed, not the
    minimizer (measured in ``benchmarks/README.md``, "Validation solver":
    ``lam_1 = 0.053`` mm took 5413 iterations at ``rho / 2 = lam_1`` and
    848 at ``rho / 2 = 0.5`` over the quick ``sdm validate``).  ``start``
    (q, r) is the first ``z`` (default zeros), e.g. the residual ``P - Y`` of a
    problem with nearly the same ``Y``; the minimizer does not depend on it.
    """
    lam = system.lam
    mu, predict = lam, system.predict
    z = np.zeros_like(Y) if start is None else start.copy()
    u = np.zeros_like(Y)
    energies = []
    limit = 1e-2 * tol * np.sqrt(Y.shape[0]) * max(float(np.abs(Y).max()), 1e-12)
    converged = False
    for k in range(max_iter):
        S = Y + z - u
        P = predict(S)
        # ||K T||^2 of the weight-mu fit of S, from its minimum mu s.(s - P) - mu |P - S|^2
        internal = mu * (np.einsum("qr,qr->r", S, S - P) - np.sum((P - S) ** 2, axis=0))
        energies.append(float((internal + lam * _penalty(P - Y, weight, groups)).sum()))
        Pr = relax * P + (1.0 - relax) * (Y + z)
        z_prev = z
        z = shrink(Pr - Y + u, lam / (2 * mu) * weight, groups)
        u = u + Pr - Y - z
        r_pri = np.linalg.norm(P - Y - z, axis=0)
        r_dual = np.linalg.norm(z - z_prev, axis=0)
        if np.all(r_pri <= limit) and np.all(r_dual <= limit):
            converged = True
            break
        if k + 1 == BALANCE_AT:
            ratio = float(np.linalg.norm(r_pri) / max(float(np.linalg.norm(r_dual)), 1e-300))
            new_mu = lam * float(np.clip(ratio, 0.1, 10.0))
            if not 0.5 <= ratio <= 2 and (balanced := system.reweighted(new_mu)) is not None:
                u *= mu / new_mu  # the scaled dual variable follows the penalty
                mu, predict = new_mu, balanced
    # the weight-lam fit of S_lam gives the same transforms as the weight-mu fit of S
    S_lam = P + (mu / lam) * (S - P)
    return Solution(S_lam, P, P - Y, np.array(energies), converged)
