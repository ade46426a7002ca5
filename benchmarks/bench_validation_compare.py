"""Side by side: validation/fast.py against the solver's own paths on the full ``sdm validate``.

Records every solver call of one ``run_validation`` (method, targets, gamma), then replays
each call with both implementations, alternating which goes first, ``--repeats`` times, and
prints per method the median over repeats of the summed wall time, iterations and the max
|difference| of positions (mm).  Then the same on one single-sample problem of pipeline size.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sdm_logic.solver import SparseDeformableModel
from sdm_logic.solver.multifrontal import limited_blas
from sdm_logic.validation import LVShape, ValidationSettings, experiments, synthetic_lv
from sdm_logic.validation.fast import admm_l1, fista_l1l2
from sdm_logic.validation.synthetic import Perturbation, _draw


def record_calls(settings: ValidationSettings) -> list[tuple[str, np.ndarray, float | None]]:
    calls = []
    original = experiments._Runner.run

    def run(self, ex, draws, method, targets, gamma=None):
        calls.append((method, targets, gamma))
        return np.zeros(len(targets))

    experiments._Runner.run = run
    try:
        experiments.run_validation(settings, progress=False)
    finally:
        experiments._Runner.run = original
    return calls


def timed(f):
    t = time.perf_counter()
    out = f()
    return time.perf_counter() - t, out


def paths(sdm, idx, systems, l1_lam, tol, max_iter, one_thread_fast=False):
    """name -> method -> callable(targets, gamma) -> (positions, n_iter)."""
    pts = sdm.points

    def fast_l1l2(tgt, g):
        pos, _, n, _ = fista_l1l2(systems["lam"], pts, tgt, g, tol=tol, max_iter=max_iter)
        return pos, n

    def fast_l1(tgt, g):
        pos, n, _ = admm_l1(systems["penalty"], pts, tgt, l1_lam, tol=tol, max_iter=max_iter)
        return pos, n

    def solver(method, system, lam):
        def f(tgt, g):
            fit = sdm.fit(idx, tgt, method=method, lam=lam, gamma=g, system=system, tol=tol,
                          max_iter=max_iter)
            return fit.positions, fit.n_iter
        return f

    def one_thread(f):
        def g(tgt, gamma):
            with limited_blas():
                return f(tgt, gamma)
        return g

    impl = {
        "fast": {"l1l2": fast_l1l2, "l1": fast_l1},
        "solver": {"l1l2": solver("l1l2", systems["lam"], 1.0),
                   "l1": solver("l1", systems["l1_lam"], l1_lam)},
    }
    if one_thread_fast:
        impl["fast1"] = {"l1l2": one_thread(fast_l1l2), "l1": one_thread(fast_l1)}
    return impl


def compare(calls, impl, repeats, reference=None, once=()):
    methods = ("l1l2", "l1")
    times = {(k, m): [] for k in impl for m in methods}
    iters = {(k, m): 0 for k in impl for m in methods}
    diff = dict.fromkeys(methods, 0.0)
    err = {(k, m): 0.0 for k in impl for m in methods}
    for rep in range(repeats):
        total = dict.fromkeys(times, 0.0)
        for i, (method, tgt, g) in enumerate(calls):
            if method not in methods:
                continue
            order = list(impl) if (rep + i) % 2 == 0 else list(impl)[::-1]
            pos = {}
            for k in order:
                if rep > 0 and (k, method) in once:
                    continue
                dt, (pos[k], n) = timed(lambda f=impl[k][method], t=tgt, g=g: f(t, g))
                total[k, method] += dt
                if rep == 0:
                    iters[k, method] += n
            if rep == 0:
                diff[method] = max(diff[method], float(np.abs(pos["fast"] - pos["solver"]).max()))
                if reference is not None:
                    ref, _ = reference[method](tgt, g)
                    for k in impl:
                        err[k, method] = max(err[k, method], float(np.abs(pos[k] - ref).max()))
        for key in times:
            if rep == 0 or key not in once:
                times[key].append(total[key])
        print(f"repeat {rep + 1}: " + ", ".join(f"{k}/{m} {total[k, m]:.1f} s" for k, m in total),
              flush=True)
    for m in methods:
        for k in impl:
            t = times[k, m]
            print(f"{m:5s} {k:7s}: median {statistics.median(t):7.2f} s "
                  f"(runs {', '.join(f'{x:.2f}' for x in t)}), iterations {iters[k, m]}"
                  + (f", max |position - reference| {err[k, m]:.2e} mm" if reference else ""))
        print(f"{m:5s} max |position difference| fast vs solver: {diff[m]:.2e} mm")


def full_workload(samples: int, repeats: int, tol: float, reference: bool) -> None:
    s = ValidationSettings(samples=samples, tol=tol)
    calls = record_calls(s)
    lv = synthetic_lv(s.shape)
    sdm = SparseDeformableModel(lv.points, neighbors=s.neighbors)
    l1_lam = s.lam * sdm.default_gamma()
    systems = {}
    for name, lam in (("lam", s.lam), ("penalty", experiments.L1_ADMM_PENALTY),
                      ("l1_lam", l1_lam)):
        dt, systems[name] = timed(lambda lam=lam: sdm.system(lv.control_idx, lam=lam, dense=True))
        print(f"factorization + dense responses at lam = {lam:.4g}: {dt:.2f} s")
    print(f"full workload: {len(calls)} calls x {samples} samples, tol {tol}")
    ref = None
    if reference:
        ref = paths(sdm, lv.control_idx, systems, l1_lam, 1e-10, 100_000)["solver"]
    compare(calls, paths(sdm, lv.control_idx, systems, l1_lam, tol, s.max_iter), repeats, ref)


def single_sample(repeats: int, tol: float, spacing: float) -> None:
    lv = synthetic_lv(LVShape(spacing=spacing))
    sdm = SparseDeformableModel(lv.points)
    d, g = sdm.graph.median_distance, sdm.default_gamma()
    l1_lam = g
    draws = _draw(lv, 1, 10, d, Perturbation(), np.random.SeedSequence(0))
    tgt = draws.targets(lv.control_idx, 0.1 * d, 10)
    calls = [("l1l2", tgt, g), ("l1", tgt, None)]
    systems = {True: {}, False: {}}
    for dense in (True, False):
        for name, lam in (("lam", 1.0), ("penalty", experiments.L1_ADMM_PENALTY),
                          ("l1_lam", l1_lam)):
            dt, systems[dense][name] = timed(
                lambda lam=lam, dense=dense: sdm.system(lv.control_idx, lam=lam, dense=dense))
            print(f"factorization (dense responses: {dense}) at lam = {lam:.4g}: {dt:.2f} s")
    tight = paths(sdm, lv.control_idx, systems[True], l1_lam, 1e-10, 100_000)
    ref = {"l1l2": tight["solver"]["l1l2"], "l1": tight["fast"]["l1"]}
    for dense in (False, True):
        print(f"single sample, n = {len(lv.points)}, m = {len(lv.control_idx)}, "
              f"dense = {dense}, tol {tol}")
        impl = paths(sdm, lv.control_idx, systems[dense], l1_lam, tol, 5000, True)
        # SDM-L1 at rho / 2 = l1_lam without dense responses takes minutes: timed once
        compare(calls, impl, repeats, ref, once=() if dense else (("solver", "l1"),))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--tol", type=float, default=1e-4)
    parser.add_argument("--spacing", type=float, default=0.27)
    parser.add_argument("--skip-full", action="store_true")
    parser.add_argument("--skip-single", action="store_true")
    parser.add_argument("--reference", action="store_true",
                        help="also compare with the solver at tol 1e-10 (slow at 1000 samples)")
    args = parser.parse_args()
    if not args.skip_full:
        full_workload(args.samples, args.repeats, args.tol, args.reference)
    if not args.skip_single:
        single_sample(args.repeats, args.tol, args.spacing)


if __name__ == "__main__":
    main()
