"""Benchmark of ``sdm validate``: the full default run (1000 samples x every setting).

Prints the wall time of each full run and their median, the solver iterations
of the last run, and then the parts on one setting: one dense ``predict``, an
SDM-L1+L2 fit at a small gamma, and SDM-L1 on a factorization at ``l1_lam``
(ADMM penalty ``rho / 2 = l1_lam``) against one at
:data:`~sdm_logic.validation.experiments.L1_ADMM_PENALTY` (what the run uses).
Usage::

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
from sdm_logic.validation.experiments import L1_ADMM_PENALTY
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


def timed(f):
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def parts(samples: int, repeats: int) -> None:
    lv = synthetic_lv()
    sdm = SparseDeformableModel(lv.points)
    d, g = sdm.graph.median_distance, 0.1 * sdm.default_gamma()
    system, dt = timed(lambda: sdm.system(lv.control_idx, dense=True))
    print(
        f"factorization + dense responses: {dt:.2f} s "
        f"(n = {len(lv.points)}, m = {len(lv.control_idx)})"
    )
    draws = _draw(lv, samples, 10, d, Perturbation(), np.random.SeedSequence(0))
    tgt = draws.targets(lv.control_idx, 0.1 * d, 10)
    S = np.random.default_rng(0).normal(size=(3 * len(lv.control_idx), samples))
    ts = [timed(lambda: system.predict(S))[1] for _ in range(repeats)]
    print(f"predict: median {statistics.median(ts) * 1e3:.1f} ms per iteration")
    idx, kw = lv.control_idx, dict(tol=1e-4, max_iter=5000)
    fit, dt = timed(lambda: sdm.fit(idx, tgt, method="l1l2", gamma=g, system=system, **kw))
    print(f"L1+L2 at gamma = {g:.4f} mm, {samples} samples: {fit.n_iter} iterations {dt:.1f} s")
    l1_lam = sdm.default_gamma()
    for penalty in (l1_lam, L1_ADMM_PENALTY):
        sys_p = sdm.system(idx, lam=penalty, dense=True)
        fit, dt = timed(lambda s=sys_p: sdm.fit(idx, tgt, method="l1", lam=l1_lam, system=s, **kw))
        print(f"L1 (lam = {l1_lam:.4f} mm) at ADMM penalty {penalty:.4g}: "
              f"{fit.n_iter} iterations {dt:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--out", default=None)
    parser.add_argument("--skip-parts", action="store_true", help="only the full runs")
    args = parser.parse_args()
    full_runs(args.samples, args.repeats, args.out)
    if not args.skip_parts:
        parts(min(args.samples, 200), 5)


if __name__ == "__main__":
    main()
