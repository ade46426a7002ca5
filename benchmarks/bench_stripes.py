"""Human long-axis stripe planes through the SPAMM hand-off: tracks per plane and frame vs truth.

    python benchmarks/bench_stripes.py [--preset human] [--planes LA1 LA2 LA3] [--seed 0]

Simulates the preset with stripe-tagged LA planes (``la_tags="stripe"``;
human: 1.3 mm pixels, 7 mm magnitude 1-1 SPAMM stripes, T1 1 s over 900 ms),
tracks each LA plane with ``track_plane(dense_spacing="auto")`` and prints, per
frame range (the tagged fraction ``f = exp(-t / T1)``: ``f > 0.8``, from there
to end-systole, after it), against the phantom's truth: the median distance
along the tag normal of all points / valid points from the material that
carries their ED tag phase (unwrapped, pixels: a slip of a tag period counts),
the fraction more than half a tag spacing off (gross), and the fraction
flagged invalid.  A stripe's single phase does not fix the position along the
stripe, so the error is the phase error of the material at the tracked
position over the tag frequency.

Each plane is tracked twice: as the tracker does it, and with the Gabor
certainty of the tracked pixels alone (``_spread_along`` replaced by the
identity: the certainty before 2026-12-18), an experiment on a private hook.
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import track_plane, tracking


@contextlib.contextmanager
def unspread():
    """Within: stripe planes' certainty from the tracked pixels alone (no spread)."""
    spread = tracking._spread_along
    tracking._spread_along = lambda points, moved, normal: points
    try:
        yield
    finally:
        tracking._spread_along = spread


def normal_errors(ph, n: int, tracks) -> np.ndarray:
    """Distances (F, N), pixels, along the tag normal from the material of the ED tag phase."""
    geo = ph.study.planes[n].geometry
    k_px = 2 * np.pi / ph.tags[n].spacings[0] * float(geo.spacing.min())  # rad/pixel
    phase_ed = ph.tag_phase(n, tracks.ed_positions)[:, 0]
    err = np.full(tracks.valid.shape, np.nan)
    for t in range(tracks.n_frames):
        X = ph.motion.inverse(tracks.positions[t], t)
        ok = np.all(np.isfinite(X), axis=1)
        err[t, ok] = np.abs(ph.tag_phase(n, X[ok])[:, 0] - phase_ed[ok]) / k_px
    return err


def measure(ph, n: int) -> str:
    """One line: error all / valid, gross and lost fractions per frame range."""
    plane, p = ph.study.planes[n], ph.params
    tracks = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                         plane.geometry, dense_spacing="auto", name=plane.name)
    err = normal_errors(ph, n, tracks)
    half = 0.5 * p.tag_spacing / p.pixel_spacing
    f = np.exp(-(ph.motion.frame_times + p.tag_delay) / p.tag_fading)
    frame = np.arange(len(f))
    cells = []
    for sel in ((f > 0.8) & (frame > 0), (f <= 0.8) & (frame <= ph.es_frame),
                frame > ph.es_frame):
        e_all, e_ok, gross, lost = [], [], [], []
        for t in np.flatnonzero(sel):
            seen = np.isfinite(err[t])
            ok = seen & tracks.valid[t]
            e_all.append(np.median(err[t, seen]))
            e_ok.append(np.median(err[t, ok]) if ok.any() else np.nan)
            gross.append(np.mean(err[t, seen] > half))
            lost.append(1 - tracks.valid[t, seen].mean())
        cells.append(f"{np.mean(e_all):5.2f} {np.nanmean(e_ok):5.2f} "
                     f"{np.mean(gross):4.2f} {np.mean(lost):4.2f}")
    return f"{plane.name:4s} | " + " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="human", choices=["human", "mouse"])
    ap.add_argument("--planes", nargs="*", default=None, help="LA planes (default all)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ph = simulate(PhantomParameters.preset(args.preset, la_tags="stripe"), seed=args.seed)
    names = [p.name for p in ph.study.planes]
    planes = args.planes or [p.name for p in ph.study.la_planes]
    p = ph.params
    f_es = np.exp(-(ph.motion.frame_times[ph.es_frame] + p.tag_delay) / p.tag_fading)
    print(f"{args.preset} LA stripes, seed {args.seed}; frame ranges f > 0.8 | 0.8 .. ES "
          f"(frame {ph.es_frame}, f {f_es:.2f}) | after ES; per range: median normal error of "
          "all / valid points (px), gross (> half a tag spacing) and lost fractions")
    for label, context in (("tracker", contextlib.nullcontext), ("no spread", unspread)):
        print(f"{label}:")
        with context():
            for name in planes:
                print(measure(ph, names.index(name)), flush=True)


if __name__ == "__main__":
    main()
