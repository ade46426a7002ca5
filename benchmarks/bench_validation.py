"""Benchmark of ``sdm validate``: the full default run (1000 samples x every setting).

Prints the wall time of each full run and their median, the time per part
(factorization, LDM/L1/L1+L2 fits) of the last run, and a side-by-side of the
solver's general ``fit`` path against the validation fast path on one
small-gamma setting.  Usage::

    python benchmarks/bench_validation.py [--repeats 3] [--samples 1000] [--out DIR]

``--out`` also writes the last run's outputs (CSV, PNG, summary.json).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sdm_logic.solver import SparseDeformableModel
from sdm_logic.validation import ValidationSettings, run_validation, synthetic_lv
from sdm_logic.validation.fast import fista_l1l2
from sdm_logic.validation.output import write_validation
from sdm_logic.validation.synthetic import Perturbation, _draw


def full_runs(samples: int, repeats: int, out: str | None) -> None:
    times, result = [], None
    for k in range(repeats):
        result = run_validation(ValidationSettings(samples=samples), progress=False)
        times.append(result.seconds)
        print(f"full run {k + 1}/{repeats}: {result.seconds:.1f} s")
    print(
        f"median of {repeats} full runs ({samples} samples x every setting): "
        f"{statistics.median(times):.1f} s"
    )
    iters = {
        m: sum(sum(ex.n_iter.get(m, [])) for ex in result.experiments.values())
        for m in ("ldm", "l1", "l1l2")
    }
    print(f"solver iterations of the last run: {iters}")
    if out:
        write_validation(result, out, force=True)
        print(f"wrote {out}")


def fast_vs_fit(samples: int, repeats: int) -> None:
    lv = synthetic_lv()
    sdm = SparseDeformableModel(lv.points)
    d, g = sdm.graph.median_distance, 0.1 * sdm.default_gamma()
    t = time.perf_counter()
    system = sdm.system(lv.control_idx)
    print(
        f"factorization + dense responses: {time.perf_counter() - t:.2f} s "
        f"(n = {len(lv.points)}, m = {len(lv.control_idx)})"
    )
    draws = _draw(lv, samples, 10, d, Perturbation(), np.random.SeedSequence(0))
    tgt = draws.targets(lv.control_idx, 0.1 * d, 10)
    S = np.random.default_rng(0).normal(size=(3 * len(lv.control_idx), samples))
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        system.predict(S)
        ts.append(time.perf_counter() - t)
    print(f"predict: median {statistics.median(ts) * 1e3:.1f} ms per iteration")
    t = time.perf_counter()
    fit = sdm.fit(
        lv.control_idx, tgt, method="l1l2", gamma=g, system=system, tol=1e-4, max_iter=5000
    )
    t_fit = time.perf_counter() - t
    t = time.perf_counter()
    _, _, n_fista, _ = fista_l1l2(system, sdm.points, tgt, g, tol=1e-4, max_iter=5000)
    t_fista = time.perf_counter() - t
    print(
        f"L1+L2 at gamma = {g:.4f} mm, {samples} samples: fit (solver, monotone FISTA) "
        f"{fit.n_iter} iterations {t_fit:.1f} s; FISTA {n_fista} iterations {t_fista:.1f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--out", default=None)
    parser.add_argument("--skip-parts", action="store_true", help="only the full runs")
    args = parser.parse_args()
    full_runs(args.samples, args.repeats, args.out)
    if not args.skip_parts:
        fast_vs_fit(min(args.samples, 200), 5)


if __name__ == "__main__":
    main()
