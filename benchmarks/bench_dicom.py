"""DICOM route against NIfTI route: the same study, and how far the analysis follows it.

Writes a small phantom as NIfTI (with the DICOM pixel values) and as DICOM,
loads both with ``load_study`` and compares the studies (pixels, labels,
geometry, frame times) and the analyses (``analyze``, tag points only).  As
a reference it also analyses the NIfTI study with its geometry and frame
times perturbed by a relative 1e-14: the spread the analysis shows for
inputs equal to machine precision.

Run: ``python benchmarks/bench_dicom.py`` (about a minute on 2 cores).
"""

from __future__ import annotations

import copy
import tempfile
import time
from pathlib import Path

import numpy as np

from sdm_logic.imageio import PlaneGeometry, load_study
from sdm_logic.phantom import PhantomParameters, simulate, write_phantom
from sdm_logic.phantom.dicom import dicom_values, write_dicom
from sdm_logic.pipeline import SDMParameters, analyze

SMALL = PhantomParameters(n_frames=4, image_size=(64, 64), pixel_spacing=0.2, n_sa=4,
                          sa_spacing=1.2, sa_thickness=1.2, supersampling=2, slice_samples=3,
                          tag_spacing=1.0)


def _differences(a, b) -> str:
    d = np.linalg.norm(a.positions - b.positions, axis=-1)
    mid = np.abs(a.curves.series("mid") - b.curves.series("mid")).max()
    return (f"positions max {d.max():.4f} mm, median {np.median(d):.5f} mm; "
            f"mid strain curves max {mid:.4f}")


def _perturbed(study, eps: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    out = copy.deepcopy(study)
    for p in out.planes:
        g = p.geometry
        p.geometry = PlaneGeometry(g.origin * (1 + eps * rng.standard_normal(3)),
                                   g.direction + eps * rng.standard_normal((3, 3)), g.spacing,
                                   g.thickness * (1 + eps))
    out.frame_times = out.frame_times * (1 + eps)
    return out


def main() -> None:
    ph = simulate(SMALL, seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        p = write_phantom(dicom_values(ph), root / "nifti")
        write_dicom(ph, root / "dicom")
        la_labels = (p["la1_labels"], p["la2_labels"])
        nifti = load_study(p["sa"], p["sa_labels"], la=(p["la1"], p["la2"]), la_labels=la_labels)
        dicom = load_study(root / "dicom", p["sa_labels"], la=(root / "dicom",),
                           la_labels=la_labels)
    pairs = list(zip(nifti.planes, dicom.planes, strict=True))
    pix = max(np.abs(a.images - b.images).max() for a, b in pairs)
    geo = max(np.abs(a.geometry.origin - b.geometry.origin).max() for a, b in pairs)
    print(f"studies: pixel difference {pix}, origin difference {geo:.2e} mm, frame times "
          f"{np.abs(nifti.frame_times - dicom.frame_times).max():.2e} s")
    params = SDMParameters(dense_spacing=None)
    t0 = time.perf_counter()
    ref = analyze(nifti, params)
    print(f"analysis of the NIfTI study: {time.perf_counter() - t0:.1f} s")
    print("same NIfTI study again:      ", _differences(ref, analyze(nifti, params)))
    print("DICOM study:                 ", _differences(ref, analyze(dicom, params)))
    print("NIfTI, geometry x (1+1e-14): ", _differences(ref, analyze(_perturbed(nifti, 1e-14),
                                                                    params)))


if __name__ == "__main__":
    main()
