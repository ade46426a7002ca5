"""Running the three experiments of Fig. 2 on one factorization (see the package docstring)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..solver import METHODS, SparseDeformableModel
from .fast import fista_l1l2
from .synthetic import LVShape, Perturbation, SyntheticLV, _draw, _Draws, synthetic_lv

__all__ = ["ValidationSettings", "Experiment", "ValidationResult", "run_validation"]

L1_ADMM_PENALTY = 0.5
"""``rho / 2`` of SDM-L1's ADMM: the ``lam`` of the factorization SDM-L1 runs on
(dimensionless, like ``lam``; it sets only the speed).  Measured on experiment
(b), 1000 samples at sigma = 0, 0.1, 0.2 and 0.4 x the neighbor distance: 362
iterations in all, against 577 at 1 (the factorization of LDM and SDM-L1+L2);
``rho / 2 = l1_lam`` (0.05 mm) took about 400 per setting (50 samples)."""


def _default_gamma_factors() -> tuple[float, ...]:
    return tuple(10.0 ** (k / 3) for k in range(-6, 9))


@dataclass(frozen=True)
class ValidationSettings:
    """Parameters of the three experiments of Fig. 2.

    Attributes
    ----------
    samples : int
        Random samples per setting (the paper's 1000).
    seed : int
        Seed of every random draw.
    lam : float
        Stiffness weight ``lambda`` of LDM and SDM-L1+L2 (Eq. 3 and 5, where
        it is dimensionless).
    l1_lam : float, optional
        Weight ``lambda`` of SDM-L1 (Eq. 4), mm.  In Eq. 4 ``lambda`` weighs a
        length against the squared length ``||K T||^2``, so it is a length and
        ``1`` means another model in every length unit.  Default
        ``lam x`` the default ``gamma``: minimizing Eq. 5 over ``e`` leaves
        ``lam`` times the Huber loss of the residual, which beyond ``gamma / 2``
        is ``lam gamma |r|`` (less a constant), Eq. 4 with weight ``lam gamma``
        (the paper's "lambda large, gamma small" limit).  SDM-L1 and SDM-L1+L2
        then pull equally on gross errors and differ only in how they weigh
        residuals below ``gamma / 2``, and the experiments do not depend on the
        length unit.
    neighbors : int
        ``k`` of the neighbor graph.
    noise : float
        Default Gaussian noise ``sigma`` (experiments a and c), in units of
        the median neighbor distance.
    outliers : int
        Default number of gross errors (experiments a and b).
    gamma_factors : tuple of float
        Experiment (a): ``gamma`` values as multiples of the default gamma.
    noise_levels : tuple of float
        Experiment (b): ``sigma`` values, in units of the median neighbor distance.
    outlier_counts : tuple of int
        Experiment (c): numbers of gross errors.
    tol : float
        Relative tolerance of the solver iterations.  At 1e-4 the mean errors
        are within 1 um of their converged values (2 um at ``gamma`` below
        0.02 x the default; tested), far below the differences Fig. 2 shows.
    max_iter : int
        Iteration cap of SDM-L1 and SDM-L1+L2.
    accelerated : bool
        Solve SDM-L1+L2 with :func:`~sdm_logic.validation.fast.fista_l1l2`
        (same minimizer, fewer iterations) and SDM-L1 on a second
        factorization at :data:`L1_ADMM_PENALTY` (same minimizer, ADMM
        penalty ``rho / 2`` = that value: far fewer iterations) instead of
        :meth:`~sdm_logic.solver.SparseDeformableModel.fit` on the factorization
        at ``lam`` and one at ``l1_lam`` (``rho / 2 = l1_lam``).
    shape : LVShape
    perturbation : Perturbation
    """

    samples: int = 1000
    seed: int = 0
    lam: float = 1.0
    l1_lam: float | None = None
    neighbors: int = 12
    noise: float = 0.1
    outliers: int = 10
    gamma_factors: tuple[float, ...] = field(default_factory=_default_gamma_factors)
    noise_levels: tuple[float, ...] = (0.0, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4)
    outlier_counts: tuple[int, ...] = (0, 5, 10, 20, 30, 40)
    tol: float = 1e-4
    max_iter: int = 5000
    accelerated: bool = True
    shape: LVShape = field(default_factory=LVShape)
    perturbation: Perturbation = field(default_factory=Perturbation)

    def __post_init__(self) -> None:
        if self.samples < 2:
            raise ParameterError(f"samples must be at least 2, got {self.samples}")
        if self.seed < 0:
            raise ParameterError(f"seed must be >= 0, got {self.seed}")
        if self.noise < 0 or min(self.noise_levels) < 0:
            raise ParameterError("noise levels must be >= 0 (units of the neighbor distance)")
        if self.outliers < 0 or min(self.outlier_counts) < 0:
            raise ParameterError("outlier counts must be >= 0")
        if min(self.gamma_factors) <= 0 or 1.0 not in self.gamma_factors:
            raise ParameterError("gamma_factors must be > 0 and include 1 (the default gamma)")
        if not (self.tol > 0 and self.max_iter >= 1 and self.lam > 0):
            raise ParameterError("tol and lam must be > 0 and max_iter >= 1")
        if self.l1_lam is not None and not self.l1_lam > 0:
            raise ParameterError(f"l1_lam must be > 0 (mm) or None, got {self.l1_lam}")


@dataclass
class Experiment:
    """Per-sample errors of one experiment.

    Attributes
    ----------
    name : str
        ``"gamma"``, ``"noise"`` or ``"outliers"``.
    parameter : str
        What ``values`` are, with units (``"gamma_mm"``, ``"sigma_mm"``, ``"outliers"``).
    values : ndarray of shape (k,)
        The settings.
    errors : dict of str to ndarray of shape (k, S)
        Per method, the mean error over the non-control points of every
        sample, mm (reference methods of experiment a repeat one row).
    n_iter : dict of str to list of int
        Solver iterations per setting.
    converged : dict of str to list of bool
        Whether every setting's solver iterations converged.
    """

    name: str
    parameter: str
    values: np.ndarray
    errors: dict[str, np.ndarray] = field(default_factory=dict)
    n_iter: dict[str, list[int]] = field(default_factory=dict)
    converged: dict[str, list[bool]] = field(default_factory=dict)

    def stats(self, method: str) -> dict[str, np.ndarray]:
        """Mean, standard deviation and median over samples per setting, mm."""
        e = self.errors[method]
        return {
            "mean": e.mean(axis=1),
            "std": e.std(axis=1, ddof=1),
            "median": np.median(e, axis=1),
        }

    def rows(self) -> list[tuple[float, str, float, float, float]]:
        """CSV rows ``(setting, method, mean, std, median)``."""
        out = []
        for method in self.errors:
            st = self.stats(method)
            out += [
                (float(v), method, *(float(st[k][i]) for k in ("mean", "std", "median")))
                for i, v in enumerate(self.values)
            ]
        return out


@dataclass
class ValidationResult:
    """All three experiments and the model they ran on.

    Attributes
    ----------
    settings : ValidationSettings
    n_points, n_control : int
        Model and control point counts.
    neighbor_distance : float
        Median neighbor distance, mm.
    default_gamma : float
        The paper's default ``gamma`` (0.1 x neighbor distance), mm.
    default_sigma : float
        Default noise ``sigma``, mm.
    l1_lam : float
        Weight ``lambda`` of SDM-L1 used, mm.
    experiments : dict of str to Experiment
    seconds : float
        Wall time of the run.
    """

    settings: ValidationSettings
    n_points: int
    n_control: int
    neighbor_distance: float
    default_gamma: float
    default_sigma: float
    l1_lam: float
    experiments: dict[str, Experiment]
    seconds: float

    def summary(self) -> dict[str, Any]:
        """Findings as plain data (written to ``summary.json``)."""
        a = self.experiments["gamma"]
        mean = a.stats("l1l2")["mean"]
        i_min = int(np.argmin(mean))
        i_def = int(np.argmin(np.abs(a.values - self.default_gamma)))
        g_fit = _parabolic_minimum(a.values, mean, i_min)
        out: dict[str, Any] = {
            "units": "mm (errors, gamma, sigma)",
            "samples": self.settings.samples,
            "seed": self.settings.seed,
            "n_points": self.n_points,
            "n_control": self.n_control,
            "median_neighbor_distance_mm": self.neighbor_distance,
            "default_gamma_mm": self.default_gamma,
            "default_sigma_mm": self.default_sigma,
            "default_outliers": self.settings.outliers,
            "lam": self.settings.lam,
            "l1_lam_mm": self.l1_lam,
            "seconds": self.seconds,
            "gamma": {
                "minimum_gamma_mm": float(a.values[i_min]),
                "minimum_error_mm": float(mean[i_min]),
                "default_error_mm": float(mean[i_def]),
                "default_to_minimum_error_ratio": float(mean[i_def] / mean[i_min]),
                "minimum_to_default_gamma_ratio": float(a.values[i_min] / self.default_gamma),
                "minimum_gamma_interpolated_mm": g_fit,
                "interpolated_minimum_to_default_gamma_ratio": g_fit / self.default_gamma,
                "minimum_to_sigma_ratio": float(a.values[i_min] / self.default_sigma)
                if self.default_sigma > 0
                else None,
                "smallest_gamma_error_mm": float(mean[0]),
                "ldm_error_mm": float(a.stats("ldm")["mean"][0]),
                "l1_error_mm": float(a.stats("l1")["mean"][0]),
            },
        }
        for name in ("noise", "outliers"):
            ex = self.experiments[name]
            means = {m: ex.stats(m)["mean"] for m in METHODS}
            best = np.array(METHODS)[np.argmin(np.stack([means[m] for m in METHODS]), axis=0)]
            out[name] = {
                ex.parameter: ex.values.tolist(),
                "mean_error_mm": {m: v.tolist() for m, v in means.items()},
                "best_method": best.tolist(),
            }
            if name == "outliers":
                out[name]["linear_fit"] = {m: _linear_fit(ex.values, v) for m, v in means.items()}
        out["all_converged"] = all(
            all(c) for ex in self.experiments.values() for c in ex.converged.values()
        )
        return out


def _parabolic_minimum(x: np.ndarray, y: np.ndarray, i: int) -> float:
    """Minimum of the parabola in ``log x`` through the grid minimum and its neighbors."""
    if i == 0 or i == len(y) - 1:
        return float(x[i])
    lx = np.log(x[i - 1 : i + 2])
    c2, c1, _ = np.polyfit(lx, y[i - 1 : i + 2], 2)
    if c2 <= 0:
        return float(x[i])
    return float(np.exp(np.clip(-c1 / (2 * c2), lx[0], lx[2])))


def _linear_fit(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Least-squares line through ``(x, y)``: slope, intercept, R^2."""
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (slope * x + intercept)
    r2 = 1 - float(resid @ resid) / float(((y - y.mean()) ** 2).sum())
    return {"slope_mm_per_outlier": float(slope), "intercept_mm": float(intercept), "r2": r2}


class _Runner:
    """Fits corrupted samples on one factorization and records errors."""

    def __init__(
        self,
        sdm: SparseDeformableModel,
        lv: SyntheticLV,
        system: Any,
        settings: ValidationSettings,
        l1: tuple[Any, float],
        bar: Any,
    ) -> None:
        self.sdm, self.lv, self.system, self.settings, self.bar = sdm, lv, system, settings, bar
        self.l1_system, self.l1_lam = l1

    def run(
        self,
        ex: Experiment,
        draws: _Draws,
        method: str,
        targets: np.ndarray,
        gamma: float | None = None,
    ) -> np.ndarray:
        s = self.settings
        if method == "l1l2" and s.accelerated:
            positions, _, n_iter, converged = fista_l1l2(
                self.system, self.sdm.points, targets, gamma, tol=s.tol, max_iter=s.max_iter
            )
        else:
            positions, n_iter, converged = self._fit(method, targets, gamma)
        ev = self.lv.evaluation_idx
        err = np.linalg.norm(positions[:, ev] - draws.truth[:, ev], axis=2).mean(axis=1)
        ex.n_iter.setdefault(method, []).append(n_iter)
        ex.converged.setdefault(method, []).append(bool(converged))
        if self.bar is not None:
            self.bar.update(1)
        return err

    def _fit(
        self, method: str, targets: np.ndarray, gamma: float | None
    ) -> tuple[np.ndarray, int, bool]:
        """Positions, iterations and convergence of ``SparseDeformableModel.fit``."""
        s = self.settings
        lam = self.l1_lam if method == "l1" else s.lam
        system = self.system if lam == s.lam else None
        if method == "l1" and s.accelerated:
            system = self.l1_system
        fit = self.sdm.fit(
            self.lv.control_idx,
            targets,
            method=method,
            lam=lam,
            gamma=gamma,
            system=system,
            tol=s.tol,
            max_iter=s.max_iter,
        )
        return fit.positions, fit.n_iter, fit.converged


def _n_fits(s: ValidationSettings) -> int:
    return len(s.gamma_factors) + 2 + 3 * (len(s.noise_levels) + len(s.outlier_counts))


def run_validation(
    settings: ValidationSettings | None = None, *, progress: bool = True
) -> ValidationResult:
    """Run the three synthetic experiments of Fig. 2 (module docstring).

    Parameters
    ----------
    settings : ValidationSettings, optional
        Default: the paper's 1000 samples per setting.
    progress : bool, default True
        Show a tqdm progress bar (one step per solver call).

    Returns
    -------
    ValidationResult

    References
    ----------
    Yu et al., IPMI 2013, Sec. 3.1 and Fig. 2.
    """
    s = ValidationSettings() if settings is None else settings
    start = time.perf_counter()
    lv = synthetic_lv(s.shape)
    m = len(lv.control_idx)
    if max(s.outliers, *s.outlier_counts) > m:
        raise ParameterError(f"outlier counts must not exceed the {m} control points")
    sdm = SparseDeformableModel(lv.points, neighbors=s.neighbors)
    d, gamma0 = sdm.graph.median_distance, sdm.default_gamma()
    sigma0 = s.noise * d
    l1_lam = s.lam * gamma0 if s.l1_lam is None else s.l1_lam
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=_n_fits(s), desc="validate", unit="fit")
    try:
        system = sdm.system(lv.control_idx, lam=s.lam, dense=True)
        l1_system = sdm.system(lv.control_idx, lam=L1_ADMM_PENALTY, dense=True)
        runner = _Runner(sdm, lv, system, s, (l1_system, l1_lam), bar)
        seeds = np.random.SeedSequence(s.seed).spawn(3)
        draw = [
            _draw(lv, s.samples, k, d, s.perturbation, sd)
            for k, sd in zip((s.outliers, s.outliers, max(s.outlier_counts)), seeds, strict=True)
        ]
        experiments = {
            "gamma": _gamma_experiment(
                runner, draw[0], gamma0 * np.array(s.gamma_factors), sigma0, s.outliers
            ),
            "noise": _sweep(
                runner,
                draw[1],
                "noise",
                "sigma_mm",
                d * np.array(s.noise_levels),
                lambda v: (v, s.outliers),
                gamma0,
            ),
            "outliers": _sweep(
                runner,
                draw[2],
                "outliers",
                "outliers",
                np.array(s.outlier_counts, dtype=float),
                lambda v: (sigma0, int(v)),
                gamma0,
            ),
        }
    finally:
        if bar is not None:
            bar.close()
    return ValidationResult(
        s, len(lv.points), m, d, gamma0, sigma0, l1_lam, experiments, time.perf_counter() - start
    )


def _gamma_experiment(
    runner: _Runner, draws: _Draws, gammas: np.ndarray, sigma: float, n_outliers: int
) -> Experiment:
    ex = Experiment("gamma", "gamma_mm", gammas)
    tgt = draws.targets(runner.lv.control_idx, sigma, n_outliers)
    for method in ("ldm", "l1"):
        ex.errors[method] = np.repeat(runner.run(ex, draws, method, tgt)[None], len(gammas), 0)
    ex.errors["l1l2"] = np.stack([runner.run(ex, draws, "l1l2", tgt, g) for g in gammas])
    return ex


def _sweep(
    runner: _Runner,
    draws: _Draws,
    name: str,
    parameter: str,
    values: np.ndarray,
    corruption: Any,
    gamma: float,
) -> Experiment:
    ex = Experiment(name, parameter, values)
    per = {m: [] for m in METHODS}
    for v in values:
        tgt = draws.targets(runner.lv.control_idx, *corruption(v))
        for method in METHODS:
            per[method].append(
                runner.run(ex, draws, method, tgt, gamma if method == "l1l2" else None)
            )
    ex.errors = {m: np.stack(e) for m, e in per.items()}
    return ex
