"""Where radial strain is lost: per-layer radial displacement at end-systole against the truth.

Analyses one phantom with SDM-L1+L2 (:func:`sdm_logic.pipeline.compare_methods`,
automatic tag detection) and prints, at the end-systolic frame:

- the strain estimator's own bias: the mid-ventricular peak Err of
  :func:`sdm_logic.strain.compute` fed the *true* model-point positions, minus
  the analytic peak (what no tracking can remove);
- the model: mean radial displacement error (mm, outward positive) of the
  mid-ventricular model points (axial coordinate 0.35-0.65) in the endocardial,
  mid-wall and epicardial thirds of the ED wall;
- the tracks: the same for the valid tracked points of every grid-tagged SA
  plane, against where the phantom's tag points appear in that plane
  (:meth:`sdm_logic.phantom.Phantom.apparent_inplane`), per point kind.

Run: ``python benchmarks/bench_radial_bias.py [--set NAME=VALUE ...]`` (phantom
parameters, e.g. ``la_tags=stripe sa_tag_angle_deg=45``).
"""

from __future__ import annotations

import numpy as np
from phantom_args import analyzed_phantom

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import Phantom
from sdm_logic.pipeline import AnalysisResult
from sdm_logic.strain import compute, curves
from sdm_logic.tagging.tracks import DENSE, INTERSECTION, TAG_LINE

LAYERS = {"endo": (0.0, 1 / 3), "mid": (1 / 3, 2 / 3), "epi": (2 / 3, 1.0 + 1e-9)}
KINDS = {"all": None, "intersections": INTERSECTION, "tag lines": TAG_LINE, "dense": DENSE}


def radial(phantom: Phantom, ed: np.ndarray, now: np.ndarray) -> np.ndarray:
    """Radial components (N,) of the displacements ``now - ed`` (N, 3), mm, outward positive."""
    e_r = phantom.motion.cardiac_frame(ed)[..., :, 0]
    return np.einsum("nk,nk->n", now - ed, e_r)


def layer_means(w: np.ndarray, values: np.ndarray, keep: np.ndarray) -> list[float]:
    """Means of ``values`` over ``keep`` in the ED wall thirds of transmural coordinate ``w``."""
    return [float(np.mean(values[keep & (w >= lo) & (w < hi)])) if np.any(
        keep & (w >= lo) & (w < hi)) else float("nan") for lo, hi in LAYERS.values()]


def estimator_bias(phantom: Phantom, result: AnalysisResult, truth_peak: float) -> float:
    """Mid-ventricular peak Err of the strain estimator on the true positions, minus the truth."""
    pts = result.model.points
    true = np.stack([phantom.motion.forward(pts, f) for f in range(result.study.n_frames)])
    defined = np.isfinite(true).all(axis=(0, 2))
    true = np.where(defined[None, :, None], true, result.positions)
    c = curves(compute(result.model, true, rv_insertion=result.study.rv_insertion),
               frame_times=result.study.frame_times)
    return float(c.peak[c.labels.index("mid"), 0] - truth_peak)


def model_layers(phantom: Phantom, result: AnalysisResult) -> tuple[list[float], list[float]]:
    """True and fitted mean radial displacement (mm) per wall third, mid-ventricle."""
    pts, es = result.model.points, phantom.es_frame
    true = phantom.motion.forward(pts, es)
    w, zeta, _ = phantom.motion.wall_coordinates(pts)
    keep = (zeta > 0.35) & (zeta < 0.65) & np.isfinite(true).all(axis=1)
    true = np.where(keep[:, None], true, pts)
    return (layer_means(w, radial(phantom, pts, true), keep),
            layer_means(w, radial(phantom, pts, result.positions[es]), keep))


def track_layers(phantom: Phantom, result: AnalysisResult) -> dict[str, dict[str, list[float]]]:
    """Per grid-tagged SA plane and point kind: mean radial track error (mm) per wall third."""
    tracks, es, out = result.tracks, phantom.es_frame, {}
    for n, plane in enumerate(result.study.planes):
        sel = tracks.plane == n
        if plane.kind != "SA" or phantom.tags[n].n_sets != 2 or not sel.any():
            continue
        ed = tracks.ed_positions[sel]
        seen = plane.geometry.index_to_physical(
            phantom.apparent_inplane(n, tracks.pixels[0, sel], es))
        err = radial(phantom, ed, tracks.positions[es, sel]) - radial(phantom, ed, seen)
        w = phantom.motion.wall_coordinates(ed)[0]
        ok = tracks.valid[es, sel] & np.isfinite(err)
        out[plane.name] = {
            name: layer_means(w, err, ok if kind is None else ok & (tracks.kind[sel] == kind))
            for name, kind in KINDS.items()
        }
    return out


def main() -> None:
    phantom, result = analyzed_phantom(__doc__.splitlines()[0],
                                       "la_tags=stripe sa_tag_angle_deg=45")
    truth = truth_curves(phantom, result)
    s = score(phantom, result, truth)
    mid = truth.labels.index("mid")
    print(f"SDM-L1+L2 peak mid Err error {s['peak_Err_error']:+.4f} (truth "
          f"{truth.peak[mid, 0]:.4f}); estimator on true positions "
          f"{estimator_bias(phantom, result, truth.peak[mid, 0]):+.4f}")
    true, fitted = model_layers(phantom, result)
    print("radial displacement at ES, mm (endo / mid / epi third of the ED wall)")
    print("model, mid-ventricle: truth " + " / ".join(f"{v:+.4f}" for v in true)
          + "; error " + " / ".join(f"{b - a:+.4f}" for a, b in zip(true, fitted, strict=True)))
    for name, kinds in track_layers(phantom, result).items():
        print(f"tracks {name}: " + "; ".join(
            f"{kind} " + " / ".join(f"{v:+.4f}" for v in vals) for kind, vals in kinds.items()))


if __name__ == "__main__":
    main()
