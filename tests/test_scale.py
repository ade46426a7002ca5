"""Scale-free defaults: the same study in other units gives the same analysis.

A human heart is about ten times a mouse heart and beats about eight times
slower; tagged MRI of it uses about ten times the pixel size and tag spacing.
:meth:`PhantomParameters.scaled` gives exactly that study (the same image
arrays), so every default that is not derived from the data (an absolute
millimeter or second) shows up as a difference between the two analyses.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdm_logic.errors import ParameterError
from sdm_logic.graph import build_graph
from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.pipeline import SDMParameters, analyze
from sdm_logic.solver import SparseDeformableModel

LENGTH, TIME = 10.0, 8.0
SMALL = PhantomParameters(
    n_frames=10, supersampling=1, slice_samples=1, pixel_spacing=0.14, image_size=(100, 100)
)
"""A quick mouse study (5 pixels per tag period, like a clinical one) that is still tracked
well (ES median error 0.06 mm of 0.54 mm motion, verdict good); its x10 version has pixel for
pixel the same images and labels (checked below)."""


@pytest.fixture(scope="module")
def pair():
    """(phantom, analysis) of the small study and of its x10 / x8 version, default settings."""
    out = []
    for params in (SMALL, SMALL.scaled(length=LENGTH, time=TIME)):
        phantom = simulate(params, seed=0)
        out.append((phantom, analyze(phantom.study)))
    return out


def _lattice(n: int = 7, step: float = 0.25) -> np.ndarray:
    g = np.arange(n) * step
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + [1.0, -2.0, 3.0]


def test_knn_graph_of_a_lattice_does_not_depend_on_units():
    """A cubic lattice has 12 equidistant second neighbors: ties must not be broken by rounding."""
    pts = _lattice()
    edges = [build_graph(pts * f, neighbors=12).edges for f in (1.0, LENGTH, 0.1)]
    for e in edges[1:]:
        assert np.array_equal(e, edges[0])


@pytest.mark.parametrize("method", ["ldm", "l1l2"])
def test_solver_is_scale_equivariant(method, rng):
    """lam is dimensionless: K T and D_c T are both mm (transforms act on coordinates
    normalized by the RMS radius, graph weights are relative to the median edge), so
    every length x10 gives positions x10 (and gamma, a tenth of the median edge, x10)."""
    pts = _lattice(6)
    ctrl = rng.choice(len(pts), 60, replace=False)
    targets = pts[ctrl] + 0.05 * np.sin(3 * pts[ctrl]) + 0.01 * rng.standard_normal((60, 3))
    targets[:5] += 0.3  # gross errors for l1l2
    fits = [
        SparseDeformableModel(pts * f, neighbors=12).fit(ctrl, targets * f, method=method, lam=10.0)
        for f in (1.0, LENGTH)
    ]
    d = [fit.positions - pts * f for fit, f in zip(fits, (1.0, LENGTH), strict=True)]
    assert np.linalg.norm(d[1] - LENGTH * d[0]) <= 1e-6 * np.linalg.norm(LENGTH * d[0])
    assert np.array_equal(fits[0].outliers != 0, fits[1].outliers != 0)


def test_scaled_study_has_the_same_images(pair):
    (pa, _), (pb, _) = pair
    for x, y in zip(pa.study.planes, pb.study.planes, strict=True):
        assert np.array_equal(x.images, y.images) and np.array_equal(x.labels, y.labels), x.name
        assert np.allclose(y.geometry.spacing, LENGTH * x.geometry.spacing)
    assert np.allclose(pb.study.frame_times, TIME * pa.study.frame_times)


def test_scaled_study_gives_scaled_displacements_and_equal_strain(pair):
    """Issue 14, item 1: displacements x10 within 3 %, strain curves equal within 0.01."""
    (pa, a), (_, b) = pair
    assert a.model.n_points == b.model.n_points and a.used.sum() == b.used.sum()
    da, db = a.positions - a.model.points, b.positions - b.model.points
    for f in range(1, len(da)):
        err = np.linalg.norm(db[f] - LENGTH * da[f]) / np.linalg.norm(LENGTH * da[f])
        assert err < 0.03, f"frame {f}: displacements differ by {err:.1%} of the motion"
    es = pa.es_frame
    ratio = np.median(np.linalg.norm(db[es], axis=1)) / np.median(np.linalg.norm(da[es], axis=1))
    assert abs(ratio / LENGTH - 1) < 0.03
    assert np.nanmax(np.abs(b.curves.values - a.curves.values)) < 0.01
    assert np.array_equal(np.isnan(a.curves.values), np.isnan(b.curves.values))
    assert a.quality.verdict == b.quality.verdict


@pytest.mark.parametrize("value", ["fine", -0.3, float("nan"), [0.3]])
def test_dense_spacing_accepts_mm_auto_or_none_only(value):
    assert SDMParameters(dense_spacing=0.3).dense_spacing == 0.3
    assert SDMParameters(dense_spacing=None).dense_spacing is None
    with pytest.raises(ParameterError, match="dense_spacing"):
        SDMParameters(dense_spacing=value)
