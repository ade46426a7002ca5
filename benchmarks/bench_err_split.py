"""Where a variant's radial strain error comes from: the tracks, the fit, or the strain estimator.

    PYTHONPATH=. python benchmarks/bench_err_split.py [VARIANT]   (default "human")

One tracking of the protocol variant (``bench_protocols.VARIANTS``, seed 0, automatic
settings), then the mid-ventricular peak strain errors (Err, Ecc, Ell, against the
phantom's analytic strain at the model points) of:

- ``tracks``: LDM and SDM-L1+L2 fitted to the tracks, as ``sdm run`` does;
- ``material``: the same fits to the true motion of the tracks' ED points (same
  observations lost, in-plane components only, no tag-line crossing correction): the model
  and the strain estimator alone;
- ``estimator``: the strain estimator (first- and second-order fits) applied to the true
  positions of every model point: no model, no tracks.

About 3 min for the human preset.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import bench_protocols as bp
import numpy as np

from sdm_logic.demo import truth_curves
from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.pipeline import AnalysisResult, SDMParameters, _fit, _prepare
from sdm_logic.solver import SparseDeformableModel
from sdm_logic.solver.multifrontal import limited_blas
from sdm_logic.strain import compute, curves


def _peak_errors(phantom, study, model, positions, order=1) -> np.ndarray:
    """Mid-ventricular peak (Err, Ecc, Ell) errors of model positions (F, n, 3)."""
    strain = compute(model, positions, reference=0, rv_insertion=study.rv_insertion, order=order)
    crv = curves(strain, frame_times=study.frame_times)
    result = AnalysisResult(study, None, None, None, model, None, strain, crv, {}, [], None)
    truth = truth_curves(phantom, result)
    mid = crv.labels.index("mid")
    return (crv.peak[mid] - truth.peak[mid])[:3]


def main() -> None:
    name = sys.argv[1] if len(sys.argv) > 1 else "human"
    preset, changes = bp.VARIANTS[name]
    phantom = simulate(PhantomParameters.preset(preset, **changes), seed=0)
    study, params = phantom.study, SDMParameters()
    rows = []
    with limited_blas():
        tracks, basis, used, model, _, _ = _prepare(study, params, None, {})
        sdm = SparseDeformableModel(model.points, graph=model.graph)
        system = sdm.system(model.control_idx, lam=params.lam, basis=basis[used])
        n_frames = study.n_frames
        true = np.stack([phantom.motion.forward(tracks.ed_positions, f) for f in range(n_frames)])
        known = np.isfinite(true).all(axis=2)  # the analytic map is undefined off the LV
        material = replace(tracks, positions=np.nan_to_num(true), valid=tracks.valid & known)
        for method in ("ldm", "l1l2"):
            p = replace(params, method=method)
            fit = _fit(sdm, system, study, model, tracks, used, p)
            rows.append(("tracks", method, _peak_errors(phantom, study, model, fit.positions)))
            valid = material.valid[:, used]
            targets = np.where(valid[:, :, None], material.positions[:, used], np.nan)
            fit = sdm.fit(model.control_idx, targets, method=method, lam=p.lam, gamma=p.gamma,
                          group=p.group, valid=valid, system=system)
            rows.append(("material", method, _peak_errors(phantom, study, model, fit.positions)))
    exact = np.stack([phantom.motion.forward(model.points, f) for f in range(n_frames)])
    off = ~np.isfinite(exact).all(axis=(0, 2))
    exact[:, off] = model.points[off]
    for order in (1, 2):
        rows.append(("estimator", f"order {order}",
                     _peak_errors(phantom, study, model, exact, order=order)))
    print(f"{name}: mid-ventricular peak strain errors")
    print("| observations | fit | Err | Ecc | Ell |\n|---|---|---|---|---|")
    for what, how, e in rows:
        print(f"| {what} | {how} | {e[0]:+.4f} | {e[1]:+.4f} | {e[2]:+.4f} |")


if __name__ == "__main__":
    main()
