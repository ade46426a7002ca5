"""Tag geometry end to end: phantom variants with other tag layouts, automatic detection.

Each variant is the default mouse phantom with another tag layout (``--set
tag_model=spamm`` for magnitude 1-1 SPAMM tags, ``--set tag_fading=1.5`` for the
myocardial T1 of a mouse at 7 T); it is analyzed by
:func:`sdm_logic.pipeline.compare_methods` with automatic tag detection (no tag
option given) and scored against the phantom's analytic motion:

- ``es_median_error_mm``: median model-point position error at end-systole;
- ``peak_{Ecc,Ell,Err}_error``: mid-ventricular global peak strain minus the truth;
- ``mean_error_mm``: mean position error over all frames after ED.

Run: ``python benchmarks/bench_tag_geometry.py [--variants NAME ...] [--json OUT]``;
prints a markdown table (variant x measure, LDM and SDM-L1+L2) and the tags
detected per plane.
"""

from __future__ import annotations

import argparse
import json
import time

from phantom_args import parse_sets

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.pipeline import compare_methods

VARIANTS = {
    "LA grid 0/90 (SA +-45)": {"sa_tag_angle_deg": 45.0, "la_tag_angle_deg": 0.0},
    "SA grid 20/110, LA rotated 30": {
        "sa_tag_angle_deg": 20.0, "la_tag_angle_deg": 45.0, "la_angles_deg": (30.0, 105.0),
    },
    "LA stripes (SA +-45)": {"sa_tag_angle_deg": 45.0, "la_tags": "stripe"},
}
LIMITS = {"es_median_error_mm": 0.06, "peak_Ecc_error": 0.02, "peak_Ell_error": 0.03,
          "peak_Err_error": 0.06}
MEASURES = ("es_median_error_mm", "peak_Ecc_error", "peak_Ell_error", "peak_Err_error",
            "mean_error_mm")


def run_variant(name: str, changes: dict, seed: int) -> dict:
    """Analyze one variant with LDM and SDM-L1+L2; scores, tags found and timing."""
    phantom = simulate(PhantomParameters(**changes), seed=seed)
    t0 = time.perf_counter()
    results = compare_methods(phantom.study, methods=("ldm", "l1l2"))
    seconds = time.perf_counter() - t0
    truth = truth_curves(phantom, results["l1l2"])
    scores = {m: score(phantom, r, truth) for m, r in results.items()}
    return {"variant": name, "changes": {k: list(v) if isinstance(v, tuple) else v
                                          for k, v in changes.items()},
            "scores": scores, "tags": results["l1l2"].tag_geometry, "seconds": seconds}


def table(rows: list[dict]) -> str:
    """Markdown table: one row per variant and method, limits checked."""
    head = "| variant | method | ES median (mm) | Ecc err | Ell err | Err err | mean (mm) |"
    lines = [head, "|" + "---|" * 7]
    for row in rows:
        for method in ("ldm", "l1l2"):
            s = row["scores"][method]
            cells = []
            for m in MEASURES:
                ok = m not in LIMITS or abs(s[m]) < LIMITS[m]
                cells.append(f"{s[m]:+.4f}" if m.startswith("peak") else f"{s[m]:.4f}")
                if method == "l1l2" and not ok:
                    cells[-1] += " (!)"
            label = {"ldm": "LDM", "l1l2": "SDM-L1+L2"}[method]
            lines.append(f"| {row['variant']} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help="phantom parameters changed in every variant (e.g. tag_fading=1.5)")
    args = ap.parse_args()
    extra = parse_sets(args.set)
    rows = []
    for name in args.variants:
        row = run_variant(name, VARIANTS[name] | extra, args.seed)
        rows.append(row)
        tags = ", ".join(
            f"{p} {g['pattern']} " + "/".join(f"{a:.1f}" for a in g["angle_deg"]) + " deg "
            + "/".join(f"{s:.3f}" for s in g["spacing_mm"]) + " mm"
            for p, g in row["tags"].items()
        )
        better = row["scores"]["l1l2"]["mean_error_mm"] < row["scores"]["ldm"]["mean_error_mm"]
        print(f"{name}: {row['seconds']:.1f} s; SDM-L1+L2 mean below LDM: {better}; {tags}",
              flush=True)
    print(table(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
