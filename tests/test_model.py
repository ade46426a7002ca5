"""Meshless LV model from the ED labels of the project phantom (issue 6)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import pyvista as pv
from scipy.spatial import cKDTree

from sdm_logic.errors import GeometryError, InputError, ParameterError
from sdm_logic.imageio import CineStudy
from sdm_logic.model import build_model, extract_contours
from sdm_logic.model.cloud import insert_controls
from sdm_logic.phantom import PhantomParameters, simulate

PX = 0.1  # phantom pixel size, mm


@pytest.fixture(scope="module")
def phantom():
    """Default phantom geometry; 2 frames and no supersampling (labels are unaffected)."""
    return simulate(PhantomParameters(n_frames=2, supersampling=1, slice_samples=1), seed=0)


@pytest.fixture(scope="module")
def controls(phantom):
    """ED control points in the true myocardium (a seeded subset of a grid)."""
    grid = phantom.motion.sample_myocardium(0.3)
    return grid[np.random.default_rng(6).choice(len(grid), 150, replace=False)]


@pytest.fixture(scope="module")
def model(phantom, controls):
    return build_model(phantom.study, control_points=controls)


def _distance(surface: pv.PolyData, points: np.ndarray) -> np.ndarray:
    cloud = pv.PolyData(np.asarray(points, float))
    return np.abs(cloud.compute_implicit_distance(surface)["implicit_distance"])


def _sa_range(phantom) -> tuple[float, float]:
    t = [p.geometry.origin @ phantom.motion.long_axis for p in phantom.study.sa_planes]
    return min(t), max(t)


def test_contours_lie_on_the_true_surfaces(phantom):
    c = extract_contours(phantom.study)
    assert np.degrees(np.arccos(c.long_axis @ phantom.motion.long_axis)) < 1e-3
    for pts, true in ((c.endo, phantom.motion.endo_surface), (c.epi, phantom.motion.epi_surface)):
        assert np.percentile(_distance(true, pts), 95) < 1.0 * PX


def test_open_base_edge_of_la_contours_is_excluded(phantom):
    """No LA contour point on the straight edge where the labels stop at the base."""
    c = extract_contours(phantom.study)
    mo = phantom.motion
    t_base = mo.base_center @ mo.long_axis
    for pts, plane, true in (
        (c.endo, c.endo_plane, mo.endo_surface),
        (c.epi, c.epi_plane, mo.epi_surface),
    ):
        la = np.isin(plane, [k for k, kind in enumerate(c.kinds) if kind == "LA"])
        near_base = la & (pts @ mo.long_axis > t_base - 3 * PX)
        # points near the base plane are kept only on the walls, never across them
        assert np.all(_distance(true, pts[near_base]) < 1.5 * PX)


def test_reversed_plane_order_gives_the_same_axis(phantom):
    study = phantom.study
    reversed_study = dataclasses.replace(study, planes=study.planes[::-1])
    assert np.allclose(
        extract_contours(reversed_study).long_axis, extract_contours(study).long_axis
    )


def test_axis_sign_without_long_axis_planes(phantom):
    """SA slices only: the sign comes from the rings narrowing toward the apex."""
    study = dataclasses.replace(phantom.study, planes=phantom.study.sa_planes[::-1])
    assert extract_contours(study).long_axis @ phantom.motion.long_axis > 0.999


def test_surfaces_fit_their_contours(model):
    for surface, pts in ((model.endo, model.contours.endo), (model.epi, model.contours.epi)):
        d = _distance(surface, pts) / PX
        assert d.mean() < 0.5
        assert np.percentile(d, 95) < 1.0


def test_surfaces_match_the_truth_between_slices(model, phantom):
    """Held-out: surface points between the slices, away from every imaging plane."""
    lo, hi = _sa_range(phantom)
    planes = [p.geometry for p in phantom.study.planes]
    for surface, true in (
        (model.endo, phantom.motion.endo_surface),
        (model.epi, phantom.motion.epi_surface),
    ):
        q = np.asarray(surface.points)
        t = q @ phantom.motion.long_axis
        off_planes = np.min([np.abs(g.distance(q)) for g in planes], axis=0) > 2 * PX
        held_out = (t >= lo) & (t <= hi) & off_planes
        assert held_out.sum() > 500
        assert _distance(true, q[held_out]).max() < 1.0 * PX


def test_points_lie_in_the_true_myocardium(model, phantom):
    assert np.mean(phantom.motion.inside_myocardium(model.points)) >= 0.97


def test_points_cover_the_true_myocardium(model, phantom):
    lo, hi = _sa_range(phantom)
    samples = phantom.motion.sample_myocardium(0.07)
    t = samples @ phantom.motion.long_axis
    samples = samples[(t >= lo) & (t <= hi)]
    d, _ = cKDTree(model.points).query(samples)
    assert np.mean(d <= model.spacing) >= 0.95


def test_apex_is_closed(model, phantom):
    mo = phantom.motion
    assert np.linalg.norm(model.apex - mo.apex) < 1.0 * PX
    assert np.linalg.norm(model.base_center - mo.base_center) < 1.0 * PX
    assert model.long_axis @ mo.long_axis > 1 - 1e-9
    t_base = model.base_center @ model.long_axis
    for surface in (model.endo, model.epi):  # the only open edge is the base
        edges = surface.extract_feature_edges(
            boundary_edges=True, feature_edges=False, manifold_edges=False, non_manifold_edges=False
        )
        assert edges.n_points > 0
        assert np.allclose(np.asarray(edges.points) @ model.long_axis, t_base, atol=1e-6)
    # the apical cap below the last SA slice is filled with model points
    lo, _ = _sa_range(phantom)
    cap = mo.sample_myocardium(0.07)
    cap = cap[cap @ mo.long_axis < lo]
    d, _ = cKDTree(model.points).query(cap)
    assert np.mean(d <= model.spacing) >= 0.95


def test_control_points_are_model_points(model, controls):
    assert np.array_equal(model.points[model.control_idx], controls)
    lattice = np.delete(model.points, model.control_idx, axis=0)
    d, _ = cKDTree(controls).query(lattice)
    assert d.min() >= 0.3 * model.spacing
    assert model.graph.n_points == model.n_points


def test_spacing_and_size(model):
    assert model.spacing == pytest.approx(2.5 * PX)
    assert 1000 < model.n_points < 10_000
    nearest = cKDTree(model.points).query(model.points, k=2)[0][:, 1]
    assert np.median(nearest) == pytest.approx(model.spacing, rel=1e-6)  # even spacing


def test_tetrahedra_cover_the_wall(model, phantom):
    cells = model.cells
    assert cells.shape[1] == 4 and cells.min() >= 0 and cells.max() < model.n_points
    p = model.points[cells]
    vol = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
    assert np.all(vol > 0)
    assert np.mean(phantom.motion.inside_myocardium(p.mean(axis=1))) >= 0.97
    used = np.zeros(model.n_points, bool)
    used[cells.ravel()] = True
    assert used.mean() > 0.97


def _with_labels(study: CineStudy, make) -> CineStudy:
    planes = [dataclasses.replace(p, labels=make(p)) for p in study.planes]
    return dataclasses.replace(study, planes=planes)


def test_empty_label_map(phantom):
    study = _with_labels(phantom.study, lambda p: np.zeros_like(p.labels))
    with pytest.raises(InputError, match="empty"):
        build_model(study)


def test_no_label_maps(phantom):
    study = _with_labels(phantom.study, lambda p: None)
    with pytest.raises(InputError, match="label map"):
        build_model(study)


def test_single_slice(phantom):
    study = _with_labels(
        phantom.study, lambda p: p.labels if p.name == "SA2" else np.zeros_like(p.labels)
    )
    with pytest.raises(InputError, match="at least two"):
        build_model(study)


def test_labels_without_myocardium(phantom):
    study = _with_labels(phantom.study, lambda p: np.where(p.labels == 2, 1, p.labels))
    with pytest.raises(InputError, match="myocardium label 2"):
        build_model(study)


def test_labels_off_the_image_grid(phantom):
    study = _with_labels(phantom.study, lambda p: p.labels)
    study.planes[0].labels = study.planes[0].labels[:-3]  # set after construction
    with pytest.raises(GeometryError, match="does not match the image grid"):
        build_model(study)


def test_bad_arguments(phantom, model):
    with pytest.raises(InputError, match="study_or_contours"):
        build_model(np.zeros((10, 3)))
    with pytest.raises(ParameterError, match="spacing"):
        build_model(model.contours, spacing=-1.0)
    with pytest.raises(ParameterError, match="larger spacing"):
        build_model(model.contours, spacing=0.01)
    lattice = np.delete(model.points, model.control_idx, axis=0)
    far = model.apex - 5.0 * model.long_axis
    with pytest.raises(GeometryError, match="control_points"):
        insert_controls(lattice, far[None], model.spacing)
    with pytest.raises(InputError, match="coincide"):
        insert_controls(lattice, lattice[[10, 10]], model.spacing)
    with pytest.raises(InputError, match="control_points"):
        insert_controls(lattice, np.zeros((3, 2)), model.spacing)
