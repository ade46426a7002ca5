"""Where a sparse SA stack loses its end-systolic accuracy: planes, model geometry, interpolation.

    python benchmarks/bench_sparse_stack.py [--seed 0] [--set n_sa=3 sa_spacing=3.3 ...]

Simulates the phantom with the given parameters (mouse defaults otherwise),
analyzes it with SDM-L1+L2 and prints:

- per plane: labeled ED myocardium (pixels) and the tracks the model uses;
- the model's geometry against the phantom's: the fraction of model points
  inside the true ED myocardium and the fraction of the true myocardium
  (a 0.1 mm grid) within one model spacing of a model point;
- the ES error of the model points by their distance to the nearest tracked
  plane (in model spacings) and by height (apex 0 to base 1), with the
  fraction of all points in each bin: where the error sits;
- the median error per frame;
- refits of the same model and factorization (ES median error, % of the
  median true ES motion, peak mid-ventricular Ecc / Err minus the truth): the
  analysis, oracle tracks of the material points' true in-plane positions
  (perfect tracking, the observation model's floor) and the true 3D positions
  of the control points (every component of every tracked point observed),
  of the SA or the LA control points only (each kind's share), and the true
  positions of every model point (the strain estimator and the model's
  geometry alone): what is left with the true 3D control positions is the
  interpolation between the observed planes, a limit of the data, not of the
  tracking.

Deterministic (seeded phantom, deterministic analysis).
"""

from __future__ import annotations

import numpy as np
from bench_es_error import model_table, oracle_tracks, refit
from phantom_args import analyzed_phantom

from sdm_logic.demo import truth_curves
from sdm_logic.errors import ObservabilityError
from sdm_logic.phantom import Phantom
from sdm_logic.pipeline import AnalysisResult
from sdm_logic.solver import SparseDeformableModel
from sdm_logic.strain import compute, curves

GAP_BINS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf)  # model spacings to the nearest tracked plane
HEIGHT_BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0 + 1e-9)  # apex 0 .. base 1


def plane_table(result: AnalysisResult) -> None:
    """Labeled myocardium and used tracks per plane."""
    study = result.study
    print("| plane | myocardium px | tracks used |\n|---|---|---|")
    for n, p in enumerate(study.planes):
        myo = int((p.labels == study.myocardium_label).sum())
        print(f"| {p.name} | {myo} | {int((result.tracks.plane[result.used] == n).sum())} |")


def geometry(phantom: Phantom, result: AnalysisResult) -> None:
    """The model's points inside the true myocardium, and the true myocardium it covers."""
    from scipy.spatial import cKDTree

    pts, h = result.model.points, result.model.spacing
    inside = phantom.motion.inside_myocardium(pts)
    lo, hi = pts.min(axis=0) - 2 * h, pts.max(axis=0) + 2 * h
    g = np.stack(np.meshgrid(*[np.arange(a, b, 0.1) for a, b in zip(lo, hi, strict=True)],
                             indexing="ij"), axis=-1).reshape(-1, 3)
    g = g[phantom.motion.inside_myocardium(g)]
    covered = cKDTree(pts).query(g)[0] <= h
    print(f"model: {len(pts)} points, spacing {h:.3f} mm; {100 * inside.mean():.1f} % inside "
          f"the true myocardium; {100 * covered.mean():.1f} % of the true myocardium within one "
          "spacing of a model point; per height (apex 0, base 1, of the true myocardium):")
    print("| height | model points inside % | true myocardium covered % |\n|---|---|---|")
    z_pts, z_g = phantom.motion.wall_coordinates(pts)[1], phantom.motion.wall_coordinates(g)[1]
    for lo, hi in zip(HEIGHT_BINS[:-1], HEIGHT_BINS[1:], strict=True):
        a, b = (z_pts >= lo) & (z_pts < hi), (z_g >= lo) & (z_g < hi)
        print(f"| {lo:g}-{hi:g} | {100 * inside[a].mean():.1f} | {100 * covered[b].mean():.1f} |")


def tracked_gap(result: AnalysisResult) -> np.ndarray:
    """(n,) distance of each model point to the nearest plane with used tracks, model spacings."""
    study, pts = result.study, result.model.points
    tracked = np.unique(result.tracks.plane[result.used])
    d = np.stack([np.abs(study.planes[n].geometry.distance(pts)) for n in tracked])
    return d.min(axis=0) / result.model.spacing


def binned(err: np.ndarray, key: np.ndarray, bins, name: str) -> None:
    """Median ES error and share of the points per bin of ``key``."""
    print(f"| {name} | points % | ES median error (mm) |\n|---|---|---|")
    for lo, hi in zip(bins[:-1], bins[1:], strict=True):
        s = (key >= lo) & (key < hi) & np.isfinite(err)
        if s.any():
            print(f"| {lo:g}-{hi:g} | {100 * s.mean():.1f} | {np.median(err[s]):.4f} |")


def scores(phantom: Phantom, result: AnalysisResult, positions: np.ndarray, truth) -> str:
    """ES median error mm (% of the median true ES motion), mid-ventricular peak Ecc, Err error."""
    pts, es = result.model.points, phantom.es_frame
    true = phantom.motion.forward(pts, es)
    ok = np.isfinite(true).all(axis=1)
    err = np.median(np.linalg.norm(positions[es, ok] - true[ok], axis=1))
    motion = np.median(np.linalg.norm(true[ok] - pts[ok], axis=1))
    crv = curves(compute(result.model, positions, reference=0,
                         rv_insertion=result.study.rv_insertion))
    mid = crv.labels.index("mid")
    d = crv.peak[mid] - truth.peak[mid]  # (Err, Ecc, Ell)
    return f"{err:.4f} ({100 * err / motion:.1f} %) | {d[1]:+.3f} | {d[0]:+.3f}"


def true_3d(phantom: Phantom, result: AnalysisResult, kind: str | None = None) -> np.ndarray:
    """LDM positions (F, n, 3) fitted to the true 3D positions of the used control points
    (of the planes of ``kind`` "SA" or "LA" only; None: all)."""
    model, study = result.model, result.study
    plane = result.tracks.plane[result.used]
    keep = np.ones(len(plane), bool) if kind is None else np.isin(
        plane, [n for n, p in enumerate(study.planes) if p.kind == kind])
    idx = model.control_idx[keep]
    targets = np.stack([phantom.motion.forward(model.points[idx], f)
                        for f in range(study.n_frames)])
    valid = np.isfinite(targets).all(axis=2)
    sdm = SparseDeformableModel(model.points, graph=model.graph)
    fit = sdm.fit(idx, np.where(valid[..., None], targets, np.nan),
                  method="ldm", lam=result.params.lam, valid=valid)
    return fit.positions


def main() -> None:
    phantom, result = analyzed_phantom(__doc__.splitlines()[0],
                                       "n_sa=3 sa_spacing=3.3 sa_base_offset=-0.4")
    q = result.quality
    print(f"verdict {q.verdict}: {q.reasons}; notes {result.notes}; {q.coverage}")
    plane_table(result)
    geometry(phantom, result)
    pts, es = result.model.points, phantom.es_frame
    true = np.stack([phantom.motion.forward(pts, f) for f in range(result.study.n_frames)])
    err = np.linalg.norm(result.positions - true, axis=2)
    binned(err[es], tracked_gap(result), GAP_BINS, "model spacings to a tracked plane")
    binned(err[es], phantom.motion.wall_coordinates(pts)[1], HEIGHT_BINS, "height (apex 0)")
    motion = np.linalg.norm(true - pts[None], axis=2)
    print("frame | median error mm | median true motion mm")
    for f in range(1, result.study.n_frames):
        ok = np.isfinite(err[f])
        print(f"{f} | {np.median(err[f, ok]):.4f} | {np.median(motion[f, ok]):.3f}")
    truth = truth_curves(phantom, result)
    material = oracle_tracks(phantom, result)[1]
    print("ES error (mm): median | radial | circ | long | endo | mid | epi")
    print(model_table(phantom, result, result.positions))
    print("| fit | ES median error mm (%) | peak Ecc error | peak Err error |\n|---|---|---|---|")
    exact = np.where(np.isfinite(true), true, result.positions)  # undefined off the LV
    runs = {"analysis": lambda: result.positions,
            "oracle: material in-plane positions": lambda: refit(result, material),
            "oracle: true 3D control positions (LDM)": lambda: true_3d(phantom, result),
            "oracle: true 3D, SA control points only": lambda: true_3d(phantom, result, "SA"),
            "oracle: true 3D, LA control points only": lambda: true_3d(phantom, result, "LA"),
            "true positions of every model point": lambda: exact}
    for name, positions in runs.items():
        try:
            print(f"| {name} | {scores(phantom, result, positions(), truth)} |")
        except ObservabilityError as e:  # e.g. the control points of one SA slice: coplanar
            print(f"| {name} | not determined: {e} | - | - |")


if __name__ == "__main__":
    main()
