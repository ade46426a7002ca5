"""Apical human SPAMM slices: the Gabor filters' certainty against the truth, per plane.

    python benchmarks/bench_apex.py [--planes SA4 SA6 SA7 SA8] [--seed 0]

Simulates the human preset (magnitude 1-1 SPAMM, T1 1 s) and tracks the chosen
planes with ``track_plane(dense_spacing="auto")`` three ways: the tracker as it
is; with ``TrackingOptions(mask_erosion=0)`` (the moving certainty never
eroded); and with the phantom's true myocardium of every frame as the certainty
(the pixels within 0.8 px of where the phantom shows the ED myocardial pixels,
eroded as the tracker erodes its own: by ``mask_erosion`` until the hand-off, not
after it; an experiment on a private hook, not an API).  Per
plane and variant: the frame of the hand-off to the signed family, the fraction
of the tracked certainty the erosion removes at ED and at end-systole, and over
the frames after end-systole the median distance of all points from where the
phantom shows them (``Phantom.apparent_inplane``, pixels) and the fraction
flagged invalid.
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import TrackingOptions, track_plane, tracking


@contextlib.contextmanager
def observed(ph, n: int, log: dict, truth: bool):
    """Within: record the erosion's share per frame; with ``truth``, the true certainty."""
    step, moving = tracking._PlaneTracker.step, tracking._PlaneTracker._moving_certainty
    frame = [0]

    def tracker_step(self, t):
        frame[0] = t
        step(self, t)

    def certainty(self, points, erode=None):
        if truth and frame[0] > 0:
            true = ph.apparent_inplane(n, self.dense + self.lo, frame[0]) - self.lo
            points = true[np.all(np.isfinite(true), axis=1)]
        full = tracking._certainty(points, self.cm.shape, tracking._REACH)
        out = moving(self, points, erode)
        log.setdefault(frame[0], 1 - out.sum() / max(full.sum(), 1.0))
        return out

    tracking._PlaneTracker.step = tracker_step
    tracking._PlaneTracker._moving_certainty = certainty
    try:
        yield
    finally:
        tracking._PlaneTracker.step, tracking._PlaneTracker._moving_certainty = step, moving


def measure(ph, n: int, variant: str) -> str:
    """One line: hand-off frame, eroded share at ED / ES, after-ES median error and loss."""
    plane = ph.study.planes[n]
    options = TrackingOptions(mask_erosion=0.0) if variant == "no erosion" else None
    log: dict = {}
    handoff = []
    weigh = tracking._PlaneTracker._try_hand_off

    def try_hand_off(self, t):
        weigh(self, t)
        if self.handoff is not None and not handoff:
            handoff.append(self.handoff)

    tracking._PlaneTracker._try_hand_off = try_hand_off
    try:
        with observed(ph, n, log, truth=variant == "true certainty"):
            tr = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                             plane.geometry, dense_spacing="auto", options=options,
                             name=plane.name)
    finally:
        tracking._PlaneTracker._try_hand_off = weigh
    truth = np.stack([ph.apparent_inplane(n, tr.pixels[0], f) for f in range(tr.n_frames)])
    err = np.hypot(*(tr.pixels - truth).transpose(2, 0, 1))
    after = [t for t in range(ph.es_frame + 1, tr.n_frames) if np.isfinite(err[t]).any()]
    med = np.mean([np.median(err[t][np.isfinite(err[t])]) for t in after])
    lost = np.mean([1 - tr.valid[t][np.isfinite(err[t])].mean() for t in after])
    return (f"{plane.name:5s} {variant:15s} hand-off {handoff[0] if handoff else '-':>2}  eroded"
            f" {log[0]:.2f} / {log.get(ph.es_frame, np.nan):.2f}  | after ES {med:5.2f} px,"
            f" lost {lost:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planes", nargs="+", default=["SA4", "SA6", "SA7", "SA8"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ph = simulate(PhantomParameters.preset("human"), seed=args.seed)
    names = [p.name for p in ph.study.planes]
    print("plane variant         hand-off  eroded share ED / ES  | after ES: median error, lost")
    for name in args.planes:
        for variant in ("tracker", "no erosion", "true certainty"):
            print(measure(ph, names.index(name), variant), flush=True)


if __name__ == "__main__":
    main()
