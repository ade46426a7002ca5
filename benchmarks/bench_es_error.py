"""Where the end-systolic position error of the mouse phantom comes from.

Analyzes one phantom (default: the mouse preset, seed 0) with SDM-L1+L2 and
decomposes the ES median model-point error (``es_median_error_mm`` of
:func:`sdm_logic.demo.score`):

- the tracks at ES against the truth, per point kind and wall third, of every
  grid-tagged plane: (a) against where the plane's tags appear
  (:meth:`sdm_logic.phantom.Phantom.apparent_inplane`: the tracking error) and
  (b) against the in-plane position of the material point tracked (what the
  solver takes the observation to be); the difference of the two is the
  through-plane motion of SA slices, which moves other material into the
  slice;
- the model points: the error split into radial, circumferential and
  longitudinal components and by wall third;
- refits of the same model and factorization: to the observations as
  tracked without the move from the tag-line crossing to the material point
  (:mod:`sdm_logic.crossing`), and to oracle tracks: the apparent positions
  (perfect tracking) and the material points' true in-plane positions
  (perfect tracking of material points), with ``lam`` x0.1 and x10 on the
  latter (the model's interpolation and smoothing floor).

Run: ``python benchmarks/bench_es_error.py [--seed N] [--set NAME=VALUE ...]``.
"""

from __future__ import annotations

import numpy as np
from phantom_args import analyzed_phantom

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import Phantom
from sdm_logic.pipeline import AnalysisResult, control_observations
from sdm_logic.solver import SparseDeformableModel
from sdm_logic.tagging.tracks import DENSE, INTERSECTION, TAG_LINE

LAYERS = {"endo": (0.0, 1 / 3), "mid": (1 / 3, 2 / 3), "epi": (2 / 3, 1.0 + 1e-9)}
KINDS = {"intersections": INTERSECTION, "tag lines": TAG_LINE, "dense": DENSE}


def oracle_tracks(phantom: Phantom, result: AnalysisResult) -> tuple[np.ndarray, np.ndarray]:
    """Apparent and material in-plane positions (F, m, 3), mm, of every track; NaN where
    undefined (stripe planes, points off the myocardium)."""
    tracks, study = result.tracks, result.study
    apparent = np.full(tracks.positions.shape, np.nan)
    material = np.full(tracks.positions.shape, np.nan)
    for n, plane in enumerate(study.planes):
        sel = np.flatnonzero(tracks.plane == n)
        if not sel.size or phantom.tags[n].n_sets != 2:
            continue
        geo, ed = plane.geometry, tracks.ed_positions[sel]
        for f in range(study.n_frames):
            ij = phantom.apparent_inplane(n, tracks.pixels[0, sel], f)
            apparent[f, sel] = geo.index_to_physical(ij)
            moved = phantom.motion.forward(ed, f)
            # the material point's in-plane position: its motion minus the through-plane part
            material[f, sel] = moved - ((moved - geo.origin) @ geo.normal)[:, None] * geo.normal
    return apparent, material


def track_table(phantom: Phantom, result: AnalysisResult, apparent, material) -> list[str]:
    """Median in-plane track error (mm) at ES per kind and wall third, both references."""
    tracks, es = result.tracks, phantom.es_frame
    grid = np.isfinite(apparent[es]).all(axis=1) & tracks.valid[es]
    w = phantom.motion.wall_coordinates(tracks.ed_positions)[0]
    two = tracks.basis[:, :, 1].any(axis=1)  # two observed directions
    lines = []
    for ref_name, ref in (("apparent", apparent[es]), ("material", material[es])):
        d = tracks.positions[es] - ref
        # observed components only (tag lines see their tag normal)
        comp = np.einsum("mkc,mk->mc", tracks.basis, d)
        err = np.where(two, np.linalg.norm(comp, axis=1), np.abs(comp[:, 0]))
        for kind_name, kind in KINDS.items():
            for sa in (True, False):
                sel = grid & (tracks.kind == kind) & (np.isin(tracks.plane, _sa(result)) == sa)
                cells = []
                for lo, hi in LAYERS.values():
                    s = sel & (w >= lo) & (w < hi)
                    cells.append(f"{np.median(err[s]):.4f}" if s.any() else "-")
                allc = f"{np.median(err[sel]):.4f}" if sel.any() else "-"
                lines.append(f"| {ref_name} | {'SA' if sa else 'LA'} | {kind_name} | "
                             f"{int(sel.sum())} | {allc} | " + " | ".join(cells) + " |")
    return lines


def _sa(result: AnalysisResult) -> list[int]:
    return [n for n, p in enumerate(result.study.planes) if p.kind == "SA"]


def model_table(phantom: Phantom, result: AnalysisResult, positions: np.ndarray) -> str:
    """ES median error and median |component| (radial, circ, long), mm, per wall third."""
    pts, es = result.model.points, phantom.es_frame
    true = phantom.motion.forward(pts, es)
    ok = np.isfinite(true).all(axis=1)
    d = positions[es] - true
    q = phantom.motion.cardiac_frame(pts)
    comp = np.abs(np.einsum("nk,nkc->nc", d, q))
    w = phantom.motion.wall_coordinates(pts)[0]
    cells = [f"{np.median(np.linalg.norm(d[ok], axis=1)):.4f}"]
    cells += [f"{np.median(comp[ok, c]):.4f}" for c in range(3)]
    for lo, hi in LAYERS.values():
        s = ok & (w >= lo) & (w < hi)
        cells.append(f"{np.median(np.linalg.norm(d[s], axis=1)):.4f}")
    return " | ".join(cells)


def refit(result: AnalysisResult, targets: np.ndarray, lam: float | None = None) -> np.ndarray:
    """Model positions (F, n, 3) of SDM-L1+L2 refitted to ``targets`` (F, m, 3) (NaN: none)."""
    tracks, used, model, p = result.tracks, result.used, result.model, result.params
    valid = tracks.valid[:, used] & np.isfinite(targets[:, used]).all(axis=2)
    sdm = SparseDeformableModel(model.points, graph=model.graph)
    basis = control_observations(result.study, tracks)[0][used]
    system = sdm.system(model.control_idx, lam=lam or p.lam, basis=basis)
    fit = sdm.fit(model.control_idx, np.where(valid[..., None], targets[:, used], np.nan),
                  method=p.method, lam=lam or p.lam, gamma=p.gamma, group=p.group,
                  valid=valid, system=system)
    return fit.positions


def main() -> None:
    phantom, result = analyzed_phantom(__doc__.splitlines()[0], "la_tags=stripe")
    s = score(phantom, result, truth_curves(phantom, result))
    print(f"SDM-L1+L2 ES median error {s['es_median_error_mm']:.4f} mm, all-frame mean "
          f"{s['mean_error_mm']:.4f} mm")
    apparent, material = oracle_tracks(phantom, result)
    print("\ntracks at ES, median in-plane error of the observed components (mm)")
    print("| against | planes | kind | points | all | endo | mid | epi |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(track_table(phantom, result, apparent, material)))
    print("\nmodel points at ES (mm): median |error| | radial | circ | long | endo | mid | epi")
    runs = {"as analyzed (observations moved to the material points)": result.positions,
            "observations at the tag-line crossings (no sdm_logic.crossing)":
                refit(result, result.tracks.positions),
            "oracle: apparent positions (perfect tracking)": refit(result, apparent),
            "oracle: material in-plane positions": refit(result, material)}
    lam = result.params.lam
    for factor in (0.1, 10.0):
        runs[f"oracle material, lam x{factor:g}"] = refit(result, material, lam * factor)
    for name, pos in runs.items():
        print(f"| {name} | " + model_table(phantom, result, pos) + " |")


if __name__ == "__main__":
    main()
