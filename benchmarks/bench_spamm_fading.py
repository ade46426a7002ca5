"""Why fading magnitude SPAMM loses accuracy on the human study: per plane and frame vs truth.

    python benchmarks/bench_spamm_fading.py [--planes SA2 SA4 SA7 LA1] [--no-oracle]

Simulates the human preset (:meth:`PhantomParameters.preset`, magnitude 1-1
SPAMM, T1 1 s) and its twin with saturation tags (``tag_model="raised_cosine"``),
seed 0, tracks the chosen planes with ``track_plane(dense_spacing="auto")`` and
prints, per frame range (the tagged fraction ``f = exp(-t / T1)``: before the
transition ``f > 0.8``, the transition frames down to the end-systolic frame
and after), the median distance of all points / valid points from where the
phantom shows them (``Phantom.apparent_inplane``), the fraction of points
flagged invalid, and for SA planes the slope of the radial displacement of
the valid dense tracks against the ED radius at end-systole (wall thickening)
next to the truth's.

``--oracle`` (default on): the same SPAMM tracking with the local wave vectors
of the dense refiner (:class:`~sdm_logic.tagging.refine.DenseRefiner`, which
otherwise derives them from the deformation gradient of its start positions and,
after a hand-off to the signed family, fits them to the frame) taken from the
phantom's true deformation: what the refiner does once its
wave vectors are right.  An experiment on private hooks, not an API.
"""

from __future__ import annotations

import argparse
import contextlib

import numpy as np

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import DENSE, TagOptions, refine, track_plane, tracking
from sdm_logic.tagging.geometry import plane_lattice
from sdm_logic.tagging.lattice import mean_spacing, signed_family


def true_wavevectors(ph, n: int, ij: np.ndarray, frame: int, like: np.ndarray) -> np.ndarray:
    """Tag wave vectors (N, 2, 2), rad/pixel, of the material seen at pixels ``ij`` (N, 2).

    ``K = dphi/dX F^-1 dX/dij`` of the tag sets, or of the signed family
    ``(K_1 +- K_2) / 2`` after a hand-off: per row the one closest in direction
    to ``like`` (N, 2, 2) (the refiner's), with its sign; ``like`` where the pixel
    shows no material or its two rows match one set.
    """
    geo, tag = ph._plane(n, grid=True)
    X = ph.motion.inverse(geo.index_to_physical(ij), frame)
    bad = ~np.all(np.isfinite(X), axis=1)
    X[bad] = ph.motion.inverse(geo.index_to_physical(ij[~bad][:1]), frame)[0]
    dphi = (2 * np.pi / tag.spacings)[:, None] * tag.directions
    K = dphi @ np.linalg.inv(ph.motion.deformation_gradient(X, frame)) @ (geo.basis * geo.spacing)
    K = np.concatenate([K, (K[:, :1] + K[:, 1:]) / 2, (K[:, :1] - K[:, 1:]) / 2], axis=1)
    rows = np.arange(len(ij))
    out = np.empty_like(like)
    for d in range(2):
        dots = np.einsum("nc,nkc->nk", like[:, d], K)
        best = np.argmax(np.abs(dots) / np.linalg.norm(K, axis=2), axis=1)
        out[:, d] = K[rows, best] * np.sign(dots[rows, best])[:, None]
    bad |= np.abs(np.linalg.det(out)) < 0.1 * np.abs(np.linalg.det(like))  # one set matched twice
    out[bad] = like[bad]
    return out


@contextlib.contextmanager
def oracle_wavevectors(ph, n: int, until: int | None = None, k_errors: list | None = None):
    """Within: the dense refiner of plane ``n`` uses the phantom's true wave vectors.

    Up to frame ``until`` (None: every frame); ``k_errors`` collects, per frame,
    the median relative error of the refiner's wave vectors at its points.
    """
    frame = {}
    step, gradients = tracking._PlaneTracker.step, refine.DenseRefiner._inverse_gradients
    fitted = refine.DenseRefiner._image_wavevectors

    def active():
        return 0 < frame.get("t", 0) <= (until if until is not None else np.inf)

    def tracker_step(self, t):
        frame.update(t=t, lo=self.lo)
        step(self, t)
        if k_errors is not None and self.refiner is not None:
            r = self.refiner
            true = true_wavevectors(ph, n, self.xc[t] + self.lo, t, r.k)
            k_errors.append(float(np.median(np.linalg.norm(r.k - true, axis=2)
                                            / np.linalg.norm(true, axis=2))))

    def inverse_gradients(self, positions):
        sane, inv = gradients(self, positions)
        if active():
            k = true_wavevectors(ph, n, positions + frame["lo"], frame["t"], self.k0 @ inv)
            inv = np.linalg.solve(self.k0, k)  # k0 @ inv = k
        return sane, inv

    def image_wavevectors(self, image, certainty, x, k):
        return k if active() else fitted(self, image, certainty, x, k)

    tracking._PlaneTracker.step = tracker_step
    refine.DenseRefiner._inverse_gradients = inverse_gradients
    refine.DenseRefiner._image_wavevectors = image_wavevectors
    try:
        yield
    finally:
        tracking._PlaneTracker.step = step
        refine.DenseRefiner._inverse_gradients = gradients
        refine.DenseRefiner._image_wavevectors = fitted


def radial_slope(ed: np.ndarray, now: np.ndarray) -> float:
    """Slope of the radial displacement against the ED radius (from the points' centroid)."""
    r = ed - ed.mean(axis=0)
    radius = np.hypot(*r.T)
    return float(np.polyfit(radius, np.sum((now - ed) * r, axis=1) / radius, 1)[0])


def per_frame(ph, n: int, until: int | None) -> None:
    """Print per frame: ``f``, the refiner's wave-vector error, the ES-style thickening slope."""
    plane, p = ph.study.planes[n], ph.params
    k_errors = []
    with oracle_wavevectors(ph, n, until if until is not None else -1, k_errors):
        tracks = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                             plane.geometry, dense_spacing="auto", name=plane.name)
    f = np.exp(-(ph.motion.frame_times + p.tag_delay) / p.tag_fading)
    label = "own wave vectors" if until is None else f"true wave vectors up to frame {until}"
    print(f"{plane.name}, {label}: frame f k-error slope (vs truth) median-error lost")
    for t in range(1, min(tracks.n_frames, ph.es_frame + 4)):
        truth = ph.apparent_inplane(n, tracks.pixels[0], t)
        seen = np.all(np.isfinite(truth), axis=1)
        d = (tracks.kind == DENSE) & seen & tracks.valid[t]
        ed = tracks.pixels[0, d]
        err = np.hypot(*(tracks.pixels[t] - truth).T)[seen]
        ours, true = radial_slope(ed, tracks.pixels[t, d]), radial_slope(ed, truth[d])
        print(f"  {t:2d} {f[t]:.2f} {k_errors[t - 1]:.3f} {ours:+.3f} ({true:+.3f})"
              f" {np.median(err):.2f} {1 - tracks.valid[t][seen].mean():.2f}", flush=True)


def wave_fit_bias(ph, n: int, handed_off: bool) -> None:
    """Print the bias of the image-fitted wave vectors at end-systole, by window size.

    :meth:`LocalTagFit.wavevectors` started from the true wave vectors, at the true
    positions of every fourth ED myocardial pixel, myocardium weights from the truth:
    median radial and circumferential stretch (``F = (K_0^-1 K)^-1`` along the
    directions from the points' centroid) minus the truth's, median relative error; last
    the refiner's estimate (:class:`~sdm_logic.tagging.refine.WaveVectorFit`, no neighbor
    median).
    """
    plane, es = ph.study.planes[n], ph.es_frame
    mask = plane.labels == ph.study.myocardium_label
    k0 = plane_lattice(plane.images[0], mask, plane.geometry, TagOptions()).wavevectors
    k0 = signed_family(k0)[0] if handed_off else k0
    moved = ph.apparent_inplane(n, np.argwhere(mask)[:, ::-1].astype(float), es)
    moved = moved[np.all(np.isfinite(moved), axis=1)]
    cert = tracking._certainty(moved, mask.shape, tracking._REACH)
    pts = moved[::4]
    k0 = np.broadcast_to(k0, (len(pts), 2, 2))
    true = true_wavevectors(ph, n, pts, es, k0.copy())
    radial = (pts - pts.mean(axis=0)) / np.linalg.norm(pts - pts.mean(axis=0), axis=1)[:, None]
    circ = radial[:, ::-1] * [-1, 1]

    def stretch(k, u):
        return np.einsum("na,nab,nb->n", u, np.linalg.inv(np.linalg.solve(k0, k)), u)

    spacing = mean_spacing(k0[0])
    print(f"{plane.name} at ES, wave vectors fitted from the truth: window (spacings)"
          f" radial / circumferential stretch bias (truth {np.median(stretch(true, radial)):.2f}"
          f" / {np.median(stretch(true, circ)):.2f}), k-error")
    fits = {f"{w:.1f}": refine.LocalTagFit(w * spacing).wavevectors for w in (0.4, 0.6, 0.8, 1.2)}
    fits["/".join(f"{w:.1f}" for w in refine._WAVE_SIGMAS_TAGS) + " extrapolated"] = \
        refine.WaveVectorFit(spacing)
    for window, fit in fits.items():
        k = fit(plane.images[es], cert, pts, true)
        bias = [np.median(stretch(k, u) - stretch(true, u)) for u in (radial, circ)]
        err = np.median(np.linalg.norm(k - true, axis=2) / np.linalg.norm(true, axis=2))
        print(f"  {window} {bias[0]:+.3f} / {bias[1]:+.3f} {err:.3f}")


def measure(ph, n: int) -> str:
    """One line: error / valid error / lost per frame range, ES thickening slope vs truth."""
    plane, p = ph.study.planes[n], ph.params
    tracks = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                         plane.geometry, dense_spacing="auto", name=plane.name)
    truth = np.stack([ph.apparent_inplane(n, tracks.pixels[0], f) for f in range(tracks.n_frames)])
    err = np.hypot(*(tracks.pixels - truth).transpose(2, 0, 1))
    seen = np.isfinite(err)
    f = np.exp(-(ph.motion.frame_times + p.tag_delay) / p.tag_fading)
    es = ph.es_frame
    ranges = {"f > 0.8": (f > 0.8) & (np.arange(len(f)) > 0),
              f"0.8 .. ES (f {f[es]:.2f})": (f <= 0.8) & (np.arange(len(f)) <= es),
              "after ES": np.arange(len(f)) > es}
    cells = []
    for sel in ranges.values():
        frames = np.flatnonzero(sel)
        e_all = np.mean([np.median(err[t][seen[t]]) for t in frames])
        e_ok = np.mean([np.median(err[t][seen[t] & tracks.valid[t]]) for t in frames])
        lost = np.mean([1 - tracks.valid[t][seen[t]].mean() for t in frames])
        cells.append(f"{e_all:5.2f} {e_ok:5.2f} {lost:4.2f}")
    slope = "-"
    if plane.name.startswith("SA"):
        d = (tracks.kind == DENSE) & seen[es] & tracks.valid[es]
        ed = tracks.pixels[0, d]
        ours, true = radial_slope(ed, tracks.pixels[es, d]), radial_slope(ed, truth[es, d])
        slope = f"{ours:+.3f} vs {true:+.3f}"
    return f"{plane.name:4s} | " + " | ".join(cells) + f" | {slope}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planes", nargs="*", default=["SA2", "SA4", "SA7", "LA1"])
    ap.add_argument("--no-oracle", dest="oracle", action="store_false")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames-of", default="SA4", help="plane printed frame by frame ('' none)")
    ap.add_argument("--oracle-until", type=int, default=9,
                    help="frame-by-frame run with true wave vectors up to this frame")
    args = ap.parse_args()
    print("columns per frame range: median error all points, valid points (px), lost fraction;"
          " last: ES radial-displacement slope, tracks vs truth")
    for model in ("spamm", "raised_cosine"):
        ph = simulate(PhantomParameters.preset("human", tag_model=model), seed=args.seed)
        names = [p.name for p in ph.study.planes]
        print(f"\n{model}:")
        for name in args.planes:
            print(measure(ph, names.index(name)), flush=True)
        if model == "spamm" and args.oracle:
            print("spamm, refiner wave vectors from the true deformation:")
            for name in args.planes:
                with oracle_wavevectors(ph, names.index(name)):
                    print(measure(ph, names.index(name)), flush=True)
        if args.frames_of:
            for until in (None, args.oracle_until) if model == "spamm" else (None,):
                per_frame(ph, names.index(args.frames_of), until)
            wave_fit_bias(ph, names.index(args.frames_of), handed_off=model == "spamm")


if __name__ == "__main__":
    main()
