"""Where sparse SA coverage loses radial strain: mid-ventricular ES strain by distance to a slice.

    python benchmarks/bench_slice_gap.py [--seed 0] [--set n_sa=3 sa_spacing=1.8 sa_base_offset=1.2]

Simulates the phantom with the given parameters (mouse defaults otherwise),
analyzes it with SDM-L1+L2 and prints, for the model points of the
mid-ventricular segments (7-12) binned by their distance to the nearest SA
plane, the mean end-systolic Err and Ecc of three strain fields: the fit's,
the one :func:`sdm_logic.strain.compute` gives from the phantom's true
positions of the same points (the strain estimator's own bias), and the
phantom's analytic deformation gradient (the truth).  What the fit loses
beyond the estimator's bias is the model's interpolation between slices.
"""

from __future__ import annotations

import numpy as np
from phantom_args import analyzed_phantom

from sdm_logic.strain import compute, green_lagrange, to_cardiac

BINS = (0.0, 0.2, 0.4, 0.6, 0.9, 2.0)  # distance to the nearest SA plane, in slice thicknesses


def main() -> None:
    phantom, result = analyzed_phantom(__doc__.splitlines()[0], "n_sa=3 sa_spacing=1.8")
    es, pts = phantom.es_frame, result.model.points
    sa = [p.geometry for p in result.study.sa_planes]
    normal = sa[0].normal
    height = (pts - sa[0].origin) @ normal
    slices = np.array([(g.origin - sa[0].origin) @ normal for g in sa])
    gap = np.min(np.abs(height[:, None] - slices[None]), axis=1) / sa[0].thickness

    true_pos = np.stack([phantom.motion.forward(pts, f) for f in range(result.study.n_frames)])
    defined = np.isfinite(true_pos).all(axis=(0, 2))  # the analytic map is undefined off the LV
    of_truth = compute(result.model, np.where(defined[None, :, None], true_pos, result.positions),
                       reference=0, rv_insertion=result.study.rv_insertion).values[es]
    F = phantom.motion.deformation_gradient(pts, es)
    F[~defined] = np.eye(3)
    truth = to_cardiac(green_lagrange(F[None]), result.strain.frame)[0]
    fitted = result.strain.values[es]

    seg = result.strain.segments
    mid = (seg >= 7) & (seg <= 12) & defined
    print(f"SA planes at {np.round(slices, 2).tolist()} mm, {sa[0].thickness} mm thick; "
          f"{mid.sum()} mid-ventricular model points")
    print("distance to a slice (thicknesses)  points | Err: fit  of true positions  truth |"
          " Ecc: fit  of true positions  truth")
    rows = [("all", mid)] + [(f"{lo:.1f} .. {hi:.1f}", mid & (gap >= lo) & (gap < hi))
                             for lo, hi in zip(BINS[:-1], BINS[1:], strict=True)]
    for label, sel in rows:
        if sel.any():
            cells = [f"{e[sel, c].mean():+.3f}" for c in (0, 1) for e in (fitted, of_truth, truth)]
            print(f"{label:>34s} {sel.sum():7d} |      " + "  ".join(cells[:3])
                  + " |      " + "  ".join(cells[3:]))


if __name__ == "__main__":
    main()
