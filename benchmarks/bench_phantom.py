"""Speed of the digital phantom (mouse: under 20 s on 2 cores; human preset: under 30 s).

Run: ``python benchmarks/bench_phantom.py [--runs N] [--preset mouse|human]``.  Prints
the median wall and CPU time of :func:`sdm_logic.phantom.simulate` for the preset and of
:func:`sdm_logic.phantom.write_phantom`, plus where the time goes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from sdm_logic.phantom import LVMotion, PhantomParameters, simulate, write_phantom


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--preset", choices=["mouse", "human"], default="mouse")
    args = parser.parse_args()
    p = PhantomParameters.preset(args.preset)
    n_la = len(p.la_view_angles)
    n_img = (p.n_sa + n_la) * p.n_frames
    target = 20 if args.preset == "mouse" else 30
    print(
        f"{args.preset} phantom: {p.n_sa} SA + {n_la} LA planes x {p.n_frames} frames, "
        f"{p.image_size[0]}x{p.image_size[1]} px, {p.supersampling}^2 x {p.slice_samples} "
        f"samples/pixel ({n_img} images)"
    )
    sim, wr = [], []
    for k in range(args.runs):
        ph, w, c = _timed(lambda k=k: simulate(p, seed=k))
        sim.append((w, c))
        with tempfile.TemporaryDirectory() as tmp:
            _, w2, c2 = _timed(lambda tmp=tmp, ph=ph: write_phantom(ph, Path(tmp) / "out"))
        wr.append((w2, c2))
        print(f"  run {k}: simulate {w:.2f} s wall / {c:.2f} s CPU; write {w2:.2f} s wall")
    sim, wr = np.array(sim), np.array(wr)
    print(
        f"simulate median: {np.median(sim[:, 0]):.2f} s wall, {np.median(sim[:, 1]):.2f} s CPU "
        f"(target < {target} s)"
    )
    print(f"write_phantom median: {np.median(wr[:, 0]):.2f} s wall")
    m = LVMotion(p)
    X = m.sample_myocardium(0.1 * p.wall_thickness)
    x = m.forward(X, 8)
    _, w, _ = _timed(lambda: m.inverse(x, 8))
    print(f"inverse map: {X.shape[0] / w / 1e6:.2f} M points/s ({X.shape[0]} points)")
    print(f"max |inverse(forward(X)) - X| = {np.max(np.abs(m.inverse(x, 8) - X)):.2e} mm")


if __name__ == "__main__":
    main()
