"""Why the infarct's radial strain is doubled: the SA tracks of the hypokinetic sector.

    python benchmarks/bench_infarct_tracks.py [--seed 0] [--planes SA2 SA3]
        [--severity 0.6] [--frame F]

Simulates ``PhantomParameters.preset("mouse", infarct=True)`` (the ``mouse
infarct`` variant of ``bench_protocols.py``) and tracks each named SA plane as
the analysis does (detected lattice, ``dense_spacing="auto"``), once as it runs
and once with each of the two inputs of the local tag fits
(:mod:`sdm_logic.tagging.refine`) replaced by the phantom's truth:

- ``certainty``: the fits' myocardium weights (the Gabor-tracked pixels completed
  to the cavity, :mod:`sdm_logic.tagging.cavity`) replaced by the true
  myocardium of the slice center in that frame;
- ``wave vectors``: the deformation gradient of the neighboring tracks (which
  gives the fits' wave vectors ``K_0 F^-1``) replaced by the gradient of
  :meth:`Phantom.apparent_inplane` (the true in-plane motion of the tags);
- ``both``;

and, to place the cause, with the local fits left out (``no local fits``: the
tag points alone, the dense tracks invalid), without the cavity completion
(``no cavity``), and with the true certainty and the wave vectors fitted to the
image from frame 1 on (``image waves``: the hand-off's
:meth:`LocalTagFit.wavevectors`).

Per plane and variant it prints, for the tracks of the infarct sector
(contractility < 0.6 at ED) and of normal tissue (> 0.95), the slope of the
in-plane radial displacement (about the plane's ED track centroid) against the
ED radius, mm/mm, of the tracks and of the apparent truth at the same ED pixels,
and the median radial error (tracked - apparent, mm, + outward) per quarter of
the true wall (0 endo .. 1 epi).  The frame is end-systole unless ``--frame``.
A few seconds per plane and variant.
"""

from __future__ import annotations

import argparse
from contextlib import ExitStack
from unittest import mock

import numpy as np

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.tagging import track_plane
from sdm_logic.tagging import tracking as tracking_mod
from sdm_logic.tagging.geometry import study_lattices
from sdm_logic.tagging.lattice import mean_spacing
from sdm_logic.tagging.refine import DenseRefiner, WaveVectorFit

QUARTERS = (0.0, 0.25, 0.5, 0.75)
SECTORS = (("infarct", lambda a: a < 0.6), ("normal", lambda a: a > 0.95))
VARIANTS = ("as run", "certainty", "wave vectors", "both", "no local fits", "no cavity",
            "image waves")


def true_certainty(phantom, tracker, frame: int) -> np.ndarray:
    """The true myocardium (rows, cols) of the tracker's crop at the slice center in ``frame``."""
    rows, cols = tracker.cm.shape
    jj, ii = np.mgrid[0:rows, 0:cols]
    ij = np.stack([ii.ravel() + tracker.lo[0], jj.ravel() + tracker.lo[1]], axis=1)
    ed = phantom.motion.inverse(tracker.geometry.index_to_physical(ij.astype(float)), frame)
    inside = np.isfinite(ed).all(axis=1) & phantom.motion.inside_myocardium(ed)
    return inside.reshape(rows, cols).astype(float)


def true_inverse_gradients(phantom, plane_index: int, refiner, lo, frame: int):
    """``DenseRefiner._inverse_gradients`` from the apparent in-plane motion's gradient."""
    ij, h = refiner.points + lo, 0.5
    moved = [phantom.apparent_inplane(plane_index, ij + d, frame)
             for d in ((h, 0), (-h, 0), (0, h), (0, -h))]
    grad = np.stack([moved[0] - moved[1], moved[2] - moved[3]], axis=2) / (2 * h)
    sane = np.isfinite(grad).all(axis=(1, 2))
    return sane, np.linalg.inv(np.where(sane[:, None, None], grad, np.eye(2)))


def image_wave_init(init):
    """``DenseRefiner.__init__`` that fits the wave vectors to every frame from the start."""
    def wrapped(refiner, *args, **kwargs):
        init(refiner, *args, **kwargs)
        spacing = mean_spacing(refiner.nominal)
        refiner.wave_fit = WaveVectorFit(spacing)
    return wrapped


def tracked(phantom, lattices, plane_index: int, variant: str):
    """The plane's ControlTracks with the variant's truth substituted."""
    plane = phantom.study.planes[plane_index]
    state = {}
    step = tracking_mod._PlaneTracker.step

    def recording_step(tracker, t):
        state["tracker"], state["t"] = tracker, t
        return step(tracker, t)

    with ExitStack() as stack:
        stack.enter_context(mock.patch.object(tracking_mod._PlaneTracker, "step", recording_step))
        if variant in ("certainty", "both", "image waves"):
            stack.enter_context(mock.patch.object(
                tracking_mod._PlaneTracker, "_fit_certainty",
                lambda tracker, t: true_certainty(phantom, tracker, t)))
        if variant in ("wave vectors", "both"):
            stack.enter_context(mock.patch.object(
                DenseRefiner, "_inverse_gradients",
                lambda refiner, _: true_inverse_gradients(
                    phantom, plane_index, refiner, state["tracker"].lo, state["t"])))
        if variant == "no local fits":
            stack.enter_context(mock.patch.object(tracking_mod, "DenseRefiner",
                                                  lambda *args, **kwargs: None))
        if variant == "no cavity":
            stack.enter_context(mock.patch.object(tracking_mod, "complete_to_cavity",
                                                  lambda image, certainty, *args: certainty))
        if variant == "image waves":
            stack.enter_context(mock.patch.object(DenseRefiner, "__init__",
                                                  image_wave_init(DenseRefiner.__init__)))
        return track_plane(plane.images, plane.labels == phantom.study.myocardium_label,
                           plane.geometry, lattice=lattices[plane.name], dense_spacing="auto",
                           plane_index=plane_index, name=plane.name)


def sector_rows(phantom, tracks, plane_index: int, frame: int) -> list[str]:
    """Slopes and the radial error profile of each sector's valid tracks."""
    geometry = phantom.study.planes[plane_index].geometry
    contractility = phantom.motion.contractility(tracks.ed_positions)
    wall = phantom.motion.wall_coordinates(tracks.ed_positions)[0]
    center = tracks.ed_positions.mean(axis=0)
    rows = []
    for name, member in SECTORS:
        sel = tracks.valid[frame] & member(contractility)
        ed = tracks.ed_positions[sel]
        apparent = geometry.index_to_physical(
            phantom.apparent_inplane(plane_index, tracks.pixels[0][sel], frame))
        ok = np.isfinite(apparent).all(axis=1)
        rel = (ed - center) @ geometry.basis
        radius = np.hypot(*rel.T)
        unit = rel / radius[:, None]
        u_track = np.sum(((tracks.positions[frame][sel] - ed) @ geometry.basis) * unit, axis=1)
        u_true = np.sum(((apparent - ed) @ geometry.basis) * unit, axis=1)
        slopes = [np.polyfit(radius[ok], u[ok], 1)[0] for u in (u_track, u_true)]
        err, w = (u_track - u_true)[ok], wall[sel][ok]
        profile = [np.median(err[(w >= q) & (w < q + 0.25)]) for q in QUARTERS]
        rows.append(f"{name:8s} {ok.sum():4d}  {slopes[0]:+.3f} / {slopes[1]:+.3f}   "
                    + " ".join(f"{e:+.3f}" for e in profile))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planes", nargs="+", default=["SA2", "SA3"])
    ap.add_argument("--severity", type=float, default=0.6)
    ap.add_argument("--frame", type=int, default=None)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    args = ap.parse_args()
    params = PhantomParameters.preset("mouse", infarct=True, infarct_severity=args.severity)
    phantom = simulate(params, seed=args.seed)
    frame = phantom.es_frame if args.frame is None else args.frame
    lattices = study_lattices(phantom.study)
    names = [p.name for p in phantom.study.planes]
    print(f"frame {frame}; sector, tracks, radial slope tracks / apparent truth, "
          "radial error (mm) by wall quarter endo..epi")
    for name in args.planes:
        for variant in args.variants:
            tracks = tracked(phantom, lattices, names.index(name), variant)
            for row in sector_rows(phantom, tracks, names.index(name), frame):
                print(f"{name} {variant:13s} {row}")


if __name__ == "__main__":
    main()
