"""Where the human SPAMM tracks lose the wall thickening once the wave vectors are right.

    python benchmarks/bench_spamm_phase_bias.py [--plane SA4] [--frame ES] [--no-rows]

The dense refiner (:class:`~sdm_logic.tagging.refine.DenseRefiner`) given the
phantom's true wave vectors still under-reports the radial stretch after the
hand-off to the signed SPAMM family (``bench_spamm_fading.py``, oracle rows).  Here
its local phase fit (:class:`~sdm_logic.tagging.refine.LocalTagFit`) is run at the
TRUE positions of every ED myocardial pixel of one plane and frame (where the
phantom shows them, ``Phantom.apparent_inplane``), with the true signed-family wave
vectors and their true derivatives, and the position error of one Newton step from
there, ``K^-1 wrap(target - phase)`` (the fixed point's offset to first order), is
reported: its slope against the ED radius (the thickening bias; the truth's slope
beside it) and its median radial component per quarter of the wall (endo to epi),
pixels.  The rows switch on one real-world ingredient at a time:

- image: ``signed`` = the exact noise-free pattern ``f g(X(x)) + 1 - f`` of the
  phantom's own material map at the pixel centers (no PSF, slice profile, noise,
  blood), ``folded`` = its magnitude (magnitude SPAMM), ``phantom`` = the study's image;
- certainty: ``truth`` = the pixels whose center is myocardium, ``tracker`` = what the
  tracker gives the fits (``_certainty`` of the truly moved ED pixels, completed to the
  cavity, :func:`~sdm_logic.tagging.cavity.complete_to_cavity`);
- targets: ``exact`` = the ED material phases, ``ED fit`` = the refiner's (its fit of
  the ED image at the ED pixels), both carried to the signed family by
  :func:`~sdm_logic.tagging.lattice.signed_targets`;
- the window (x the tracker's ``dense_sigma`` x tag spacing), the phase curvature
  ``dk`` (true or none) and the Newton steps (1 = the linearization, 4 = converged).

Then (:func:`tracking_split`) the refiner's first fit in that frame of a tracking run,
with the true wave vectors (``oracle_wavevectors`` of ``bench_spamm_fading.py``) and with
its own, is repeated with one input at a time set to the truth (certainty, start, wave
vectors, Newton steps), and with a second fit under the tracked pixels moved by the first
fit's corrections (tried, not kept).

An experiment on private hooks, not an API.
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np
from bench_spamm_fading import oracle_wavevectors, radial_slope, true_wavevectors
from scipy.spatial import cKDTree

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import TagOptions, TrackingOptions, refine, tracking
from sdm_logic.tagging.cavity import complete_to_cavity
from sdm_logic.tagging.geometry import plane_lattice
from sdm_logic.tagging.lattice import mean_spacing, noise_sigma, signed_family, signed_targets, wrap


def synthetic(ph, n: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """The exact signed pattern (rows, cols) of plane ``n`` at ``frame`` and its myocardium."""
    plane, p = ph.study.planes[n], ph.params
    geo, tag = ph._plane(n, grid=True)
    rows, cols = plane.labels.shape
    jj, ii = np.mgrid[:rows, :cols]
    ij = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)
    X = ph.motion.inverse(geo.index_to_physical(ij), frame)
    inside = np.all(np.isfinite(X), axis=1)
    inside[inside] = ph.motion.inside_myocardium(X[inside])
    f = np.exp(-(ph.motion.frame_times[frame] + p.tag_delay) / p.tag_fading)
    m = np.zeros(len(ij))
    m[inside] = f * tag.magnetisation(X[inside]) + 1 - f
    return m.reshape(rows, cols), inside.reshape(rows, cols).astype(float)


def ed_phases(ph, n: int, ed: np.ndarray, k_tag: np.ndarray) -> np.ndarray:
    """Material tag phases (N, 2) of ED pixels ``ed`` in the tracker's rows and signs ``k_tag``."""
    geo, tag = ph._plane(n, grid=True)
    phi = tag.phase(geo.index_to_physical(ed))
    grad = (2 * np.pi / tag.spacings)[:, None] * (tag.directions @ (geo.basis * geo.spacing))
    dots = k_tag @ grad.T  # [tracker row, tag set]
    best = np.argmax(np.abs(dots), axis=1)
    return phi[:, best] * np.sign(dots[[0, 1], best])


def true_curvature(ph, n: int, x: np.ndarray, frame: int, k: np.ndarray, h: float = 0.5):
    """Central differences ``d k[n, a] / d x_b`` (N, 2, 2, 2) of the true wave vectors."""
    dk = np.empty(k.shape + (2,))
    for b in range(2):
        e = np.zeros(2)
        e[b] = h
        dk[..., b] = (true_wavevectors(ph, n, x + e, frame, k.copy())
                      - true_wavevectors(ph, n, x - e, frame, k.copy())) / (2 * h)
    return dk


def wall_quarter(ed: np.ndarray, sectors: int = 24) -> np.ndarray:
    """Quarter of the wall (0 endo .. 3 epi) of every ED point (N, 2), by angular sector."""
    r = ed - ed.mean(axis=0)
    radius, angle = np.hypot(*r.T), np.arctan2(r[:, 1], r[:, 0])
    sector = ((angle + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors
    depth = np.zeros(len(ed))
    for s in range(sectors):
        sel = sector == s
        if sel.sum() > 1:
            lo, hi = radius[sel].min(), radius[sel].max()
            depth[sel] = (radius[sel] - lo) / max(hi - lo, 1e-9)
    return np.minimum((4 * depth).astype(int), 3)


class Setup:
    """The plane's truth at ``frame``: points, wave vectors, images, certainties, targets."""

    def __init__(self, ph, n: int, frame: int) -> None:
        plane = ph.study.planes[n]
        self.ph, self.n, self.frame = ph, n, frame
        mask = plane.labels == ph.study.myocardium_label
        self.k_tag = plane_lattice(plane.images[0], mask, plane.geometry, TagOptions()).wavevectors
        self.k_s, self.a = signed_family(self.k_tag)
        ed = np.argwhere(mask)[:, ::-1].astype(float)
        moved = ph.apparent_inplane(n, ed, frame)
        ok = np.all(np.isfinite(moved), axis=1)
        self.ed, self.x = ed[ok], moved[ok]
        like = np.broadcast_to(self.k_s, (len(self.x), 2, 2)).copy()
        self.k = true_wavevectors(ph, n, self.x, frame, like)
        self.dk = true_curvature(ph, n, self.x, frame, self.k)
        signed, inside = synthetic(ph, n, frame)
        image = plane.images[frame].astype(float)
        self.images = {"signed": signed, "folded": np.abs(signed), "phantom": image}
        spacing = mean_spacing(self.k_s)  # the tracker's spacing after the hand-off
        tracked = tracking._certainty(moved[ok], mask.shape, tracking._REACH)
        self.certainties = {
            "truth": inside,
            "tracker": complete_to_cavity(image, tracked, spacing, noise_sigma(image)),
        }
        self.quarter = wall_quarter(self.ed)
        self.tag_sigma = TrackingOptions().dense_sigma * mean_spacing(self.k_tag)
        ed_fit = refine.LocalTagFit(self.tag_sigma)
        k_ed = np.broadcast_to(self.k_tag, (len(self.ed), 2, 2))
        self.ed_targets = {
            "exact": ed_phases(ph, n, self.ed, self.k_tag),
            "ED fit": ed_fit(plane.images[0].astype(float), mask.astype(float), self.ed, k_ed)[0],
        }

    def row(self, image="folded", certainty="truth", targets="exact", window=1.0,
            curvature=True, steps=1, start=0.0) -> str:
        """One line: the fit's slope bias (and the truth's slope), radial error per quarter.

        ``start``: the Newton steps start off the truth by this radial-displacement slope
        (a start that under-reports the thickening by ``-start``).
        """
        fit = refine.LocalTagFit(window * self.tag_sigma)
        img, cert = self.images[image], self.certainties[certainty]
        dk = self.dk if curvature else None
        phase = fit(img, cert, self.x, self.k, dk)[0]
        target = signed_targets(self.ed_targets[targets], self.a, phase, self.ed, self.k_tag)[0]
        r = self.ed - self.ed.mean(axis=0)
        radius = np.hypot(*r.T)
        seed = self.x + start * ((radius - radius.mean()) / radius)[:, None] * r
        if steps == 1 and start == 0:
            found = self.x + np.linalg.solve(self.k, wrap(target - phase)[..., None])[..., 0]
        else:
            found = refine.refine_points(fit, img, cert, seed, self.k, target, self.k_s,
                                         dk=dk, n_iter=steps)[0]
        radial = np.sum((found - self.x) * r, axis=1) / radius
        truth = radial_slope(self.ed, self.x)
        bias = radial_slope(self.ed, found) - truth
        quarters = " ".join(f"{np.median(radial[self.quarter == q]):+.3f}" for q in range(4))
        label = (f"{image:7s} {certainty:7s} {targets:6s} x{window:<4.2f} "
                 f"{'dk' if curvature else '--'} {steps} {start:+.2f}")
        return f"{label} | {bias:+.3f} (truth {truth:+.3f}) | {quarters}"


ROWS = [
    {"image": "signed"},
    {"image": "folded"},
    {"image": "folded", "curvature": False},
    {"image": "folded", "steps": 4},
    {"image": "phantom"},
    {"image": "phantom", "certainty": "tracker"},
    {"image": "phantom", "certainty": "tracker", "targets": "ED fit"},
    {"image": "phantom", "certainty": "tracker", "targets": "ED fit", "steps": 4},
] + [
    {"image": "phantom", "certainty": "tracker", "targets": "ED fit", "steps": s, "start": -0.1}
    for s in (1, 2, 4)
] + [{"image": "folded", "steps": s, "start": -0.1} for s in (1, 2)
     ] + [{"image": im, "window": w} for im in ("signed", "folded") for w in (0.5, 0.75, 1.5)] + [
    {"image": "phantom", "certainty": "tracker", "window": w} for w in (0.75, 1.5)
]


def tracking_split(ph, n: int, frame: int, oracle: bool) -> None:
    """Print the refiner's first call in ``frame`` of a tracking run (``oracle``: with the true
    wave vectors), one input at a time set to the truth: slope of its dense points' results
    (valid ones; all) against the truth's."""
    plane = ph.study.planes[n]
    inside = synthetic(ph, n, frame)[1]
    state, tracker_step, refiner_step = {}, tracking._PlaneTracker.step, refine.DenseRefiner.step

    def capture(self, t):
        state.update(tracker=self, t=t)
        tracker_step(self, t)

    def split(self, image, certainty, robust):
        if state["t"] == frame:
            print(f"{'true' if oracle else 'own'} wave vectors:", end=" ")
            _print_split(ph, n, frame, state["tracker"], self, image, certainty, robust, inside)
        return refiner_step(self, image, certainty, robust)

    tracking._PlaneTracker.step, refine.DenseRefiner.step = capture, split
    try:
        with oracle_wavevectors(ph, n) if oracle else contextlib.nullcontext():
            tracking.track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                                 plane.geometry, dense_spacing="auto", name=plane.name)
    finally:
        tracking._PlaneTracker.step, refine.DenseRefiner.step = tracker_step, refiner_step


def _print_split(ph, n, frame, tracker, refiner, image, certainty, robust, inside) -> None:
    """The body of :func:`tracking_split` at its frame (within the run)."""
    lo, crop = tracker.lo, tracker.crop
    truth = ph.apparent_inplane(n, refiner.points + lo, frame) - lo
    dense = (np.arange(len(truth)) >= tracker.n_tag) & np.all(np.isfinite(truth), axis=1)
    start = robust + refiner.offset

    def inputs(x):
        sane, inv = refiner._inverse_gradients(x)
        k = np.where(sane[:, None, None], refiner.k0 @ inv, refiner.k)
        if refiner.wave_fit is not None:  # the oracle returns k
            k = refiner._image_wavevectors(image, certainty, x, k)
        grad = refine.local_gradients(refiner.points, k, refiner.nbr, refiner.use)
        return k, np.where(sane[:, None, None, None], np.einsum("nabc,ncd->nabd", grad, inv), 0)

    moved = ph.apparent_inplane(n, tracker.dense + lo, frame) - lo
    moved = moved[np.all(np.isfinite(moved), axis=1)]
    certainties = {
        "tracker": certainty,
        "truth": inside[crop],
        "tracker from true positions": complete_to_cavity(
            image, tracking._certainty(moved, certainty.shape, tracking._REACH),
            tracker.spacing, tracker.sigma[frame]),
        "from true positions, not completed": tracking._certainty(
            moved, certainty.shape, tracking._REACH),
        "from true positions, reach 0.5 px": complete_to_cavity(
            image, tracking._certainty(moved, certainty.shape, 0.5),
            tracker.spacing, tracker.sigma[frame]),
    }
    k, dk = inputs(start)
    k_true, dk_true = inputs(np.where(np.isfinite(truth), truth, start))
    rows = {"as tracked": {}, "3 Newton steps": {"steps": 3},
            "start at the truth": {"seed": truth},
            "wave vectors at the truth": {"k": k_true, "dk": dk_true},
            "no dk": {"dk": None},
            "certainty: truth": {"cert": "truth"},
            "certainty: tracker's from true positions": {"cert": "tracker from true positions"},
            "start at the truth, 3 steps": {"seed": truth, "steps": 3}}
    rows.update({f"certainty: {c}": {"cert": c} for c in list(certainties)[3:]})
    print("  certainty sums:", {c: round(float(w.sum())) for c, w in certainties.items()})
    ed = refiner.points[dense]
    true_slope = radial_slope(ed, truth[dense])
    print(f"{ph.study.planes[n].name} frame {frame}, the refiner's first fit:"
          f" dense-point slope valid / all (truth {true_slope:+.3f})")
    for label, kw in rows.items():
        seed = np.where(np.isfinite(kw.get("seed", start)), kw.get("seed", start), start)
        x, res = refine.refine_points(refiner.fit, image, certainties[kw.get("cert", "tracker")],
                                      seed, kw.get("k", k), refiner.target, refiner.nominal,
                                      dk=kw.get("dk", dk), n_iter=kw.get("steps", 1))
        good = refiner.ok & (res < refiner.tol) & (np.hypot(*(x - robust).T) <= refiner.max_jump)
        v = dense & good
        print(f"  {label:42s} {radial_slope(refiner.points[v], x[v]):+.3f}"
              f" (truth {radial_slope(refiner.points[v], truth[v]):+.3f}) /"
              f" {radial_slope(ed, x[dense]):+.3f}, valid {v.sum() / dense.sum():.2f}")
    # tried, not kept: a second fit from the first fit's results, under the tracked pixels
    # moved by its corrections (the median over the 8 nearest refiner points accepted)
    x, res = refine.refine_points(refiner.fit, image, certainty, start, k, refiner.target,
                                  refiner.nominal, dk=dk)
    good = refiner.ok & (res < refiner.tol) & (np.hypot(*(x - robust).T) <= refiner.max_jump)
    idx = cKDTree(refiner.points).query(tracker.dense, k=8)[1]
    near = np.where(good[idx][..., None], (x - robust)[idx], np.nan)
    with np.errstate(invalid="ignore"):
        moved = tracker.xd[frame] + np.nan_to_num(np.nanmedian(near, axis=1))
    again = complete_to_cavity(image, tracking._certainty(moved, certainty.shape, tracking._REACH),
                               tracker.spacing, tracker.sigma[frame])
    for label, k2 in (("second fit, the first's wave vectors", k),
                      ("second fit, wave vectors fitted again", refiner._image_wavevectors(
                          image, again, x, k))):
        dk2 = refine.local_gradients(refiner.points, k2, refiner.nbr, refiner.use)
        sane, inv = refiner._inverse_gradients(start)
        dk2 = np.where(sane[:, None, None, None], np.einsum("nabc,ncd->nabd", dk2, inv), 0)
        x2, res2 = refine.refine_points(refiner.fit, image, again, x, k2, refiner.target,
                                        refiner.nominal, dk=dk2)
        v = dense & refiner.ok & (res2 < refiner.tol) \
            & (np.hypot(*(x2 - robust).T) <= refiner.max_jump)
        print(f"  {label:42s} {radial_slope(refiner.points[v], x2[v]):+.3f}"
              f" (truth {radial_slope(refiner.points[v], truth[v]):+.3f}) /"
              f" {radial_slope(ed, x2[dense]):+.3f}, valid {v.sum() / dense.sum():.2f}"
              f" (certainty sum {again.sum():.0f})")
    print(f"  {'start (robust + offset)':42s} {radial_slope(ed, start[dense]):+.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plane", default="SA4")
    ap.add_argument("--frame", type=int, default=None, help="frame (default: end-systole)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-rows", dest="rows", action="store_false")
    args = ap.parse_args()
    ph = simulate(PhantomParameters.preset("human"), seed=args.seed)
    n = [p.name for p in ph.study.planes].index(args.plane)
    frame = ph.es_frame if args.frame is None else args.frame
    setup = Setup(ph, n, frame)
    print(f"{args.plane} frame {frame}: {len(setup.x)} ED myocardial pixels at their true"
          " positions, true signed-family wave vectors")
    print("image   certain targets window dk steps start | slope bias (truth) |"
          " radial error by wall quarter endo..epi (px)")
    for kw in ROWS if args.rows else []:
        print(setup.row(**kw), flush=True)
    for oracle in (True, False):
        tracking_split(ph, n, frame, oracle)


if __name__ == "__main__":
    main()
