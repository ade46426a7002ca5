"""The SPAMM hand-off per plane: when, how coherent, and the tracks against the truth after it.

    python benchmarks/bench_handoff.py [--preset mouse] [--seed 0] [--set snr=20] [--frames-of SA5]

Simulates the preset with the given parameters and tracks every plane with
``track_plane(dense_spacing="auto")``.  Per plane it prints the frame of the
hand-off to the signed family (``-`` none), the coherence of the signed
family's measured phases about the targets the ED lattice predicts
(:func:`sdm_logic.tagging.lattice.signed_targets`) at every frame the
tracker weighed a hand-off that passed the SNR rule, and, over the frames
after ES, the median distance of all points from where the phantom shows
them (``Phantom.apparent_inplane``, pixels) and the fraction flagged invalid.
``--frames-of`` prints one plane frame by frame.
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np
from phantom_args import parse_sets

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import track_plane, tracking


@contextlib.contextmanager
def recorded_coherence(log: list):
    """Append ``(frame, coherence)`` of every hand-off the SNR rule let through to ``log``."""
    original, weigh = tracking.signed_targets, tracking._PlaneTracker._try_hand_off
    frame = [None]

    def signed_targets(phi, a, measured, positions, k):
        targets, coherence = original(phi, a, measured, positions, k)
        if frame[0] is not None:
            log.append((frame[0], coherence))
            frame[0] = None  # the tag points' targets of the same hand-off follow
        return targets, coherence

    def try_hand_off(self, t):
        frame[0] = t
        weigh(self, t)
        frame[0] = None

    tracking.signed_targets, tracking._PlaneTracker._try_hand_off = signed_targets, try_hand_off
    try:
        yield
    finally:
        tracking.signed_targets, tracking._PlaneTracker._try_hand_off = original, weigh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="mouse", choices=("mouse", "human"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE")
    ap.add_argument("--frames-of", default="", help="plane printed frame by frame")
    args = ap.parse_args()
    ph = simulate(PhantomParameters.preset(args.preset, **parse_sets(args.set)), seed=args.seed)
    es = ph.es_frame
    print("plane  hand-off  coherence at the frames weighed  | after ES: median error (px) lost")
    for n, plane in enumerate(ph.study.planes):
        log: list = []
        with recorded_coherence(log):
            tr = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                             plane.geometry, dense_spacing="auto", name=plane.name)
        truth = np.stack([ph.apparent_inplane(n, tr.pixels[0], f) for f in range(tr.n_frames)])
        err = np.hypot(*(tr.pixels - truth).transpose(2, 0, 1))
        seen = np.isfinite(err)
        after = range(es + 1, tr.n_frames)
        handoff = [t for t, c in log if c.min() >= tracking._HANDOFF_COHERENCE]
        weighed = " ".join(f"{t}:{c.min():.2f}" for t, c in log) or "-"
        shown = [t for t in after if seen[t].any()]  # a basal plane's material may leave it
        tail = "  (its material left the slice)" if not shown else (
            f" {np.mean([np.median(err[t][seen[t]]) for t in shown]):5.2f}"
            f" {np.mean([1 - tr.valid[t][seen[t]].mean() for t in shown]):4.2f}")
        print(f"{plane.name:5s}  {handoff[0] if handoff else '-':>8}  {weighed:31s}  |{tail}",
              flush=True)
        if plane.name == args.frames_of:
            for t in range(1, tr.n_frames):
                print(f"    frame {t:2d}: median error {np.median(err[t][seen[t]]):.2f} px,"
                      f" lost {1 - tr.valid[t][seen[t]].mean():.2f}")


if __name__ == "__main__":
    main()
