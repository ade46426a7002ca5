"""Protocol matrix: mouse and human phantoms of many protocols, automatic settings, vs truth.

Each variant is a phantom preset (:meth:`sdm_logic.phantom.PhantomParameters.preset`)
with a few parameters changed (tag layout, LA planes or none, SA coverage,
SNR, an infarct).  It is simulated with a fixed seed and analyzed by
:func:`sdm_logic.pipeline.compare_methods` (the entry of ``sdm run``:
``analyze`` is its one-method case) with default :class:`SDMParameters`
(tags detected per plane, every default derived from the data), LDM and
SDM-L1+L2 sharing tracks, model and factorization.  Measures, per method:

- ``es_error_pct``: median model-point position error at end-systole over the
  median true ES displacement, %; without LA planes both are taken in the SA
  plane (the through-plane motion is not observed there);
- ``peak_{Ecc,Ell,Err}_error``: mid-ventricular peak strain minus the truth
  (``sdm_logic.demo.score``; Ell only where LA planes exist);
- ``verdict``: the quality verdict (``sdm_logic.quality``);
- infarct variants: per AHA segment, the peak Ecc minus the true one;

and per variant the wall time of the analysis (tracking to strain, both
methods) and the peak resident memory of the process that simulated and
analyzed it (every variant runs in a fresh process, one after the other).

Limits (issue 14, item 5): ES error < 8 %, |Ecc| < 0.02, |Ell| < 0.03,
|Err| < 0.06, verdict good, infarct segments within 0.03.

Run: ``python benchmarks/bench_protocols.py [--variants NAME ...] [--quick]
[--json OUT] [--markdown OUT] [--seed 0] [--tables-from JSON]``; prints one line per variant as it
finishes, then the markdown table (variant x measure, FAIL marks a missed limit).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import Phantom, PhantomParameters, simulate
from sdm_logic.pipeline import AnalysisResult, compare_methods

METHODS = ("ldm", "l1l2")
LABELS = {"ldm": "LDM", "l1l2": "SDM-L1+L2"}
LIMITS = {"es_error_pct": 8.0, "peak_Ecc_error": 0.02, "peak_Ell_error": 0.03,
          "peak_Err_error": 0.06, "segment_Ecc_error": 0.03}

VARIANTS: dict[str, tuple[str, dict]] = {
    "mouse": ("mouse", {}),
    "mouse LA stripes": ("mouse", {"la_tags": "stripe"}),
    "mouse SA-only": ("mouse", {"la_angles_deg": ()}),
    "mouse SNR 8": ("mouse", {"snr": 8.0}),
    "mouse SNR 14": ("mouse", {"snr": 14.0}),
    "mouse SNR 20": ("mouse", {"snr": 20.0}),
    "mouse infarct": ("mouse", {"infarct": True, "infarct_severity": 0.6}),
    # 5 slices 0.8 mm apart, 0.8 mm below the base to 1.4 mm above the endocardial apex
    "mouse 5 SA base-0.8..apex+1.4": ("mouse", {"n_sa": 5, "sa_base_offset": 0.8}),
    # 3 slices 3.3 mm apart, 0.4 mm above the base to 0.2 mm below the epicardial apex
    "mouse 3 SA base+0.4..apex-0.2": ("mouse", {"n_sa": 3, "sa_spacing": 3.3,
                                                "sa_base_offset": -0.4}),
    # the clinical 3-slice protocol: basal, mid and apical slices at 1/5, 1/2 and 4/5 of the
    # base-to-epicardial-apex length (6 mm)
    "mouse 3 SA basal/mid/apical": ("mouse", {"n_sa": 3, "sa_spacing": 1.8,
                                              "sa_base_offset": 1.2}),
    "human": ("human", {}),
    "human LA stripes": ("human", {"la_tags": "stripe"}),
    "human SA-only": ("human", {"la_angles_deg": ()}),
    # the grid at +-45 degrees to the image axes in every plane (the signed SPAMM family then
    # runs along them), as many clinical protocols lay it
    "human tags 45deg": ("human", {"tag_angle_deg": 45.0}),
    # 14 slices 8 mm apart, 8 mm above the base to 6 mm below the epicardial apex
    "human 14 SA base+8..apex-6": ("human", {"n_sa": 14, "sa_base_offset": -8.0}),
    # diagnostic, not in the default matrix: the human study with saturation tags (no
    # magnitude SPAMM offset) isolates the tracking loss of the fading SPAMM frames
    "human raised-cosine tags": ("human", {"tag_model": "raised_cosine"}),
}
DIAGNOSTIC = ("human raised-cosine tags",)
QUICK = ("mouse", "mouse SA-only", "human")


def _displacement_errors(phantom: Phantom, result: AnalysisResult) -> tuple[float, float]:
    """Median ES position error and median true ES displacement, mm (in-plane without LA)."""
    pts = result.model.points
    es = phantom.es_frame
    true = phantom.motion.forward(pts, es)
    err, disp = result.positions[es] - true, true - pts
    if not result.study.la_planes:
        n = result.study.sa_planes[0].geometry.normal
        err, disp = err - np.outer(err @ n, n), disp - np.outer(disp @ n, n)
    ok = np.isfinite(true).all(axis=1)  # the analytic map is undefined off the LV
    return (float(np.median(np.linalg.norm(err[ok], axis=1))),
            float(np.median(np.linalg.norm(disp[ok], axis=1))))


def _segment_ecc(result: AnalysisResult, truth) -> dict[str, list[float]]:
    """Per AHA segment 1..17 the measured and true peak Ecc (NaN for an empty segment)."""
    rows = [result.curves.labels.index(str(k)) for k in range(1, 18)]
    ecc = 1  # COMPONENTS = Err, Ecc, Ell, ...
    return {"measured": [float(result.curves.peak[r, ecc]) for r in rows],
            "truth": [float(truth.peak[r, ecc]) for r in rows]}


def _measure(phantom: Phantom, result: AnalysisResult, truth, infarct: bool) -> dict:
    es_err, es_disp = _displacement_errors(phantom, result)
    s = score(phantom, result, truth)
    out = {"es_error_mm": es_err, "es_true_displacement_mm": es_disp,
           "es_error_pct": 100.0 * es_err / es_disp, "mean_error_mm": s["mean_error_mm"],
           **{k: s[k] for k in ("peak_Ecc_error", "peak_Ell_error", "peak_Err_error")},
           "verdict": result.quality.verdict, "reasons": list(result.quality.reasons),
           "converged": bool(result.fit.converged), "iterations": int(result.fit.n_iter)}
    if not result.study.la_planes:
        out["peak_Ell_error"] = None  # not measured without LA planes
    if infarct:
        out["segments_Ecc"] = _segment_ecc(result, truth)
    return out


def run_variant(name: str, seed: int) -> dict:
    """Simulate and analyze one variant; its measures per method, timing and peak memory."""
    preset, changes = VARIANTS[name]
    params = PhantomParameters.preset(preset, **changes)
    phantom = simulate(params, seed=seed)
    t0 = time.perf_counter()
    results = compare_methods(phantom.study, methods=METHODS)
    seconds = time.perf_counter() - t0
    truth = truth_curves(phantom, results["l1l2"])
    return {
        "variant": name, "preset": preset, "seed": seed,
        "changes": {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()},
        "planes": f"{len(phantom.study.sa_planes)} SA + {len(phantom.study.la_planes)} LA",
        "seconds": seconds, "timings": results["l1l2"].timings,
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "control_points": int(results["l1l2"].used.sum()),
        "model_points": len(results["l1l2"].model.points),
        "sa_extrapolated_fraction": results["l1l2"].quality.coverage.extrapolated_fraction,
        "methods": {m: _measure(phantom, r, truth, params.infarct) for m, r in results.items()},
    }


def _cell(value: float | None, limit: float | None, fmt: str) -> str:
    if value is None:
        return "-"
    text = format(value, fmt)
    return text if limit is None or abs(value) < limit else f"{text} FAIL"


def _segment_cell(m: dict) -> str:
    seg = m.get("segments_Ecc")
    if seg is None:
        return "-"
    d = np.array(seg["measured"]) - np.array(seg["truth"])
    d = d[np.isfinite(d)]
    worst = float(np.max(np.abs(d)))
    ok = int((np.abs(d) < LIMITS["segment_Ecc_error"]).sum())
    return f"{ok}/{len(d)} within, worst {worst:.3f}" + ("" if ok == len(d) else " FAIL")


def table(rows: list[dict]) -> str:
    """Markdown table: one row per variant and method, limits marked FAIL."""
    head = ("| variant | planes | method | ES error % (mm of mm) | Ecc err | Ell err | Err err "
            "| verdict | infarct segments Ecc | time (s) | peak memory (GB) |")
    lines = [head, "|" + "---|" * 11]
    for row in rows:
        for method, m in row["methods"].items():
            es = (_cell(m["es_error_pct"], LIMITS["es_error_pct"], ".1f")
                  + f" ({m['es_error_mm']:.3g} of {m['es_true_displacement_mm']:.3g})")
            cells = [
                row["variant"], row["planes"], LABELS[method], es,
                _cell(m["peak_Ecc_error"], LIMITS["peak_Ecc_error"], "+.3f"),
                _cell(m["peak_Ell_error"], LIMITS["peak_Ell_error"], "+.3f"),
                _cell(m["peak_Err_error"], LIMITS["peak_Err_error"], "+.3f"),
                m["verdict"] if m["verdict"] == "good" else f"{m['verdict']} FAIL",
                _segment_cell(m), f"{row['seconds']:.0f}", f"{row['peak_memory_mb'] / 1024:.2f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def segment_table(rows: list[dict]) -> str:
    """Markdown table of the infarct variants: peak Ecc per AHA segment, truth and each method."""
    lines = []
    for row in rows:
        seg = {m: v["segments_Ecc"] for m, v in row["methods"].items() if "segments_Ecc" in v}
        if not seg:
            continue
        if not lines:
            lines = ["| variant | peak Ecc of | " + " | ".join(str(k) for k in range(1, 18)) + " |",
                     "|" + "---|" * 19]
        series = [("truth", next(iter(seg.values()))["truth"])]
        series += [(LABELS[m], v["measured"]) for m, v in seg.items()]
        for label, values in series:
            cells = ["-" if not np.isfinite(v) else f"{v:+.3f}" for v in values]
            lines.append(f"| {row['variant']} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), metavar="NAME",
                    help=f"variants to run (default all but {list(DIAGNOSTIC)}): {list(VARIANTS)}")
    ap.add_argument("--quick", action="store_true", help=f"only {list(QUICK)}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--markdown", help="also write the tables here")
    ap.add_argument("--tables-from", metavar="JSON", help="only print the tables of a --json file")
    args = ap.parse_args()
    if args.tables_from:
        with open(args.tables_from) as f:
            rows = json.load(f)
        print(table(rows) + "\n\n" + segment_table(rows))
        return
    names = args.variants or (list(QUICK) if args.quick
                              else [v for v in VARIANTS if v not in DIAGNOSTIC])
    rows = []
    for name in names:  # sequentially, each in a fresh process (its own peak memory)
        with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
            row = pool.submit(run_variant, name, args.seed).result()
        rows.append(row)
        m = row["methods"]["l1l2"]
        print(f"{name}: {row['seconds']:.0f} s, {row['peak_memory_mb']:.0f} MB; SDM-L1+L2 ES "
              f"{m['es_error_pct']:.1f} %, Ecc {m['peak_Ecc_error']:+.3f}, Err "
              f"{m['peak_Err_error']:+.3f}, {m['verdict']}; "
              f"{100 * row['sa_extrapolated_fraction']:.0f} % of the model beyond the tracked SA "
              "slices", flush=True)
        if args.json:  # after every variant: a long run keeps what it measured
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=1)
    text = table(rows) + "\n\n" + segment_table(rows)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text.rstrip() + "\n")


if __name__ == "__main__":
    main()
