"""Speed and accuracy of tag tracking (sdm_logic.tagging) on the project phantom.

    python benchmarks/bench_tagging.py [--runs 3] [--figure docs/images/tracks.png] [--dense 0.2]

Simulates the default mouse phantom with 5 SA + 2 LA planes (20 frames, 128^2,
0.1 mm pixels, 0.7 mm tags, SNR 15), then prints

* the median wall time of ``track_study`` (2 worker threads) over ``--runs`` runs;
* phase-map errors (mod 2 pi) inside the myocardium at ED and end-systole;
* tracking errors over all frames vs the phantom's apparent in-plane motion,
  and the gross-error fraction (> half a tag spacing) per frame;
* the fraction of true tag intersections inside the ED myocardium that were found;
* ablations: unmasked filtering, one filtering pass, no temporal smoothing;
* the tag-line measurement: in-plane displacement fields fitted to the control
  observations with and without tag-line points, against the true field;
* dense pixel tracks (``dense_spacing``, mm; ``--dense none`` skips): the time of
  ``track_study`` with them, their errors, and per SA plane at end-systole the
  slope of the radial displacement against the ED radius (wall thickening),
  dense tracks and tag intersections against the truth.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import (
    DENSE,
    INTERSECTION,
    TAG_LINE,
    TrackingOptions,
    track_plane,
    track_study,
    wrap,
)


def phase_errors(ph, n, pm, frame):
    """Wrapped phase errors (P, 2) at the pixels of plane n showing myocardium at ``frame``."""
    geo, mask = ph.study.planes[n].geometry, ph.study.planes[n].labels == 2
    rows, cols = mask.shape
    jj, ii = np.mgrid[0:rows, 0:cols]
    pix = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)
    X = ph.motion.inverse(geo.index_to_physical(pix), frame)
    inside = np.all(np.isfinite(X), axis=1)
    inside[inside] = ph.motion.inside_myocardium(X[inside])
    p = pix[inside].astype(int)
    truth = ph.tag_phase(n, X[inside]) + np.pi  # our tag lines (dark) sit at phase pi
    return np.abs(wrap(pm.phase[frame][:, p[:, 1], p[:, 0]].T - truth))


def tracking_errors(ph, tracks):
    """Errors (F, m) in pixels of all control points vs the apparent motion (NaN: no truth)."""
    err = np.full(tracks.valid.shape, np.nan)
    for n in np.unique(tracks.plane):
        sel = tracks.plane == n
        truth = np.stack([
            ph.apparent_inplane(int(n), tracks.pixels[0, sel], f) for f in range(tracks.n_frames)
        ])
        err[:, sel] = np.hypot(*(tracks.pixels[:, sel] - truth).transpose(2, 0, 1))
    return err


def field_errors(ph, tracks, n, use_lines, *, width=4.0, ridge=1e-2):
    """Fit a Gaussian-RBF in-plane displacement field to the valid observations.

    Intersections constrain both in-plane components, tag-line points only the
    component along their tag normal.  Returns the displacement error (pixels)
    at every ED myocardial pixel and frame, and the error of the transmural
    derivative ``d u_r / d r`` (radial from the mask centroid) for SA planes.
    """
    plane = ph.study.planes[n]
    mask = plane.labels == 2
    jj, ii = np.nonzero(mask)
    px = np.stack([ii, jj], 1).astype(float)
    center = px.mean(axis=0)
    radial = (px - center) / np.linalg.norm(px - center, axis=1, keepdims=True)
    g0, g1 = px.min(0) - width, px.max(0) + width
    ci, cj = np.meshgrid(np.arange(g0[0], g1[0], width), np.arange(g0[1], g1[1], width))
    centers = np.stack([ci.ravel(), cj.ravel()], 1)

    def rbf(x):
        return np.exp(-0.5 * np.sum((x[:, None] - centers[None]) ** 2, -1) / width**2)

    sel = (tracks.plane == n) & ((tracks.kind == INTERSECTION) | use_lines)
    x0 = tracks.pixels[0, sel]
    normal = np.einsum("mk,k...->m...", tracks.basis[sel, :, 0], plane.geometry.basis)
    dirs = [np.broadcast_to([1.0, 0.0], x0.shape), np.broadcast_to([0.0, 1.0], x0.shape)]
    line = tracks.kind[sel] == TAG_LINE
    dirs = [np.where(line[:, None], normal, dirs[0]), np.where(line[:, None], 0.0, dirs[1])]
    phi0 = rbf(x0)
    eval_pts = np.concatenate([px, px - 0.5 * radial, px + 0.5 * radial])
    phi_eval = rbf(eval_pts)
    u_err, g_err = [], []
    for f in range(1, tracks.n_frames):
        d = tracks.pixels[f, sel] - x0
        ok = tracks.valid[f, sel]
        rows_a, rhs = [], []
        for dvec in dirs:
            use = ok & (np.linalg.norm(dvec, axis=1) > 0)
            rows_a.append(phi0[use][:, :, None] * dvec[use][:, None, :])
            rhs.append(np.sum(d[use] * dvec[use], axis=1))
        a = np.concatenate(rows_a).reshape(-1, 2 * len(centers))
        b = np.concatenate(rhs)
        coef = np.linalg.solve(a.T @ a + ridge * np.eye(a.shape[1]), a.T @ b).reshape(-1, 2)
        u = phi_eval @ coef
        truth = ph.apparent_inplane(n, eval_pts, f) - eval_pts
        npx = len(px)
        u_err.append(np.linalg.norm(u[:npx] - truth[:npx], axis=1))
        dur = np.sum((u[2 * npx :] - u[npx : 2 * npx]) * radial, axis=1)
        dur_true = np.sum((truth[2 * npx :] - truth[npx : 2 * npx]) * radial, axis=1)
        g_err.append(np.abs(dur - dur_true))
    u_err, g_err = np.concatenate(u_err), np.concatenate(g_err)
    return u_err[np.isfinite(u_err)], g_err[np.isfinite(g_err)]


def transmural_slope(ph, tracks, truth, n, kind):
    """ES slope of radial displacement vs ED radius (radial from the ED mask centroid).

    Returns the slope of the tracks and of the truth over the points of ``kind``
    of plane n that are valid at ES and have a true position.
    """
    es = ph.es_frame
    mask = ph.study.planes[n].labels == 2
    center = np.argwhere(mask)[:, ::-1].mean(axis=0)
    sel = (tracks.plane == n) & (tracks.kind == kind) & tracks.valid[es]
    sel &= np.all(np.isfinite(truth[es]), axis=1)
    ed = tracks.pixels[0, sel]
    r = ed - center
    radius = np.hypot(*r.T)

    def slope(x):
        return np.polyfit(radius, np.sum((x - ed) * r, axis=1) / radius, 1)[0]

    return slope(tracks.pixels[es, sel]), slope(truth[es, sel]), int(sel.sum())


def dense_report(ph, runs, spacing):
    """Time, accuracy and transmural slopes of the dense pixel tracks."""
    study = ph.study
    times = []
    cpu0 = time.process_time()
    for _ in range(runs):
        t0 = time.perf_counter()
        tracks = track_study(study, workers=2, dense_spacing=spacing)
        times.append(time.perf_counter() - t0)
    cpu = (time.process_time() - cpu0) / runs
    dense = tracks.kind == DENSE
    print(f"dense tracks ({spacing} mm grid): track_study median {np.median(times):.2f} s wall "
          f"over {runs} runs {np.round(times, 2).tolist()}, {cpu:.2f} s CPU per run; "
          f"{dense.sum()} dense of {tracks.n_points} control points")
    truth = np.full(tracks.pixels.shape, np.nan)
    for n in np.unique(tracks.plane):
        sel = tracks.plane == n
        truth[:, sel] = np.stack([ph.apparent_inplane(int(n), tracks.pixels[0, sel], f)
                                  for f in range(tracks.n_frames)])
    err = np.hypot(*(tracks.pixels - truth).transpose(2, 0, 1))
    valid = np.where(tracks.valid, err, np.nan)
    print(f"  dense tracks, valid only: {summary(valid[:, dense])}; valid fraction "
          f"{tracks.valid[1:, dense].mean():.3f}")
    print(f"  dense tracks, all:        {summary(err[:, dense])}")
    print("  ES transmural slope d(u_r)/dR per SA plane (tracks / truth, n points):")
    for n in range(len(study.sa_planes)):
        cells = []
        for kind, name in ((DENSE, "dense"), (INTERSECTION, "intersections")):
            s, st, m = transmural_slope(ph, tracks, truth, n, kind)
            cells.append(f"{name} {s:.3f} / {st:.3f} (n={m})")
        print(f"    {study.planes[n].name}: " + "; ".join(cells))


def summary(err, frames=slice(1, None)):
    e = err[frames].ravel()
    e = e[np.isfinite(e)]
    return f"median {np.median(e):.3f} px, 90th pct {np.percentile(e, 90):.3f} px (n={e.size})"


def draw_figure(ph, tracks, err, n, path):
    """ED and ES panels of SA plane n: ED points, tracked points, gross errors marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plane, es = ph.study.planes[n], ph.es_frame
    sel = np.flatnonzero(tracks.plane == n)
    lam = ph.params.tag_spacing / plane.geometry.spacing[0]
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.2))
    mask = plane.labels == 2
    jj, ii = np.nonzero(mask)
    box = (ii.min() - 12, ii.max() + 12, jj.max() + 12, jj.min() - 12)
    for ax, f, title in ((axes[0], 0, "ED"), (axes[1], es, f"end-systole (frame {es})")):
        ax.imshow(plane.images[f], cmap="gray", interpolation="nearest")
        xy = tracks.pixels[f, sel]
        if f:
            for path_xy in tracks.pixels[: f + 1, sel].transpose(1, 0, 2):
                ax.plot(*path_xy.T, color="tab:orange", linewidth=0.7, alpha=0.8)
        kind = tracks.kind[sel]
        gross = err[f, sel] > lam / 2
        bad = ~tracks.valid[f, sel]
        for k, marker, label in ((INTERSECTION, "o", "tag intersection"),
                                 (TAG_LINE, ".", "tag-line point")):
            use = (kind == k) & ~gross & ~bad
            ax.scatter(*xy[use].T, s=22 if k == INTERSECTION else 14, marker=marker,
                       facecolors="none" if k == INTERSECTION else "tab:cyan",
                       edgecolors="tab:cyan", linewidths=1.2, label=label)
        ax.scatter(*xy[bad & ~gross].T, s=24, marker="s", facecolors="none",
                   edgecolors="yellow", label="flagged invalid")
        ax.scatter(*xy[gross].T, s=50, marker="x", color="red",
                   label=f"gross error (> {lam / 2:.1f} px)")
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        e = err[f, sel]
        e = e[np.isfinite(e)]
        ax.set_title(f"{plane.name} {title}: median error {np.median(e):.2f} px")
        ax.axis("off")
    axes[0].legend(loc="lower left", fontsize=8, framealpha=0.8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure written to {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--dense", default="0.2")
    args = parser.parse_args()

    t0 = time.perf_counter()
    ph = simulate(PhantomParameters(n_sa=5), seed=0)
    cpu0 = time.process_time()
    study = ph.study
    shape = study.planes[0].images.shape
    print(f"phantom: {len(study.planes)} planes x {shape[0]} frames x {shape[1]}x{shape[2]} "
          f"({time.perf_counter() - t0:.1f} s to simulate), ES = frame {ph.es_frame}")

    times = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        tracks = track_study(study, workers=2)
        times.append(time.perf_counter() - t0)
    cpu = (time.process_time() - cpu0) / args.runs
    print(f"track_study (2 workers): median {np.median(times):.2f} s wall over {args.runs} runs "
          f"{np.round(times, 2).tolist()}; {tracks.n_points} control points "
          f"({np.sum(tracks.kind == INTERSECTION)} intersections); {cpu:.2f} s CPU per run")

    print("phase error inside the myocardium (median rad):")
    ed_all, es_all = [], []
    for n, plane in enumerate(study.planes):
        _, pm = track_plane(plane.images, plane.labels == 2, plane.geometry, return_phase=True)
        ed, es = phase_errors(ph, n, pm, 0), phase_errors(ph, n, pm, ph.es_frame)
        ed_all.append(ed.ravel())
        es_all.append(es.ravel())
        print(f"  {plane.name}: ED {np.median(ed):.3f}  ES {np.median(es):.3f}")
    print(f"  all planes: ED {np.median(np.concatenate(ed_all)):.3f}  "
          f"ES {np.median(np.concatenate(es_all)):.3f}")

    err = tracking_errors(ph, tracks)
    lam = ph.params.tag_spacing / ph.params.pixel_spacing
    print(f"tracking, all points, frames 1..F-1: {summary(err)}")
    print(f"tracking, valid points only:         {summary(np.where(tracks.valid, err, np.nan))}")
    for kind, name in ((INTERSECTION, "intersections"), (TAG_LINE, "tag-line points")):
        print(f"  {name}: {summary(err[:, tracks.kind == kind])}")
    with np.errstate(invalid="ignore"):
        gross = np.nanmean(np.where(np.isfinite(err), err > lam / 2, np.nan), axis=1)
    print("gross-error fraction per frame (%):", np.round(100 * gross, 1).tolist())
    print("valid fraction per frame (%):", np.round(100 * tracks.valid.mean(axis=1), 1).tolist())

    found = total = 0
    for n in range(len(study.planes)):
        truth = ph.tag_intersections(n)
        ours = tracks.pixels[0][(tracks.plane == n) & (tracks.kind == INTERSECTION)]
        d = np.linalg.norm(truth[:, None] - ours[None], axis=2).min(axis=1)
        found += int(np.sum(d < 1.0))
        total += len(truth)
    print(f"tag intersections inside the ED myocardium found: {found}/{total} "
          f"= {found / total:.1%}")

    for label, opts in (("unmasked filtering", dict(masked=False)),
                        ("one pass per frame", dict(passes=1)),
                        ("no temporal smoothing", dict(smooth_frames=0))):
        e = tracking_errors(ph, track_study(study, workers=2, options=TrackingOptions(**opts)))
        print(f"ablation, {label}: {summary(e)}")

    print("tag-line points: fitted in-plane displacement field vs truth (all ED myocardium)")
    for use_lines in (False, True):
        fits = [field_errors(ph, tracks, n, use_lines) for n in range(len(study.planes))]
        u = np.concatenate([f[0] for f in fits])
        g_sa = np.concatenate([f[1] for f in fits[: len(study.sa_planes)]])
        print(f"  {'with' if use_lines else 'without'} tag-line points: displacement median "
              f"{np.median(u):.3f} px, 90th pct {np.percentile(u, 90):.3f} px; transmural "
              f"d(u_r)/dr median abs error {np.median(g_sa):.4f} (SA planes)")

    if args.dense.lower() != "none":
        dense_report(ph, args.runs, float(args.dense))

    if args.figure is not None:
        draw_figure(ph, tracks, err, 2, args.figure)


if __name__ == "__main__":
    main()
