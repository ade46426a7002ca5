"""Public interface of the sparse deformable model solver."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .._checks import check_choice, check_nonnegative, check_points, check_positive
from ..errors import InputError, ObservabilityError, ParameterError
from ..graph import NeighborGraph, build_graph
from .iterations import Solution, solve_l1, solve_l1l2, solve_ldm
from .multifrontal import limited_blas
from .system import NormalSystem, build_K, normalize

__all__ = ["Method", "Fit", "SparseDeformableModel", "METHODS"]

Method = Literal["ldm", "l1", "l1l2"]
METHODS: tuple[str, ...] = ("ldm", "l1", "l1l2")

DEFAULT_RIDGE = 1e-11
"""Default ridge toward identity transforms, relative to the mean diagonal of the
normal matrix.  Its effect on positions is below 1e-6 mm (tested by scaling it
by 100)."""


@dataclass
class Fit:
    """Result of :meth:`SparseDeformableModel.fit`.

    Attributes
    ----------
    positions : ndarray of shape (n, 3) or (F, n, 3)
        Deformed positions of every model point, mm.
    outliers : ndarray of shape (m, k) or (F, m, k)
        Sparse gross-error estimate ``e`` in the observed directions (basis
        coordinates, mm); zero in unobserved (padding) slots.  For ``ldm`` all
        zeros; for ``l1`` the residual, which the L1 fit makes sparse.
    residuals : ndarray of shape (m, k) or (F, m, k)
        Observed residuals ``B^T (D_c T - V'_c)``, mm.
    energy : ndarray of shape (n_iter,)
        Objective (Eq. 3, 4 or 5, summed over frames) after every iteration.
    converged : bool
        Whether the iteration met its tolerance.
    method : str
        ``"ldm"``, ``"l1"`` or ``"l1l2"``.
    lam, gamma : float
        Parameters used (``gamma`` is NaN for ``ldm`` and ``l1``).
    """

    positions: np.ndarray
    outliers: np.ndarray
    residuals: np.ndarray
    energy: np.ndarray
    converged: bool
    method: str
    lam: float
    gamma: float

    @property
    def n_iter(self) -> int:
        """Number of iterations run."""
        return len(self.energy)


class SparseDeformableModel:
    """Meshless sparse deformable model of Yu et al. (IPMI 2013).

    Each point carries an affine transform; the internal energy ``||K T||^2``
    (Eq. 1-2) keeps neighboring transforms alike and the external energy pulls
    control points to their observed targets with an L2 (LDM, Eq. 3), L1
    (Eq. 4) or L2 + sparse-outlier (Eq. 5) penalty.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        Reference (undeformed) positions, mm.
    neighbors : int, default 12
        ``k`` of the symmetrized k-NN neighborhoods (ignored with ``graph``
        or ``radius``).
    radius : float, optional
        Radius neighborhoods instead of k-NN, mm.
    graph : NeighborGraph, optional
        A ready neighbor graph over ``points``.
    ridge : float, default 1e-11
        Ridge toward the identity transforms, relative to the mean diagonal of
        the normal matrix.

    Examples
    --------
    >>> sdm = SparseDeformableModel(points, neighbors=12)          # doctest: +SKIP
    >>> fit = sdm.fit(control_idx, targets, method="l1l2")          # doctest: +SKIP
    >>> fit.positions.shape                                         # doctest: +SKIP
    (n, 3)
    """

    def __init__(
        self,
        points: np.ndarray,
        *,
        neighbors: int = 12,
        radius: float | None = None,
        graph: NeighborGraph | None = None,
        ridge: float = DEFAULT_RIDGE,
    ) -> None:
        self.points = check_points(points)
        if graph is None:
            graph = build_graph(self.points, neighbors=neighbors, radius=radius)
        elif graph.n_points != len(self.points):
            raise InputError(
                f"graph has {graph.n_points} points but points has {len(self.points)}"
            )
        self.graph = graph
        self.ridge = check_nonnegative(ridge, "ridge")
        self._vh, _, _ = normalize(self.points)
        self.K = build_K(self._vh, graph)

    @property
    def n_points(self) -> int:
        """Number of model points."""
        return len(self.points)

    def default_gamma(self) -> float:
        """One tenth of the median neighbor distance, mm (paper, Sec. 3.1)."""
        return 0.1 * self.graph.median_distance

    def system(
        self,
        control_idx: np.ndarray,
        *,
        lam: float = 1.0,
        basis: np.ndarray | None = None,
        dense: bool | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> NormalSystem:
        """Factorize the normal matrix for a control set (reusable across :meth:`fit` calls).

        ``control_idx``, ``lam`` and ``basis`` are as in :meth:`fit`; ``dense``
        forces (True) or forbids (False) the dense control-space responses,
        which by default are formed when they fit in memory.  ``progress``
        (``progress(fraction)``, at most every 0.25 s) reports the work; an
        exception it raises (a cancellation) aborts.
        """
        idx = self._check_control_idx(control_idx)
        lam = check_positive(lam, "lam")
        basis = self._check_basis(basis, len(idx))
        _check_observability(self._vh[idx], basis)
        with limited_blas():
            return NormalSystem(self.K, self._vh, idx, basis, lam, self.ridge, dense, progress)

    def fit(
        self,
        control_idx: np.ndarray,
        targets: np.ndarray,
        *,
        method: Method = "l1l2",
        lam: float | None = None,
        gamma: float | None = None,
        basis: np.ndarray | None = None,
        group: bool = False,
        valid: np.ndarray | None = None,
        tol: float = 1e-6,
        max_iter: int | None = None,
        system: NormalSystem | None = None,
        start: Fit | None = None,
    ) -> Fit:
        """Deform the model so that control points follow their targets.

        Parameters
        ----------
        control_idx : ndarray of shape (m,), int
            Indices of the control points among ``points`` (distinct).
        targets : ndarray of shape (m, 3) or (F, m, 3)
            Observed positions of the control points, mm; one set per frame or
            sample.  With ``basis`` only the observed components matter.
        method : {"ldm", "l1", "l1l2"}, default "l1l2"
            Eq. 3, Eq. 4 or Eq. 5 of the paper.
        lam : float, optional
            Weight ``lambda`` of the external energy (> 0); default the
            ``lam`` of ``system``, or 1.0 without one.
        gamma : float, optional
            Sparsity weight of Eq. 5 (mm, >= 0); default one tenth of the median
            neighbor distance.  Only for ``l1l2``.
        basis : ndarray of shape (m, 3, k), optional
            Orthonormal observed directions per control point, ``k`` <= 3;
            all-zero columns are padding (e.g. a tag-line point seen along one
            direction in a ``k = 2`` array).  Default: all three axes.
        group : bool, default False
            Treat each control point's error vector as one group (block soft
            thresholding): an outlier point is rejected as a whole.
        valid : ndarray of shape (m,) or (F, m), bool, optional
            False marks a missing observation (a track lost in that frame): it
            gets no data term and its target is ignored (it may be NaN).  The
            factorization is shared all the same; missing entries make LDM
            iterative (the model fills them in).
        tol : float, default 1e-6
            Relative tolerance of the iterations.
        max_iter : int, optional
            Iteration cap (default 500 for ``l1l2``, 5000 for ``l1``).
        system : NormalSystem, optional
            A factorization from :meth:`system` with the same control set,
            ``lam`` and ``basis`` (then the control set and basis are not
            re-checked).  For ``l1`` its ``lam`` may differ from ``lam``: Eq. 4
            is then solved with weight ``lam`` and the factorization's ``lam``
            is the ADMM penalty ``rho / 2``, which sets only the speed (the
            validation's SDM-L1, ``lam = 0.053`` mm, takes 6x fewer iterations
            at ``rho / 2 = 0.5`` than at ``rho / 2 = lam``; see
            :func:`~sdm_logic.solver.iterations.solve_l1`).
        start : Fit, optional
            A fit on the same ``system`` and frames whose answer is close, e.g.
            to targets moved by a small correction: the iterations start from
            its sparse errors (``l1l2``; LDM when it iterates) or its residuals
            (``l1``, whose ADMM dual variable starts at zero all the same).  The
            problems are convex, so the answer is the same within ``tol``; only
            the iteration count changes.

        Returns
        -------
        Fit

        References
        ----------
        Yu et al., IPMI 2013, Eq. 3-8.
        """
        check_choice(method, METHODS, "method")
        if system is None:
            n_rhs = 1 if np.ndim(targets) == 2 else len(targets)
            dense = None if basis is not None else _dense_pays(method, n_rhs, len(control_idx))
            system = self.system(control_idx, lam=1.0 if lam is None else lam, basis=basis,
                                 dense=dense)
        elif not np.array_equal(system.control_idx, control_idx):
            raise InputError("system was factorized for another control_idx; pass the same one")
        lam = _data_weight(system, method, lam)
        weight = self._observation_weights(system, valid, targets)
        Y, single = self._observed_displacements(system, system.control_idx, targets, weight)
        tol = check_positive(tol, "tol")
        groups = _group_starts(system.obs_point) if group else None
        iters = max_iter or (5000 if method == "l1" else 500)
        g = np.nan
        if method == "l1l2":
            g = check_nonnegative(gamma, "gamma", unit="mm", optional=True)
            g = self.default_gamma() if g is None else g
        x0 = None if start is None else _start_vector(system, start, method, Y.shape[1])
        with limited_blas():
            if method == "ldm":
                missing = np.broadcast_to(weight == 0, Y.shape)
                sol = solve_ldm(system, Y, missing, tol=tol, max_iter=iters, start=x0)
            elif method == "l1l2":
                sol = solve_l1l2(system, Y, 0.5 * g * weight, groups, tol=tol, max_iter=iters,
                                 start=x0)
            else:
                sol = solve_l1(system, Y, weight * (lam / system.lam), groups, tol=tol,
                               max_iter=iters, start=x0)
            return self._package(system, sol, Y, single, method, lam, g)

    # -- helpers ---------------------------------------------------------------
    @staticmethod
    def _observation_weights(
        system: NormalSystem, valid: np.ndarray | None, targets: np.ndarray
    ) -> np.ndarray:
        """1 for observed, 0 for missing entries, (q, F)."""
        n_frames = 1 if np.ndim(targets) == 2 else len(targets)
        if valid is None:
            return np.ones((system.q, n_frames))
        v = np.asarray(valid)
        if v.dtype != bool or v.shape not in ((system.m,), (n_frames, system.m)):
            raise InputError(
                f"valid must be a boolean array of shape (m,) or (F, m) = "
                f"({n_frames}, {system.m}), got {v.dtype} {v.shape}"
            )
        v = np.broadcast_to(v, (n_frames, system.m))
        return v[:, system.obs_point].T.astype(float)

    def _observed_displacements(
        self, system: NormalSystem, idx: np.ndarray, targets: np.ndarray, weight: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        tgt = np.asarray(targets, dtype=float)
        single = tgt.ndim == 2
        if single:
            tgt = tgt[None]
        if tgt.ndim != 3 or tgt.shape[1:] != (len(idx), 3):
            raise InputError(
                f"targets must be (m, 3) or (F, m, 3) with m = {len(idx)} control points, "
                f"got shape {np.shape(targets)}"
            )
        disp = tgt - self.points[idx]  # (F, m, 3)
        Y = np.einsum("fqd,qd->qf", disp[:, system.obs_point], system.directions)
        Y[weight == 0] = 0.0
        if not np.all(np.isfinite(Y)):
            raise InputError(
                "targets contain NaN or inf; mark those observations with `valid` or drop them"
            )
        return np.ascontiguousarray(Y), single

    def _package(
        self,
        system: NormalSystem,
        sol: Solution,
        Y: np.ndarray,
        single: bool,
        method: str,
        lam: float,
        gamma: float,
    ) -> Fit:
        positions = self.points + system.displacements(sol.S)

        def unflatten(a: np.ndarray) -> np.ndarray:
            out = _slots(system, a)
            return out[0] if single else out

        return Fit(
            positions=positions[0] if single else positions,
            outliers=unflatten(sol.e),
            residuals=unflatten(sol.P - Y),
            energy=sol.energy,
            converged=sol.converged,
            method=method,
            lam=lam,
            gamma=gamma,
        )

    def _check_control_idx(self, control_idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(control_idx)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise InputError(
                f"control_idx must be a non-empty 1D array of integer point indices, "
                f"got dtype {idx.dtype} shape {idx.shape}"
            )
        if idx.min() < 0 or idx.max() >= self.n_points:
            raise InputError(
                f"control_idx out of range: indices must lie in [0, {self.n_points - 1}]"
            )
        if len(np.unique(idx)) != len(idx):
            raise InputError("control_idx has repeated indices; each control point once")
        return idx.astype(np.int64)

    @staticmethod
    def _check_basis(basis: np.ndarray | None, m: int) -> np.ndarray | None:
        if basis is None:
            return None
        B = np.asarray(basis, dtype=float)
        if B.ndim != 3 or B.shape[0] != m or B.shape[1] != 3 or not 1 <= B.shape[2] <= 3:
            raise InputError(f"basis must have shape (m, 3, k) with m = {m}, k <= 3, got {B.shape}")
        if not np.all(np.isfinite(B)):
            raise InputError("basis contains NaN or inf")
        norms = np.linalg.norm(B, axis=1)
        used = norms > 0.5
        gram = np.einsum("mdi,mdj->mij", B, B)
        expect = np.einsum("mi,ij->mij", used.astype(float), np.eye(B.shape[2]))
        if np.any(np.abs(norms[~used]) > 1e-12) or not np.allclose(gram, expect, atol=1e-6):
            raise InputError(
                "basis must hold orthonormal direction vectors per control point (zero "
                "columns allowed as padding); orthonormalize it, e.g. with np.linalg.qr"
            )
        if np.any(~used.any(axis=1)):
            raise InputError("basis: every control point needs at least one observed direction")
        return B


def _dense_pays(method: str, n_rhs: int, m: int) -> bool | None:
    """Whether forming the dense response ``G_c`` beats solving per iteration.

    ``G_c`` costs about ``m`` solve columns (an upper bound: its forward sweep,
    :meth:`~sdm_logic.solver.multifrontal.NestedDissectionCholesky.inverse_gram`,
    takes about a tenth of that); iterating with solves costs ``3 n_rhs``
    columns per iteration; typical iteration counts are 1 (ldm), 30 (l1l2)
    and 150 (l1).  ``None`` leaves the decision to the memory budget.
    """
    iterations = {"ldm": 1, "l1l2": 30, "l1": 150}.get(method, 30)
    return None if 3 * n_rhs * iterations >= m else False


def _slots(system: NormalSystem, a: np.ndarray) -> np.ndarray:
    """Observation-space values (q, r) as per-point slots (r, m, k), zero where unobserved."""
    out = np.zeros((a.shape[1], *system.mask.shape))
    out[:, system.mask] = a.T
    return out


def _entries(system: NormalSystem, values: np.ndarray) -> np.ndarray:
    """Per-point slots (r, m, k) as observation-space values (q, r): :func:`_slots` inverted."""
    return np.ascontiguousarray(values[:, system.mask].T)


def _start_vector(system: NormalSystem, start: Fit, method: str, n_frames: int) -> np.ndarray:
    """First iterate (q, r) from a previous fit: its sparse errors, or residuals for ``l1``."""
    if not isinstance(start, Fit):
        raise ParameterError(f"start must be a Fit, got {type(start).__name__}")
    values = np.asarray(start.residuals if method == "l1" else start.outliers, float)
    values = values[None] if values.ndim == 2 else values
    if values.shape != (n_frames, *system.mask.shape):
        raise InputError(
            f"start was fitted to {values.shape[0]} frames of {values.shape[1]} control points, "
            f"not {n_frames} of {system.m}: pass a fit on the same system and frames"
        )
    return _entries(system, values)


def _data_weight(system: NormalSystem, method: str, lam: float | None) -> float:
    """``lam`` of a fit on ``system``: its own, or any for ``l1`` (then the ADMM penalty)."""
    if lam is None:
        return system.lam
    lam = check_positive(lam, "lam")
    if method != "l1" and lam != system.lam:
        raise InputError(
            f"system was factorized with lam = {system.lam:g}, not {lam:g}: pass that lam or "
            f"no system (only method='l1' runs on a factorization at another lam)"
        )
    return lam


def _group_starts(obs_point: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.r_[True, obs_point[1:] != obs_point[:-1]])


def _check_observability(vh_c: np.ndarray, basis: np.ndarray | None) -> None:
    """The observations must determine a global affine motion (12 parameters; ``3 d`` for
    transforms of ``d``-column coordinates)."""
    width = vh_c.shape[1]
    if basis is None:
        rank = np.linalg.matrix_rank(vh_c, tol=1e-8 * np.sqrt(len(vh_c)))
        ok = rank == width
    else:
        rows = np.einsum("ma,mdk->mkad", vh_c, basis).reshape(-1, 3 * width)
        rows = rows[np.linalg.norm(rows, axis=1) > 0]
        ok = len(rows) >= 3 * width and np.linalg.matrix_rank(
            rows, tol=1e-8 * np.sqrt(len(rows))) == 3 * width
    if not ok:
        raise ObservabilityError(
            "the observed control points do not determine a global affine motion: need at "
            "least 4 affinely independent (non-coplanar) control points, observed along "
            "enough directions; add control points off the plane of the others"
        )
