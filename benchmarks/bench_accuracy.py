"""End-to-end accuracy on the default phantom: ``python benchmarks/bench_accuracy.py``.

Automatic tracking -> model -> all three methods -> strain, scored against the
phantom's analytic truth (``sdm_logic.demo.score``) for each configuration of
dense tracking step (``dense_spacing``, mm), stiffness ``lam`` and
strain fit order.  Prints one row per configuration and method: mean deformation
error over frames after ED, median end-systolic error (mm), mid-ventricular
global peak strain errors (estimate - truth) and seconds (tracking + model +
factorization + fit + strain; the fit and strain times are per method).

Options: ``--dense 0.3,0.2`` (``none`` = tag points only), ``--lam 1,10,100``,
``--order 1,2``, ``--spacing mm`` (model spacing, default: the pipeline's),
``--sigma 0.5,0.35`` (Gabor envelope of the tracker, tag spacings),
``--dense-sigma 0.5,0.45`` (window of the dense tracks' local tag fits, tag
spacings; default: the tracker's).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import simulate
from sdm_logic.pipeline import SDMParameters, compare_methods
from sdm_logic.strain import compute, curves
from sdm_logic.tagging import TrackingOptions


def _floats(text: str) -> list[float | None]:
    return [None if t.strip().lower() == "none" else float(t) for t in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dense", default="none,0.3,0.2")
    ap.add_argument("--lam", default="1,10,100")
    ap.add_argument("--order", default="1,2")
    ap.add_argument("--spacing", type=float, default=None)
    ap.add_argument("--sigma", default="0.5")
    ap.add_argument("--dense-sigma", default="none")
    args = ap.parse_args()
    phantom = simulate(seed=0)
    study = phantom.study
    print(f"{'sigma':>5} {'dense mm':>8} {'d-sigma':>7} {'lam':>6} {'ord':>3} {'method':>6} "
          f"{'m':>5} {'n':>5} "
          f"{'mean mm':>8} {'ES med':>7} {'dErr':>7} {'dEcc':>7} {'dEll':>7} "
          f"{'prep s':>7} {'fit s':>6} {'strain s':>8}")
    configs = [(sg, d, ds, lam) for sg in _floats(args.sigma) for d in _floats(args.dense)
               for ds in (_floats(args.dense_sigma) if d is not None else [None])
               for lam in _floats(args.lam)]
    for sigma, dense, dense_sigma, lam in configs:
        tracking = TrackingOptions(
            sigma=sigma, **({} if dense_sigma is None else {"dense_sigma": dense_sigma})
        )
        params = SDMParameters(lam=lam, spacing=args.spacing, dense_spacing=dense,
                               tracking=tracking)
        results = compare_methods(study, params)
        truth = truth_curves(phantom, results["l1l2"])
        for order in (int(o) for o in _floats(args.order)):
            for method, res in results.items():
                t_strain = res.timings["strain"]
                if order != 1:
                    t0 = time.perf_counter()
                    st = compute(res.model, res.positions, rv_insertion=study.rv_insertion,
                                 order=order)
                    crv = curves(st, frame_times=study.frame_times)
                    res = replace(res, strain=st, curves=crv)
                    t_strain = time.perf_counter() - t0
                s = score(phantom, res, truth)
                prep = sum(res.timings[k] for k in ("tracking", "model", "factorization"))
                print(f"{sigma:>5g} {dense or '-':>8} {dense_sigma or '-':>7} {lam:>6g} "
                      f"{order:>3} {method:>6} {int(res.used.sum()):>5} {len(res.model.points):>5} "
                      f"{s['mean_error_mm']:>8.4f} {s['es_median_error_mm']:>7.4f} "
                      f"{s['peak_Err_error']:>+7.3f} {s['peak_Ecc_error']:>+7.3f} "
                      f"{s['peak_Ell_error']:>+7.3f} {prep:>7.1f} "
                      f"{res.timings['motion']:>6.1f} {t_strain:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
