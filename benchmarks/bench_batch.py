"""Speed of ``sdm batch`` (dask.distributed, 2 worker processes) against serial runs.

Serial = the studies analyzed one after another in one process, each as ``sdm
run`` does it (read, analyze, write atomically; NumPy/BLAS free to use every
core).  Batch = :func:`sdm_logic.batch.run_batch` on a new ``LocalCluster``
with ``--workers`` single-threaded processes, cluster start-up and
aggregation included.  Prints every repeat and the medians.

    python benchmarks/bench_batch.py [--studies 8] [--frames 10] [--repeats 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from sdm_logic.batch import read_cohort, run_batch, write_cohort
from sdm_logic.batch.run import analyze_entry
from sdm_logic.phantom import PhantomParameters
from sdm_logic.pipeline import SDMParameters


def serial(entries, out: Path, params: SDMParameters) -> float:
    t0 = time.perf_counter()
    for e in entries:
        outcome = analyze_entry(e, params, out / e.study)
        if not outcome.ok:
            raise SystemExit(f"serial run of {e.study} failed: {outcome.message}")
    return time.perf_counter() - t0


def batch(table: Path, out: Path, params: SDMParameters, workers: int) -> float:
    t0 = time.perf_counter()
    report = run_batch(table, out, params, workers=workers)
    if report.failures:
        raise SystemExit(f"batch failed: {report.failures}")
    return time.perf_counter() - t0


def max_difference(a: Path, b: Path) -> float:
    """Largest difference of two study folders: strain curves, peaks, mesh points and strain."""
    import csv
    import json

    import numpy as np
    import pyvista as pv

    def curves(folder):
        with open(folder / "strain_curves.csv", newline="") as fh:
            return np.array([float(r["value"]) for r in csv.DictReader(fh)])

    def peaks(folder):
        p = json.loads((folder / "summary.json").read_text())["peaks"]
        return np.array([np.nan if c["peak"] is None else c["peak"]
                         for s in p.values() for c in s.values()])

    diffs = [np.nanmax(np.abs(curves(a) - curves(b))), np.nanmax(np.abs(peaks(a) - peaks(b)))]
    for fa, fb in zip(sorted((a / "mesh").glob("*.vtu")), sorted((b / "mesh").glob("*.vtu")),
                      strict=True):
        ga, gb = pv.read(fa), pv.read(fb)
        diffs.append(np.max(np.abs(ga.points - gb.points)))
        diffs += [np.max(np.abs(ga.point_data[k] - gb.point_data[k])) for k in ("Ecc", "Err")]
    return float(max(diffs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--studies", type=int, default=8, help="phantom studies (half infarct)")
    ap.add_argument("--frames", type=int, default=10, help="frames per phantom study")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", type=Path, help="keep the last batch's cohort.png here")
    args = ap.parse_args()
    params = SDMParameters()
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        table = write_cohort(root / "cohort", args.studies, infarct_fraction=0.5,
                             seed=args.seed, base=PhantomParameters(n_frames=args.frames))
        print(f"cohort of {args.studies} studies, {args.frames} frames: "
              f"simulated in {time.perf_counter() - t0:.1f} s")
        entries = read_cohort(table)
        times = {"serial": [], "batch": []}
        for r in range(args.repeats):
            for kind in ("serial", "batch"):  # interleaved: load drifts hit both alike
                out = root / f"{kind}-{r}"
                dt = (serial(entries, out, params) if kind == "serial"
                      else batch(table, out, params, args.workers))
                times[kind].append(dt)
                print(f"repeat {r}: {kind:6s} {dt:7.1f} s", flush=True)
            diff = max(max_difference(root / f"serial-{r}" / e.study,
                                      root / f"batch-{r}" / "studies" / e.study) for e in entries)
            print(f"repeat {r}: batch vs serial, largest difference over all studies {diff:.3g}")
            if args.figure is not None:
                shutil.copy(root / f"batch-{r}" / "cohort.png", args.figure)
            for kind in ("serial", "batch"):
                shutil.rmtree(root / f"{kind}-{r}")
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"median serial {med['serial']:.1f} s, median batch ({args.workers} workers) "
              f"{med['batch']:.1f} s, speed-up {med['serial'] / med['batch']:.2f}x")


if __name__ == "__main__":
    main()
