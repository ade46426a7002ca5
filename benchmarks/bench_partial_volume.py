"""A basal slab's partial-volume exit: which lost tracks the quality verdict explains, vs truth.

As the base descends in systole the myocardium leaves a basal SA slab, which
empties instead of being refilled; its column's tag amplitude falls with the
fraction of the column that still holds myocardium, and the tracker drops the
tracks at its contrast floor (``TrackingOptions.min_tag_snr``).  For one
variant of ``bench_protocols.py`` (default ``human``), simulated with seed 0 and
analyzed by ``compare_methods`` with default settings, this prints

- per frame of one plane (default ``SA0``, frames 1-7): the lost fraction, how
  many lost tracks failed the contrast floor and the phase-residual limit, and
  for the lost tracks the median true and fitted through-plane offset of their
  material (slice thicknesses), the true and the fitted fraction of their slab
  column holding myocardium (:func:`sdm_logic.quality.slab_myocardium`), their
  median tag SNR; and over all the plane's tracks, the median true column
  myocardium and the plane's median tag SNR over that of the next plane of the
  stack (a full slab in the same frame);
- for every method, the verdict and reasons without the base (``base=None``:
  the rule before the partial-volume case) and with it;
- every lost track the partial-volume case newly explains (plane, frame,
  count, the least true offset, the largest true column fraction, the median
  tag SNR and how many failed the residual limit), and the explanations that
  are wrong against the truth (material within half the slice thickness of
  its plane) before and after.

The tag SNR is read from the tracker (``_PlaneTracker.snr``, the quantity the
contrast floor tests); the truth from ``phantom.motion``.

Run: ``python benchmarks/bench_partial_volume.py [--variant human] [--plane SA0]
[--frames 1 2 3 4 5 6 7]`` (human: about 4 min).
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np
from bench_protocols import VARIANTS

from sdm_logic.phantom import Phantom, PhantomParameters, simulate
from sdm_logic.pipeline import AnalysisResult, compare_methods
from sdm_logic.quality import assess, explained_losses, gross_error_flags, slab_myocardium
from sdm_logic.tagging import TrackingOptions
from sdm_logic.tagging import tracking as _tracking

SAMPLES = 32  # points along a slab column for its true myocardium fraction
FLOOR = TrackingOptions().min_tag_snr
CONVERGED = 0.35  # rad, the tracker's phase-residual limit


@contextlib.contextmanager
def recorded_snr(store: dict[int, np.ndarray]):
    """Record every plane tracker's per-track tag SNR (F, n) by plane index."""
    original = _tracking._PlaneTracker.tracks

    def tracks(self, plane_index):
        store[plane_index] = self.snr.copy()
        return original(self, plane_index)

    _tracking._PlaneTracker.tracks = tracks
    try:
        yield store
    finally:
        _tracking._PlaneTracker.tracks = original


def true_column(phantom: Phantom, geometry, ed: np.ndarray, frame: int):
    """True myocardium fraction of each material point's slab column and its offset (mm)."""
    x = phantom.motion.forward(ed, frame)
    n = geometry.normal
    onto = x - np.outer((x - geometry.origin) @ n, n)
    s = ((np.arange(SAMPLES) + 0.5) / SAMPLES - 0.5) * geometry.thickness
    ref = phantom.motion.inverse((onto[:, None] + s[None, :, None] * n).reshape(-1, 3), frame)
    myo = np.isfinite(ref).all(axis=1)
    myo[myo] = phantom.motion.inside_myocardium(ref[myo])
    return myo.reshape(len(ed), SAMPLES).mean(axis=1), (x - geometry.origin) @ n


def quality(result: AnalysisResult, with_base: bool):
    """The verdict as ``AnalysisResult.quality`` builds it, with or without the base."""
    fit, tracks, used, ctrl = result.fit, result.tracks, result.used, result.model.control_idx
    gamma = fit.gamma if np.isfinite(fit.gamma) else 0.1 * result.model.graph.median_distance
    valid, plane = tracks.valid[:, used], tracks.plane[used]
    gross = gross_error_flags(fit.outliers, fit.residuals, fit.method, gamma)
    base = (result.model.base_center, result.model.long_axis) if with_base else None
    residual = tracks.residual[:, used]
    explained = explained_losses(result.model.points[ctrl], fit.positions[:, ctrl], valid, plane,
                                 gross, [p.geometry for p in result.study.planes], base=base,
                                 residual=residual)
    report = assess(valid, plane, gross, residual, converged=fit.converged,
                    iterations=fit.n_iter, plane_names=[p.name for p in result.study.planes],
                    explained=explained, coverage=result.quality.coverage)
    return report, explained


def _plane_table(phantom, result, snr, name, frames) -> None:
    study, used, ctrl = result.study, result.used, result.model.control_idx
    names = [p.name for p in study.planes]
    p = names.index(name)
    g, sel = study.planes[p].geometry, result.tracks.plane[used] == p
    nxt = result.tracks.plane[used] == p + 1
    ed, fitted = result.model.points[ctrl], result.fit.positions[:, ctrl]
    filled = slab_myocardium(ed, fitted, result.tracks.plane[used],
                             [q.geometry for q in study.planes],
                             (result.model.base_center, result.model.long_axis))
    valid, resid = result.tracks.valid[:, used], result.tracks.residual[:, used]
    print(f"{name} (thickness {g.thickness:g} mm, contrast floor {FLOOR:g}): frame | lost | "
          "contrast / residual | true, fitted |offset|/T | true, fitted column myocardium | "
          f"tag SNR | plane: true column myocardium, SNR / {names[p + 1]}'s")
    for f in frames:
        lost = ~valid[f] & sel
        whole = np.median(true_column(phantom, g, ed[sel], f)[0])
        ratio = np.median(snr[f, sel]) / np.median(snr[f, nxt])
        if not lost.any():
            print(f"  {f:2d} | 0.00 | no lost track | {whole:.2f}, {ratio:.2f}")
            continue
        frac, off = true_column(phantom, g, ed[lost], f)
        true_off = np.median(np.abs(off)) / g.thickness
        fit_off = np.median(np.abs(g.distance(fitted[f, lost]))) / g.thickness
        print(f"  {f:2d} | {lost.sum() / sel.sum():.2f} | {np.sum(snr[f, lost] < FLOOR)} / "
              f"{np.sum(~(resid[f, lost] < CONVERGED))} | {true_off:.2f}, {fit_off:.2f} | "
              f"{np.median(frac):.2f}, {np.median(filled[f, lost]):.2f} | "
              f"{np.median(snr[f, lost]):.2f} | {whole:.2f}, {ratio:.2f}")


def _wrong(phantom, result, explained) -> int:
    """Explained tracks whose true material lies within half the slice thickness of its plane."""
    study, used, ctrl = result.study, result.used, result.model.control_idx
    plane, ed, n = result.tracks.plane[used], result.model.points[ctrl], 0
    for f in range(1, explained.shape[0]):
        for p in np.unique(plane[explained[f]]):
            g, k = study.planes[p].geometry, explained[f] & (plane == p)
            n += int(np.sum(np.abs(g.distance(phantom.motion.forward(ed[k], f)))
                            <= g.thickness / 2))
    return n


def _newly_explained(phantom, result, snr, before, after) -> None:
    study, used, ctrl = result.study, result.used, result.model.control_idx
    plane, ed = result.tracks.plane[used], result.model.points[ctrl]
    resid = result.tracks.residual[:, used]
    new = after & ~before
    print(f"  explained: {before.sum()} -> {after.sum()} tracks; wrong against the truth: "
          f"{_wrong(phantom, result, before)} -> {_wrong(phantom, result, after)}")
    for f, p in sorted({(f, p) for f, m in zip(*np.nonzero(new), strict=True) for p in [plane[m]]}):
        g, k = study.planes[p].geometry, new[f] & (plane == p)
        frac, off = true_column(phantom, g, ed[k], f)
        print(f"  newly explained {study.planes[p].name} frame {f}: {k.sum()} tracks, true "
              f"|offset|/T >= {np.min(np.abs(off)) / g.thickness:.2f}, true column myocardium "
              f"<= {np.max(frac):.2f}, tag SNR {np.median(snr[f, k]):.2f}, "
              f"{np.sum(~(resid[f, k] < CONVERGED))} over the residual limit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="human", choices=list(VARIANTS))
    ap.add_argument("--plane", default="SA0")
    ap.add_argument("--frames", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7])
    args = ap.parse_args()
    preset, changes = VARIANTS[args.variant]
    phantom = simulate(PhantomParameters.preset(preset, **changes), seed=0)
    with recorded_snr({}) as store:
        results = compare_methods(phantom.study, methods=("ldm", "l1l2"))
    some = results["l1l2"]
    snr = np.zeros(some.tracks.valid.shape)
    for p, values in store.items():
        snr[:, some.tracks.plane == p] = values
    snr = snr[:, some.used]
    _plane_table(phantom, some, snr, args.plane, args.frames)
    for method, result in results.items():
        (q0, before), (q1, after) = quality(result, False), quality(result, True)
        print(f"{args.variant}, {method}: {q0.verdict} -> {q1.verdict}")
        for tag, q in (("before", q0), ("after", q1)):
            for reason in q.reasons:
                print(f"  {tag}: {reason}")
        _newly_explained(phantom, result, snr, before, after)


if __name__ == "__main__":
    main()
