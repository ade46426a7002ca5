"""Coherent point drift against known transformations (Myronenko and Song 2010)."""

from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from sdm_logic.cpd import (
    AffineTransform,
    NonrigidTransform,
    RigidTransform,
    register_affine,
    register_nonrigid,
    register_rigid,
)
from sdm_logic.errors import InputError, ParameterError


def _bumpy(nsub: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """An asymmetric closed surface (mm): vertices and pyvista faces."""
    sphere = pv.Icosphere(radius=1.0, nsub=nsub)
    p = np.asarray(sphere.points, float)
    x, y, z = p.T
    r = 1 + 0.15 * x * y + 0.1 * np.sin(3 * z) + 0.12 * x**2 * z
    return 5 * p * r[:, None] * [1, 1, 1.5], sphere.faces


def _spacing(points: np.ndarray) -> float:
    return float(cKDTree(points).query(points, k=2)[0][:, 1].mean())


def _warp(p: np.ndarray, amp: float) -> np.ndarray:
    """A smooth non-rigid warp (wavelength ~25 mm on a ~15 mm object)."""
    return p + amp * np.column_stack(
        [np.sin(p[:, 1] / 4), np.cos(p[:, 2] / 5), np.sin(p[:, 0] / 4)]
    )


def _outliers(X: np.ndarray, rng: np.random.Generator, fraction: float = 0.1) -> np.ndarray:
    extra = rng.uniform(X.min(axis=0), X.max(axis=0), size=(int(fraction * len(X)), 3))
    return np.vstack([X, extra])


# CPD is a local method: transformations far from the identity on near-symmetric
# shapes fall into other minima (as with any EM registration), so the known
# transforms here are moderate.
ROT = Rotation.from_rotvec(np.deg2rad(15) * np.array([1.0, 2.0, -1.0]) / np.sqrt(6)).as_matrix()


@pytest.mark.parametrize("scale", [1.0, 1.3], ids=["rigid", "similarity"])
def test_rigid_recovers_known_transform(scale):
    Y, _ = _bumpy()
    t = np.array([3.0, -2.0, 7.0])
    X = scale * Y @ ROT.T + t
    res = register_rigid(X, Y, scale=scale != 1.0)
    assert isinstance(res.transform, RigidTransform)
    assert res.converged
    assert np.abs(res.moved - X).max() < 1e-6  # mm, noise-free
    assert np.allclose(res.transform.R, ROT, atol=1e-9)
    assert res.transform.s == pytest.approx(scale, abs=1e-9)
    assert np.allclose(res.transform.t, t, atol=1e-6)
    assert np.allclose(res.transform(Y), res.moved)


def test_rigid_with_outliers(rng):
    Y, _ = _bumpy()
    X = 1.3 * Y @ ROT.T + [3.0, -2.0, 7.0]
    res = register_rigid(_outliers(X, rng), Y, w=0.1)
    assert np.abs(res.moved - X).max() < 1e-6


def test_affine_recovers_known_transform():
    Y, _ = _bumpy()
    B = np.array([[1.1, 0.05, -0.1], [0.03, 0.95, 0.08], [0.05, -0.05, 1.15]])
    X = Y @ B.T + [1.0, 2.0, 3.0]
    res = register_affine(X, Y)
    assert isinstance(res.transform, AffineTransform)
    assert np.abs(res.moved - X).max() < 1e-4
    assert np.allclose(res.transform.B, B, atol=1e-6)


@pytest.mark.parametrize("rank", [None, 100], ids=["exact", "low-rank"])
def test_nonrigid_recovers_correspondences_of_a_smooth_warp(rank):
    """A sub-spacing warp of an ellipsoid: every point back to < 0.1 spacing."""
    Y = np.asarray(pv.Icosphere(radius=1.0, nsub=3).points) * [5.0, 5.0, 8.0]
    sp = _spacing(Y)
    X = _warp(Y, 0.3)
    res = register_nonrigid(X, Y, beta=12.0, lam=2.0, rank=rank, max_iter=300, tol=1e-10)
    assert isinstance(res.transform, NonrigidTransform)
    err = np.linalg.norm(res.moved - X, axis=1)
    assert err.max() < 0.1 * sp
    assert np.allclose(res.transform(Y), res.moved)


@pytest.mark.parametrize("outliers", [False, True], ids=["clean", "10% outliers"])
def test_nonrigid_recovers_a_warped_surface(outliers, rng):
    """A warp of several spacings: registered points lie on the warped surface.

    Tangential sliding along a smooth surface is not observable from point
    positions, so the check is the distance to the true warped surface, in
    units of the point spacing.
    """
    Y, faces = _bumpy()
    sp = _spacing(Y)
    X = _warp(Y, 1.5)
    assert np.linalg.norm(X - Y, axis=1).max() > 2.5 * sp
    fine, fine_faces = _bumpy(nsub=5)
    target = pv.PolyData(_warp(fine, 1.5), fine_faces)
    data = _outliers(X, rng) if outliers else X
    res = register_nonrigid(
        data, Y, beta=3.0, lam=2.0, w=0.1 if outliers else 0.0, rank=150, max_iter=300, tol=1e-8
    )
    d = np.abs(pv.PolyData(res.moved).compute_implicit_distance(target)["implicit_distance"])
    assert np.mean(d) < 0.05 * sp
    assert np.percentile(d, 95) < 0.1 * sp


def test_labels_restrict_correspondences():
    """Two concentric spheres: with labels each moves onto its own target."""
    inner = np.asarray(pv.Icosphere(radius=2.0, nsub=2).points)
    outer = np.asarray(pv.Icosphere(radius=3.0, nsub=2).points)
    Y = np.vstack([inner, outer])
    lab = np.repeat([0, 1], [len(inner), len(outer)])
    X = 1.2 * Y + [0.5, 0.0, 0.0]
    res = register_affine(X, Y, x_labels=lab, y_labels=lab)
    assert np.abs(res.moved - X).max() < 1e-6


def test_low_rank_matches_exact_kernel():
    Y, _ = _bumpy(nsub=2)
    X = _warp(Y, 0.8)
    exact = register_nonrigid(X, Y, beta=4.0, max_iter=20, tol=1e-12)
    low = register_nonrigid(X, Y, beta=4.0, max_iter=20, tol=1e-12, rank=len(Y) - 1, seed=3)
    assert np.abs(exact.moved - low.moved).max() < 1e-6


def test_results_do_not_depend_on_units():
    Y, _ = _bumpy(nsub=2)
    X = _warp(Y, 0.8)
    mm = register_nonrigid(X, Y, beta=4.0, w=0.1, max_iter=30)
    um = register_nonrigid(1000 * X, 1000 * Y, beta=4000.0, w=0.1, max_iter=30)
    assert np.allclose(1000 * mm.moved, um.moved, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"X": np.zeros((5, 2)), "Y": np.zeros((5, 3))}, InputError),
        ({"X": np.full((5, 3), np.nan), "Y": np.zeros((5, 3))}, InputError),
        ({"X": np.ones((5, 3)), "Y": np.ones((5, 3)), "w": 1.0}, ParameterError),
        ({"X": np.ones((5, 3)), "Y": np.ones((5, 3)), "x_labels": np.zeros(4, int)}, InputError),
        (
            {"X": np.ones((5, 3)), "Y": np.ones((5, 3)), "x_labels": np.ones(5, int)},
            InputError,
        ),
        ({"X": np.ones((5, 3)), "Y": np.ones((5, 3)), "max_iter": 0}, ParameterError),
    ],
    ids=["dimension", "nan", "w", "label-shape", "label-without-centroid", "max_iter"],
)
def test_bad_input(kwargs, error):
    with pytest.raises(error):
        register_rigid(**kwargs)


def test_nonrigid_bad_parameters():
    Y = np.random.default_rng(0).normal(size=(20, 3))
    with pytest.raises(ParameterError, match="beta"):
        register_nonrigid(Y, Y, beta=0.0)
    with pytest.raises(ParameterError, match="lam"):
        register_nonrigid(Y, Y, beta=1.0, lam=-1.0)
