"""Speed of the strain pipeline on LV-sized point clouds: ``python benchmarks/bench_strain.py``.

Prints medians of several runs of :func:`sdm_logic.strain.deformation_gradients`
(all frames at once) and of :func:`sdm_logic.strain.compute` + ``curves``.
"""

from __future__ import annotations

import time

import numpy as np

from sdm_logic.strain import compute, curves, deformation_gradients
from sdm_logic.testing import make_lv_model, twist


def median_time(fn, runs: int = 5) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    n_frames = 30
    for spacing in (0.45, 0.3, 0.22):
        m = make_lv_model(spacing)
        X = m.points
        ks = 0.05 * np.sin(np.linspace(0, np.pi, n_frames))
        pos = np.stack([twist(X, m.apex, m.long_axis, k) for k in ks])
        for order in (1, 2):
            tg = median_time(lambda: deformation_gradients(X, pos, m.graph, order=order))  # noqa: B023
            tc = median_time(lambda: curves(compute(m, pos, order=order)))  # noqa: B023
            print(
                f"n = {len(X):6d} points, E = {len(m.graph.edges):7d} edges, F = {n_frames}, "
                f"order {order}: deformation_gradients {tg:.3f} s, compute + curves {tc:.3f} s "
                "(median of 5)"
            )


if __name__ == "__main__":
    main()
