"""Human variants outside the protocol matrix: one line per variant and method, the reasons.

    PYTHONPATH=. python benchmarks/bench_generality.py ["NAME|NAME..."] [OUT.json]

Each variant is the human preset with a few parameters changed (tag angle, SNR, frames,
pixel and tag size, stripe SA tags, two LA views, an infarct, 6 mm slices), simulated with
seed 0 and analyzed by ``bench_protocols.run_variant`` (automatic settings, LDM and
SDM-L1+L2), in this process one after the other.  Prints ES error (% of the true ES
displacement), mid-ventricular peak strain errors, the verdict and, for SDM-L1+L2, its
reasons; writes the rows as JSON (default ``generality.json``).  About 2-10 min a variant.
"""

from __future__ import annotations

import json
import sys
import time

import bench_protocols as bp

EXTRA = {
    "human tags 20deg": ("human", {"tag_angle_deg": 20.0}),
    "human tags 33deg": ("human", {"tag_angle_deg": 33.0}),
    "human 1.5mm px 6mm tags": ("human", {"pixel_spacing": 1.5, "tag_spacing": 6.0,
                                          "image_size": (140, 140)}),
    "human SNR 10": ("human", {"snr": 10.0}),
    "human 30 frames 1.0 s": ("human", {"n_frames": 30, "cycle_length": 1.0}),
    "human SA stripes": ("human", {"sa_tags": "stripe"}),
    "human 2 LA": ("human", {"la_angles_deg": (0.0, 90.0)}),
    "human infarct": ("human", {"infarct": True, "infarct_severity": 0.6}),
    "human 6 mm slices": ("human", {"sa_spacing": 6.0, "sa_thickness": 6.0, "n_sa": 13}),
}


def main() -> None:
    bp.VARIANTS.update(EXTRA)
    names = sys.argv[1].split("|") if len(sys.argv) > 1 else list(EXTRA)
    out = sys.argv[2] if len(sys.argv) > 2 else "generality.json"
    rows = []
    for name in names:
        t0 = time.perf_counter()
        row = bp.run_variant(name, 0)
        rows.append(row)
        for method, r in row["methods"].items():
            ell = r["peak_Ell_error"]
            print(f"{name:28s} {bp.LABELS[method]:9s} ES {r['es_error_pct']:5.1f} % "
                  f"Ecc {r['peak_Ecc_error']:+.3f} Ell {'-' if ell is None else f'{ell:+.3f}'} "
                  f"Err {r['peak_Err_error']:+.3f} {r['verdict']} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
            if method == "l1l2":
                for reason in r["reasons"]:
                    print("     ", reason, flush=True)
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
