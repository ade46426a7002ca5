"""Quality verdict on good and unreliable phantom studies: ``python benchmarks/bench_quality.py``.

Default settings, all three methods.  Studies: the default phantom (on which the
thresholds of ``sdm_logic.quality`` were calibrated), phantoms it was not
calibrated on (SNR 8, tag angle 30 degrees, an infarct, the ``sdm demo``
variants 1-4) and two unreliable ones built from the default phantom: frames
after ED shuffled (seeds 0 and 1) and tags blurred away from mid-systole on.
Prints per study and method the verdict, the worst plane-frame figures (lost
fraction, gross-error fraction, median phase residual in rad), the overall lost
and gross fractions after ED, the number of questionable frames, the solver
iterations, and for the uncorrupted studies the ES median error (mm).

Options: ``--studies default,snr8,...`` (names as printed), ``--seed 0``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import PhantomParameters, simulate, variant_parameters
from sdm_logic.pipeline import compare_methods
from sdm_logic.testing import shuffled_frames, untagged_from

BASE = PhantomParameters()
STUDIES = {
    "default": BASE,
    "snr8": replace(BASE, snr=8.0),
    "tag30": replace(BASE, tag_angle_deg=30.0),
    "infarct": replace(BASE, infarct=True),
    **{f"variant{k}": variant_parameters(k) for k in range(1, 5)},
    "shuffled0": BASE,
    "shuffled1": BASE,
    "untagged": BASE,
}


def _study(name: str, seed: int):
    phantom = simulate(STUDIES[name], seed=seed)
    if name.startswith("shuffled"):
        return phantom, shuffled_frames(phantom.study, seed=int(name[-1])), False
    if name == "untagged":
        return phantom, untagged_from(phantom.study, max(1, phantom.es_frame // 2),
                                      BASE.tag_spacing / BASE.pixel_spacing), False
    return phantom, phantom.study, True


def _row(name: str, method: str, res, es_error: float | None) -> str:
    q = res.quality
    worst = [np.nanmax(a) if np.isfinite(a).any() else np.nan
             for a in (q.lost_fraction, q.gross_error_fraction, q.median_phase_residual)]
    es = f"{es_error:7.4f}" if es_error is not None else "      -"
    return (f"{name:>10} {method:>5} {q.verdict:>12} {worst[0]:6.2f} {worst[1]:6.2f} "
            f"{worst[2]:7.3f} {q.overall_lost:6.2f} {q.overall_gross:6.2f} "
            f"{len(q.questionable_frames):4d} {q.iterations:5d} {es}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--studies", default=",".join(STUDIES))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'study':>10} {'meth':>5} {'verdict':>12} {'lost':>6} {'gross':>6} {'resid':>7} "
          f"{'L all':>6} {'G all':>6} {'#q':>4} {'iter':>5} {'ES mm':>7}")
    for name in args.studies.split(","):
        t0 = time.perf_counter()
        phantom, study, scored = _study(name, args.seed)
        results = compare_methods(study)
        truth = truth_curves(phantom, results["l1l2"]) if scored else None
        for method, res in results.items():
            es = score(phantom, res, truth)["es_median_error_mm"] if scored else None
            print(_row(name, method, res, es), flush=True)
        for reason in results["l1l2"].quality.reasons[:3]:
            print(f"{'':>17} l1l2: {reason}")
        print(f"{'':>17} ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
