"""Tests of sdm_logic.strain: gradients and strain on analytic motions, AHA segments, curves.

The analytic LV (``make_lv_model``) and ``twist`` are in ``sdm_logic.testing``;
test_vtkio.py and test_report.py reuse them through this module.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdm_logic.errors import GeometryError, GraphError, InputError
from sdm_logic.graph import NeighborGraph, build_graph
from sdm_logic.model import MeshlessModel
from sdm_logic.strain import (
    COMPONENTS,
    Strain,
    aha_segments,
    cardiac_frame,
    compute,
    curves,
    deformation_gradients,
    green_lagrange,
    to_cardiac,
)
from sdm_logic.testing import (
    make_lv_model,
    oblique_rotation,
    rotation,
    twist,
)


def expected_cardiac(E: np.ndarray, X: np.ndarray, apex: np.ndarray, axis: np.ndarray):
    """Cardiac components of a global tensor E (3,3) at points X, computed independently."""
    rel = X - apex
    r = rel - np.outer(rel @ axis, axis)
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    c = np.cross(axis, r)
    ll = np.broadcast_to(axis, r.shape)
    vec = {"r": r, "c": c, "l": ll}
    return np.stack(
        [np.einsum("ni,ij,nj->n", vec[p[1]], E, vec[p[2]]) for p in COMPONENTS], axis=-1
    )


@pytest.fixture(scope="module")
def lv() -> MeshlessModel:
    return make_lv_model()


AFFINE = {
    "stretch": np.diag([1.12, 0.85, 0.93]),
    "simple_shear": np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    "general": np.array([[1.05, 0.1, -0.04], [-0.07, 0.88, 0.12], [0.03, 0.05, 1.1]]),
}


@pytest.mark.parametrize("order", [1, 2], ids=["linear", "quadratic"])
@pytest.mark.parametrize("name", list(AFFINE), ids=list(AFFINE))
def test_affine_motion_gives_exact_green_lagrange(lv, name, order):
    A = AFFINE[name]
    X = lv.points
    pos = np.stack([X, X @ A.T + [0.3, -0.2, 0.5], X @ (0.5 * (A + np.eye(3))).T])
    s = compute(lv, pos, order=order)
    E1 = 0.5 * (A.T @ A - np.eye(3))
    B = 0.5 * (A + np.eye(3))
    E2 = 0.5 * (B.T @ B - np.eye(3))
    exp = np.stack(
        [np.zeros((len(X), 6)), *(expected_cardiac(E, X, lv.apex, lv.long_axis) for E in (E1, E2))]
    )
    err = np.abs(s.values - exp).max()
    assert err < 1e-10, err  # LSQ gradient is exact for affine motion (all points)
    assert np.abs(s.F_grad[1] - A).max() < 1e-10


def test_rigid_motion_has_zero_strain(lv):
    R = rotation([0.3, -0.5, 0.8], 0.7)
    pos = np.stack([lv.points, lv.points @ R.T + [5.0, 1.0, -2.0]])
    s = compute(lv, pos)
    assert np.abs(s.values).max() < 1e-12


def test_stretch_along_cardiac_axes_local_frame():
    """Radial/longitudinal stretch in a model aligned with z: Ell and Ecc read off directly."""
    m = make_lv_model(oblique=False)
    lam = 1.1
    A = np.diag([1.0, 1.0, lam])  # stretch along the long axis only
    s = compute(m, np.stack([m.points, m.points @ A.T]))
    assert np.allclose(s.values[1, :, 2], (lam**2 - 1) / 2, atol=1e-12)
    assert np.abs(s.values[1][:, [0, 1, 3, 4, 5]]).max() < 1e-12


def _lattice(h: float, n_side: int, center: np.ndarray) -> np.ndarray:
    g = (np.arange(n_side) - (n_side - 1) / 2) * h
    return center + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def _twist_interior_error(h: float, n_side: int = 9, kappa: float = 0.05) -> float:
    """Max |E - exact| of a twist over the interior of a lattice block in the wall."""
    apex, axis = np.zeros(3), np.array([0.0, 0, 1])
    X = _lattice(h, n_side, np.array([3.0, 0.0, 4.0]))
    graph = build_graph(X, radius=1.01 * np.sqrt(3) * h)  # full 26-neighbor stencils
    F = deformation_gradients(X, twist(X, apex, axis, kappa), graph)
    vals = to_cardiac(green_lagrange(F), cardiac_frame(X, apex, axis))
    rho = np.hypot(X[:, 0], X[:, 1])
    exact = np.zeros_like(vals)
    exact[:, 2] = kappa**2 * rho**2 / 2  # Ell
    exact[:, 5] = kappa * rho / 2  # Ecl
    interior = graph.degree() == 26
    return float(np.abs(vals - exact)[interior].max())


def test_twist_matches_exact_in_interior_with_second_order_convergence():
    # kappa = 0.05 rad/mm: ~20 degrees of twist over a mouse LV; lattice spacing 0.025 mm
    e1, e2 = _twist_interior_error(0.05), _twist_interior_error(0.025)
    assert e2 < 1e-6, e2
    assert e1 / e2 > 3.5, (e1, e2)  # second order on point-symmetric stencils: ratio -> 4


@pytest.mark.parametrize(("order", "min_ratio"), [(1, 1.8), (2, 3.2)], ids=["linear", "quadratic"])
def test_twist_on_irregular_cloud_converges(order, min_ratio):
    """k-NN neighborhoods of a jittered cloud, surfaces included: first / second order."""
    errs = []
    for h in (0.6, 0.3):
        m = make_lv_model(h, seed=1)
        kappa = 0.05
        X = m.points
        s = compute(m, np.stack([X, twist(X, m.apex, m.long_axis, kappa)]), order=order)
        rel = X - m.apex
        rho = np.linalg.norm(rel - np.outer(rel @ m.long_axis, m.long_axis), axis=1)
        exact = np.zeros((len(X), 6))
        exact[:, 2], exact[:, 5] = kappa**2 * rho**2 / 2, kappa * rho / 2
        errs.append(np.median(np.abs(s.values[1] - exact)))
    assert errs[0] / errs[1] > min_ratio, errs


def test_quadratic_fit_is_exact_for_quadratic_motion(lv):
    X = lv.points
    c = X.mean(axis=0)
    Q = np.array([[0.01, -0.02, 0.015], [0.02, 0.0, -0.01], [-0.005, 0.01, 0.02]])
    pos = np.stack([X, X + ((X - c) ** 2) @ Q.T])  # x_a = X_a + sum_b Q_ab (X_b - c_b)^2
    F_exact = np.eye(3) + 2 * Q * (X - c)[:, None, :]
    F2 = deformation_gradients(X, pos, lv.graph, order=2)
    F1 = deformation_gradients(X, pos, lv.graph, order=1)
    assert np.abs(F2[1] - F_exact).max() < 1e-10
    assert np.abs(F1[1] - F_exact).max() > 1e-4  # the linear fit is not exact here


def test_all_frames_at_once_equal_frame_by_frame(lv):
    X = lv.points
    pos = np.stack([twist(X, lv.apex, lv.long_axis, k) for k in (0.0, 0.03, -0.04)])
    F_all = deformation_gradients(X, pos, lv.graph)
    for f in range(3):
        assert np.allclose(F_all[f], deformation_gradients(X, pos[f], lv.graph), atol=1e-14)


def test_reference_frame_other_than_ed(lv):
    X = lv.points
    A = AFFINE["general"]
    pos = np.stack([X, X @ A.T, X @ AFFINE["stretch"].T @ A.T])
    s = compute(lv, pos, reference=1)
    assert s.reference == 1
    assert np.abs(s.values[1]).max() < 1e-12
    ax = A @ lv.long_axis / np.linalg.norm(A @ lv.long_axis)
    # E of frame 2 relative to frame 1 expressed in frame 1's cardiac frame
    Fr = A @ AFFINE["stretch"] @ np.linalg.inv(A)
    Er = 0.5 * (Fr.T @ Fr - np.eye(3))
    exp = expected_cardiac(Er, pos[1], A @ lv.apex, ax)
    assert np.abs(s.values[2] - exp).max() < 1e-10
    assert np.array_equal(s.segments, compute(lv, pos).segments)  # material labels from ED


def test_coplanar_neighborhood_falls_back_to_two_ring():
    """A point whose neighbors all lie in one plane still gets the exact affine gradient."""
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, (60, 3))
    X = np.concatenate([X, [[1.3, 1.3, 1.3], [1.5, 1.3, 1.3], [1.3, 1.5, 1.3], [1.5, 1.5, 1.3]]])
    n = len(X)
    # point 60 is connected only to three neighbors in its plane z = 1.3, which join the cloud
    base = build_graph(X[:60], neighbors=8)
    extra = np.array([[60, 61], [60, 62], [60, 63], [61, 0], [62, 1], [63, 2], [61, 3]])
    e = np.concatenate([base.edges, extra, extra[:, ::-1]])
    d = np.linalg.norm(X[e[:, 0]] - X[e[:, 1]], axis=1)
    graph = NeighborGraph(edges=e, distances=d, weights=np.exp(-(d**2) / 2), n_points=n)
    A = AFFINE["general"]
    F = deformation_gradients(X, X @ A.T, graph)
    assert np.abs(F - A).max() < 1e-10


def test_planar_cloud_raises_graph_error():
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.uniform(-1, 1, (40, 2)), np.zeros(40)])
    graph = build_graph(X, neighbors=8)
    with pytest.raises(GraphError, match="coplanar"):
        deformation_gradients(X, X, graph)


def test_bad_inputs(lv):
    with pytest.raises(InputError, match="positions"):
        deformation_gradients(lv.points, lv.points[:-1], lv.graph)
    bad = np.stack([lv.points, lv.points])
    bad[1, 3, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        compute(lv, bad)
    with pytest.raises(InputError, match="graph"):
        deformation_gradients(lv.points[:-1], lv.points[:-1], lv.graph)
    with pytest.raises(InputError, match="reference frame"):
        compute(lv, bad[:1], reference=3)


# --- AHA segments ----------------------------------------------------------------------

# Canonical anatomy: long axis +z (toward base = superior), patient anterior = -y (LPS),
# septum toward patient right (-x), lateral wall toward patient left (+x), inferior (+y).
ANT, SEPT, INF, LAT = np.array([0, -1.0, 0]), np.array([-1.0, 0, 0]), [0, 1.0, 0], [1.0, 0, 0]


def _dir(a, b, t):
    v = np.cos(np.deg2rad(t)) * np.asarray(a) + np.sin(np.deg2rad(t)) * np.asarray(b)
    return v / np.linalg.norm(v)


# (direction in the short-axis plane, basal segment, apical segment)
SECTORS = [
    (ANT, 1, 13),
    (_dir(ANT, SEPT, 60), 2, 14),  # anteroseptal, 30 degrees past the insertion
    (_dir(SEPT, INF, 30), 3, 14),  # inferoseptal
    (_dir(SEPT, INF, 75), 4, 15),  # inferior
    (np.asarray(INF), 4, 15),
    (_dir(INF, LAT, 60), 5, 16),  # inferolateral
    (_dir(LAT, ANT, 40), 6, 16),  # anterolateral
    (_dir(LAT, ANT, 80), 1, 13),  # 10 degrees lateral of anterior: still anterior
]
APEX, BASE, AXIS = np.array([0.0, 0, -9]), np.zeros(3), np.array([0.0, 0, 1])
INSERTION = 3.0 * _dir(ANT, SEPT, 30) + [0, 0, -2.0]  # anterior RV insertion


def _ring_points(z: float, radius: float = 3.0) -> np.ndarray:
    return np.array([[*(radius * d[:2]), z] for d, *_ in SECTORS])


@pytest.mark.parametrize("use_default", [False, True], ids=["insertion", "default-angle"])
def test_aha_numbering_on_constructed_points(use_default):
    ins = None if use_default else INSERTION
    cap = 0.1  # cavity from s = 0.1 (z = -8.1) to the base: thirds of 8.1 mm
    basal, mid, apical = _ring_points(-1.0), _ring_points(-4.0), _ring_points(-7.0)
    seg = aha_segments(
        np.concatenate([basal, mid, apical, [[0.3, 0.2, -8.5]]]),
        APEX,
        BASE,
        AXIS,
        rv_insertion=ins,
        apex_cap=cap,
    )
    exp_basal = [b for _, b, _ in SECTORS]
    exp = exp_basal + [b + 6 for b in exp_basal] + [a for *_, a in SECTORS] + [17]
    assert seg.tolist() == exp


def test_aha_rotation_invariant_and_handed():
    pts = np.concatenate([_ring_points(z) for z in (-1.0, -4.0, -7.0)])
    ref = aha_segments(pts, APEX, BASE, AXIS, rv_insertion=INSERTION)
    R = oblique_rotation()
    t = np.array([4.0, -2.0, 7.0])
    rot = aha_segments(
        pts @ R.T + t, R @ APEX + t, R @ BASE + t, R @ AXIS, rv_insertion=R @ INSERTION + t
    )
    assert np.array_equal(ref, rot)
    M = np.diag([-1.0, 1, 1])  # a mirror image swaps septum and lateral wall
    mirrored = aha_segments(pts @ M, APEX, BASE, AXIS, rv_insertion=INSERTION @ M)
    assert not np.array_equal(ref, mirrored)


def test_aha_thirds_and_cap_boundaries():
    z = np.array([-8.95, -8.2, -7.9, -5.2, -5.1, -2.5, -2.4, -0.01, 0.3])
    pts = np.column_stack([np.zeros_like(z), -3 * np.ones_like(z), z])  # anterior wall
    seg = aha_segments(pts, APEX, BASE, AXIS, rv_insertion=INSERTION, apex_cap=0.1)
    # s = (z + 9) / 9; cap below 0.1 (z < -8.1); thirds of [-8.1, 0]: -5.4, -2.7
    assert seg.tolist() == [17, 17, 13, 7, 7, 1, 1, 1, 1]


def test_aha_errors():
    pts = _ring_points(-1.0)
    with pytest.raises(GeometryError, match="base_center"):
        aha_segments(pts, APEX, BASE, -AXIS)
    with pytest.raises(GeometryError, match="rv_insertion"):
        aha_segments(pts, APEX, BASE, AXIS, rv_insertion=[0.0, 0, -3])
    with pytest.raises(GeometryError, match="antero-posterior"):
        aha_segments(pts, APEX, APEX + [0, -5.0, 0], [0, -1.0, 0])


def test_model_segments_cover_all_17(lv):
    s = compute(lv, lv.points[None])
    counts = np.bincount(s.segments, minlength=18)
    assert counts[0] == 0 and np.all(counts[1:] > 0), counts


# --- curves -----------------------------------------------------------------------------


def test_curves_means_peaks_and_time_to_peak():
    seg = np.array([1, 1, 7, 12, 17, 17])
    t = np.linspace(0, 1, 5)
    shape = np.sin(np.pi * t)  # peaks at frame 2
    vals = np.zeros((5, 6, 6))
    vals[:, :, 0] = 0.3 * shape[:, None] * np.arange(1, 7)  # Err grows with the point index
    vals[:, :, 1] = -0.1 * shape[:, None]
    vals[:, :, 2] = -0.05 * t[:, None]  # Ell keeps falling: peak at the last frame
    vals[:, :, 5] = 0.02 * np.cos(np.pi * t)[:, None]  # shear: largest magnitude at frame 0 / 4
    s = Strain(
        values=vals,
        frame=np.tile(np.eye(3), (6, 1, 1)),
        segments=seg,
        F_grad=np.zeros((5, 6, 3, 3)),
    )
    c = curves(s, frame_times=0.01 * np.arange(5) + 0.2)
    g, mid, s1 = c.labels.index("global"), c.labels.index("mid"), c.labels.index("1")
    assert np.allclose(c.values[g, :, 0], 0.3 * shape * 3.5)
    assert np.allclose(c.values[mid, :, 0], 0.3 * shape * 3.5)  # points 3, 4 -> mean 3.5
    assert np.allclose(c.values[s1, :, 0], 0.3 * shape * 1.5)
    assert c.peak[g, 0] == pytest.approx(0.3 * 3.5) and c.peak_frame[g, 0] == 2
    assert c.peak[g, 1] == pytest.approx(-0.1) and c.peak_frame[g, 1] == 2
    assert c.peak[g, 2] == pytest.approx(-0.05) and c.peak_frame[g, 2] == 4
    assert abs(c.peak[g, 5]) == pytest.approx(0.02) and c.peak_frame[g, 5] in (0, 4)
    assert c.time_to_peak[g, 0] == pytest.approx(0.02)
    empty = c.labels.index("2")
    assert c.counts[empty] == 0 and np.isnan(c.peak[empty]).all()
    assert (c.peak_frame[empty] == -1).all() and np.isnan(c.time_to_peak[empty]).all()
    assert np.allclose(c.series("17"), vals[:, 4:6].mean(axis=1))
    with pytest.raises(InputError, match="frame_times"):
        curves(s, frame_times=np.zeros(3))
