"""Benchmark and acceptance numbers of the meshless LV model (issue 6).

Builds the model of the default phantom several times and prints the median
build time, then the accuracy figures of the last build against the phantom's
ground truth:

    python benchmarks/bench_model.py [--repeats 3] [--render docs/images/model.png]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import pyvista as pv
from scipy.spatial import cKDTree

from sdm_logic.model import build_model
from sdm_logic.phantom import PhantomParameters, simulate


def _distance(surface: pv.PolyData, points: np.ndarray) -> np.ndarray:
    cloud = pv.PolyData(np.asarray(points, float))
    return np.abs(cloud.compute_implicit_distance(surface)["implicit_distance"])


def _stats(d: np.ndarray) -> str:
    return f"mean {d.mean():.3f}  p95 {np.percentile(d, 95):.3f}  max {d.max():.3f}"


def accuracy(model, phantom) -> None:
    """Print the acceptance figures of issue 6 for one model."""
    mo, study = phantom.motion, phantom.study
    px = float(min(p.geometry.spacing.min() for p in study.planes))
    t_sa = [p.geometry.origin @ mo.long_axis for p in study.sa_planes]
    lo, hi = min(t_sa), max(t_sa)
    planes = [p.geometry for p in study.planes]
    pairs = (
        ("endo", model.endo, model.contours.endo, mo.endo_surface),
        ("epi", model.epi, model.contours.epi, mo.epi_surface),
    )
    for name, surface, contour, true in pairs:
        print(
            f"{name:4s} surface -> its contour points (px): "
            f"{_stats(_distance(surface, contour) / px)}"
        )
        q = np.asarray(surface.points)
        t = q @ mo.long_axis
        off = np.min([np.abs(g.distance(q)) for g in planes], axis=0) > 2 * px
        held = (t >= lo) & (t <= hi) & off
        d = _distance(true, q[held]) / px
        print(
            f"{name:4s} held-out, between slices -> true surface (px, n={held.sum()}): {_stats(d)}"
        )
    inside = mo.inside_myocardium(model.points)
    print(
        f"model points inside the true myocardium: {inside.mean():.4f} "
        f"({inside.sum()}/{inside.size})"
    )
    samples = mo.sample_myocardium(0.05)
    ts = samples @ mo.long_axis
    dist, _ = cKDTree(model.points).query(samples[(ts >= lo) & (ts <= hi)])
    print(
        f"true myocardium, apical..basal slice, within one spacing: "
        f"{np.mean(dist <= model.spacing):.4f}"
    )
    cap = samples[ts < lo]
    dist, _ = cKDTree(model.points).query(cap)
    print(
        f"apical cap below the last SA slice within one spacing: "
        f"{np.mean(dist <= model.spacing):.4f}"
    )
    print(
        f"apex error {np.linalg.norm(model.apex - mo.apex):.4f} mm, base center error "
        f"{np.linalg.norm(model.base_center - mo.base_center):.4f} mm"
    )
    print(
        f"n points {model.n_points}, cells {len(model.cells)}, spacing {model.spacing:.3f} mm, "
        f"CPD {model.fit_info}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--render", default=None, help="also save a render of the model (PNG)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    phantom = simulate(PhantomParameters(), seed=0)
    print(f"default phantom simulated in {time.perf_counter() - t0:.1f} s")
    times, cpu = [], []
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        model = build_model(phantom.study)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"CPU time of the process per build: median {np.median(cpu):.2f} s; "
        f"1-min load average {load:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"build_model(default phantom): median {np.median(times):.2f} s over {args.repeats} runs "
        f"(runs: {', '.join(f'{t:.2f}' for t in times)})"
    )
    accuracy(model, phantom)
    if args.render:
        from sdm_logic.model import render_model

        render_model(model, args.render)
        print(f"render written to {args.render}")


if __name__ == "__main__":
    main()
