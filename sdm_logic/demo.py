"""``sdm demo``: the whole system on the built-in phantom, scored against its ground truth.

Simulates the phantom of a preset (default the mouse) and ``variants - 1``
further phantoms of that preset (physiological spread of motion,
orientation, tag angle and SNR, drawn from a seeded generator), tracks the
tags automatically, builds the meshless model and deforms it with all three
methods sharing one factorization.  Writes the
full outputs of the default phantom with SDM-L1+L2 and the paper's Table 1 on
the phantoms: ``comparison.csv`` / ``comparison.png``.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal

import numpy as np
from threadpoolctl import threadpool_limits

from .folders import atomic_output_dir
from .phantom import Phantom, PhantomParameters, simulate, variant_parameters
from .pipeline import AnalysisResult, Progress, SDMParameters, compare_methods
from .results import write_result_into
from .solver import METHODS
from .strain import Strain, StrainCurves, curves, green_lagrange, to_cardiac

__all__ = ["score", "truth_curves", "run_demo"]

COMPARISON_COLUMNS = (
    "variant", "method", "mean_error_mm", "es_median_error_mm",
    "peak_Ecc_error", "peak_Err_error", "peak_Ell_error",
)


def truth_curves(phantom: Phantom, result: AnalysisResult) -> StrainCurves:
    """Ground-truth strain curves at the model points, in the model's cardiac frame and segments."""
    pts = result.model.points
    frames = range(result.study.n_frames)
    F = np.stack([phantom.motion.deformation_gradient(pts, f) for f in frames])
    Q = result.strain.frame
    defined = np.isfinite(F).all(axis=(0, 2, 3))  # the analytic map is undefined off the LV
    F[:, ~defined] = np.eye(3)
    truth = Strain(
        values=to_cardiac(green_lagrange(F), Q),
        frame=Q,
        segments=np.where(defined, result.strain.segments, 0),
        F_grad=F,
    )
    return curves(truth, frame_times=result.frame_times)


def score(phantom: Phantom, result: AnalysisResult, truth: StrainCurves) -> dict[str, float]:
    """Deformation and strain errors of one analysis against the phantom.

    ``mean_error_mm``: mean distance of model points to their true positions
    over all frames after ED; ``es_median_error_mm``: median at end-systole;
    ``peak_*_error``: mid-ventricular global peak strain minus the true one.
    """
    pts = result.model.points
    true_pos = np.stack([phantom.motion.forward(pts, f) for f in range(result.study.n_frames)])
    err = np.linalg.norm(result.positions - true_pos, axis=2)
    err = err[:, np.isfinite(err).all(axis=0)]  # the analytic map is undefined off the LV
    es = phantom.es_frame
    mid = result.curves.labels.index("mid")
    out = {"mean_error_mm": float(err[1:].mean()), "es_median_error_mm": float(np.median(err[es]))}
    for c in ("Ecc", "Err", "Ell"):
        i = ("Err", "Ecc", "Ell").index(c)
        out[f"peak_{c}_error"] = float(result.curves.peak[mid, i] - truth.peak[mid, i])
    return out


def _run_variant(
    k: int, seed: int, params: SDMParameters, base: PhantomParameters
) -> tuple[Phantom, dict, dict]:
    phantom = simulate(variant_parameters(k, seed=seed, base=base), seed=seed + k)
    results = compare_methods(phantom.study, params)
    truth = truth_curves(phantom, results["l1l2"])
    scores = {m: score(phantom, r, truth) for m, r in results.items()}
    return phantom, results, {"scores": scores, "truth": truth}


def _variant_scores(
    args: tuple[int, int, SDMParameters, PhantomParameters],
) -> dict[str, dict[str, float]]:
    # one BLAS thread per process: the variants already occupy every core
    with threadpool_limits(1):
        return _run_variant(*args)[2]["scores"]


def _table(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    table = {}
    for m in METHODS:
        e = np.array([r["mean_error_mm"] for r in rows if r["method"] == m])
        table[m] = {
            "average": float(e.mean()), "min": float(e.min()),
            "max": float(e.max()), "median": float(np.median(e)),
        }
    return table


def _write_comparison(folder: Path, rows: list[dict[str, Any]], table: dict) -> None:
    import csv

    from matplotlib.figure import Figure

    with open(folder / "comparison.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COMPARISON_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    fig = Figure(figsize=(6.5, 4.2), dpi=120)
    ax = fig.subplots()
    labels = {"ldm": "LDM", "l1": "SDM, L1", "l1l2": "SDM, L1+L2"}
    data = [[r["mean_error_mm"] for r in rows if r["method"] == m] for m in METHODS]
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(METHODS) + 1), [labels[m] for m in METHODS])
    for i, d in enumerate(data, start=1):
        ax.scatter(np.full(len(d), i) + np.linspace(-0.08, 0.08, len(d)), d, s=12, zorder=3)
    ax.set_ylabel("mean deformation error (mm)")
    ax.set_title(f"Deformation error vs phantom ground truth ({len(data[0])} phantoms)")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(folder / "comparison.png")


def run_demo(
    out: str | os.PathLike,
    *,
    variants: int = 5,
    seed: int = 0,
    params: SDMParameters | None = None,
    force: bool = False,
    workers: int = 2,
    progress: Progress | None = None,
    preset: Literal["mouse", "human"] = "mouse",
) -> dict[str, Any]:
    """Run the demo and write its folder atomically.

    ``preset`` names the phantom protocol of every study
    (:meth:`PhantomParameters.preset`: ``"mouse"`` or ``"human"``).

    Returns
    -------
    dict
        ``table`` (Table 1: average/min/max/median mean error per method, mm),
        ``rows`` (per variant and method) and ``quality`` (the
        :class:`~sdm_logic.quality.QualityReport` of the default phantom's
        SDM-L1+L2 analysis, the one written out).
    """
    params = params or SDMParameters()
    base = PhantomParameters.preset(preset)
    others = [(k, seed, params, base) for k in range(1, variants)]
    with atomic_output_dir(out, force=force) as tmp:
        with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = pool.map(_variant_scores, others) if others else iter(())
            with threadpool_limits(1 if others else None):
                phantom, results, extra = _run_variant(0, seed, params, base)
            if progress is not None:
                progress(0.5, "default phantom analyzed; waiting for the variants")
            all_scores = [extra["scores"], *futures]
        rows = [
            {"variant": k, "method": m, **s}
            for k, scores in enumerate(all_scores)
            for m, s in scores.items()
        ]
        table = _table(rows)
        write_result_into(
            tmp,
            results["l1l2"],
            compare={m: r.curves for m, r in results.items()},
            truth=extra["truth"],
            extra_summary={
                "phantom_scores": extra["scores"],
                "table1_mean_error_mm": table,
            },
        )
        _write_comparison(tmp, rows, table)
    if progress is not None:
        progress(1.0, "demo written")
    return {"table": table, "rows": rows, "quality": results["l1l2"].quality}
