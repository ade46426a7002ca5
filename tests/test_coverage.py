"""Issue 14 item 3: any SA slice coverage is analyzed, the model covers the tracked myocardium."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sdm_logic.errors import GeometryError
from sdm_logic.imageio import PlaneGeometry
from sdm_logic.model import Contours, build_model
from sdm_logic.model.cloud import insert_controls
from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.pipeline import SDMParameters, analyze
from sdm_logic.results import summary_of
from sdm_logic.tagging import TagOptions

#: Small and fast: 6 frames of 50 x 50 pixels of 0.15 mm, tags 0.7 mm apart.
FAST = dict(n_frames=6, image_size=(50, 50), pixel_spacing=0.15, tag_spacing=0.7,
            supersampling=1, slice_samples=3)
#: Known tags: automatic detection needs more myocardium than an apical cap slice shows.
PARAMS = SDMParameters(dense_spacing=None, tags=TagOptions(spacing=0.7, angles=(0.0, 90.0)))

COVERAGE = {
    # the study: from 1.3 mm above the endocardial apex to 0.8 mm below the base
    "sa-only, 5 slices, open apex": dict(n_sa=5, sa_spacing=0.8, sa_base_offset=0.8,
                                         la_angles_deg=()),
    # 3 slices, the last cuts the apical cap obliquely (myocardium, no blood pool)
    "3 slices + LA, apical cap": dict(n_sa=3, sa_spacing=2.4, sa_base_offset=0.9),
    # 14 slices from 0.5 mm above the base (no heart in the first) to the endocardial apex
    "14 slices + LA over the base": dict(n_sa=14, sa_spacing=0.45, sa_base_offset=-0.5),
}


def _geometry(origin=(0.0, 0.0, 0.0)) -> PlaneGeometry:
    return PlaneGeometry(origin=origin, direction=np.eye(3), spacing=(0.5, 0.25), thickness=2.0)


def test_labeled_myocardium_is_the_mask_within_reach_of_its_plane():
    mask = np.zeros((8, 6), bool)  # rows j, cols i
    mask[2, 3] = True  # pixel (i, j) = (3, 2) at x = 1.5, y = 0.5
    contours = Contours(
        endo=np.zeros((0, 3)), epi=np.zeros((0, 3)), endo_plane=np.zeros(0, int),
        epi_plane=np.zeros(0, int), planes=[_geometry()], kinds=("SA",),
        long_axis=np.array([0.0, 0.0, 1.0]), pixel_spacing=0.25, myocardium=(mask,),
    )
    pts = np.array([
        [1.5, 0.5, 0.0],    # on the pixel
        [1.7, 0.6, 0.4],    # same pixel, 0.4 mm off the plane
        [1.5, 0.5, 0.6],    # beyond the reach
        [1.0, 0.5, 0.0],    # the neighboring pixel (i = 2), not myocardium
        [1.5, -3.0, 0.0],   # off the image
    ])
    assert contours.labeled_myocardium(pts, reach=0.5).tolist() == [1, 1, 0, 0, 0]
    # the slab (half the thickness, 1 mm) bounds the reach
    assert contours.labeled_myocardium(pts, reach=5.0).tolist() == [1, 1, 1, 0, 0]
    no_labels = Contours(**{**contours.__dict__, "myocardium": ()})
    assert not no_labels.labeled_myocardium(pts, reach=5.0).any()


def test_insert_controls_drops_a_few_far_points_and_refuses_many():
    lattice = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    inside = lattice[:19] + 0.4
    far = np.array([[20.0, 2.0, 2.0]])
    points, idx, dropped = insert_controls(lattice, np.vstack([inside, far]), 1.0,
                                           max_dropped=0.05)
    assert dropped.tolist() == [False] * 19 + [True]
    np.testing.assert_array_equal(points[idx], inside)
    with pytest.raises(GeometryError, match="1 of 19 points"):
        insert_controls(lattice, np.vstack([inside[:18], far]), 1.0, max_dropped=0.05)


@pytest.fixture(scope="module", params=list(COVERAGE), ids=list(COVERAGE))
def analyzed(request):
    phantom = simulate(PhantomParameters(**FAST, **COVERAGE[request.param]), seed=0)
    return phantom, analyze(phantom.study, PARAMS)


def test_coverage_variant_runs_and_drops_few(analyzed):
    phantom, result = analyzed
    summary = summary_of(result)
    tracked = int(result.tracks.valid[0].sum())
    assert summary["dropped_control_points"] <= 0.01 * tracked
    assert summary["control_points"] == tracked - summary["dropped_control_points"]
    assert len(result.model.control_idx) == summary["control_points"]
    # every labeled SA slice keeps its tracked points in the model
    kept_planes = set(result.tracks.plane[result.used].tolist())
    assert kept_planes == set(np.unique(result.tracks.plane[result.tracks.valid[0]]).tolist())


def test_coverage_variant_in_plane_motion_on_the_observed_region(analyzed):
    """In-plane (short-axis) ES displacement of the model points between the labeled slices.

    Error median over true motion median; at these small settings the standard
    stack (6 slices from 0.9 mm below the base, 2 LA) gives 0.22 and these
    variants 0.22 to 0.29; a model left at rest gives 1.
    """
    phantom, result = analyzed
    model, es = result.model, phantom.es_frame
    axis = model.long_axis
    t = model.points @ axis
    sa_t = [p.geometry.origin @ axis for p in result.study.sa_planes if p.labels.any()]
    region = (t >= min(sa_t)) & (t <= max(sa_t)) & phantom.motion.inside_myocardium(model.points)
    pts = model.points[region]
    true = phantom.motion.forward(pts, es) - pts
    est = result.positions[es, region] - pts

    def in_plane(v):
        return np.linalg.norm(v - np.outer(v @ axis, axis), axis=1)

    ratio = np.median(in_plane(est - true)) / np.median(in_plane(true))
    assert ratio < 0.35


def test_coverage_variant_model_reaches_the_apex(analyzed):
    """The apical cap below the last labeled slice is modeled (before: apex in the last ring)."""
    phantom, result = analyzed
    model, motion = result.model, phantom.motion
    assert np.linalg.norm(model.apex - motion.apex) < 3 * phantom.params.pixel_spacing
    lo = min(p.geometry.origin @ motion.long_axis
             for p in result.study.sa_planes if p.labels.any())
    cap = motion.sample_myocardium(0.07)
    cap = cap[cap @ motion.long_axis < lo]
    d, _ = cKDTree(model.points).query(cap)
    assert np.mean(d <= model.spacing) >= 0.8


def test_one_sa_contour_model_stays_in_the_myocardium():
    """3 SA slices 3.3 mm apart, only the middle one in the heart, 2 LA planes.

    The surfaces rest on one SA ring and two LA profiles: with a CPD kernel of
    0.6 epicardial radii 81 % of the model points lay in the true myocardium
    and 16 % in the blood pool (the basal half's endocardium drawn inward
    between the LA planes); the default kernel of 1.2 radii keeps it coherent.
    """
    params = PhantomParameters(**{**FAST, "n_frames": 2}, n_sa=3, sa_spacing=3.3,
                               sa_base_offset=-0.4)
    phantom = simulate(params, seed=0)
    model = build_model(phantom.study)
    assert np.mean(phantom.motion.inside_myocardium(model.points)) > 0.9
    assert np.mean(phantom.motion.inside_cavity(model.points)) < 0.05
