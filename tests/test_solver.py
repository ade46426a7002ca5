"""Tests of the sparse deformable model solver against analytic and independent solutions."""

from __future__ import annotations

import numpy as np
import pytest

from sdm_logic import (
    GraphError,
    InputError,
    ObservabilityError,
    ParameterError,
    SparseDeformableModel,
)
from sdm_logic.graph import build_graph
from sdm_logic.solver import iterations
from sdm_logic.solver.system import NormalSystem, build_D, build_K

METHODS = ["ldm", "l1", "l1l2"]


def shell_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points filling a thick-walled cylinder shell (LV-like), mm."""
    r = np.sqrt(rng.uniform(1.5**2, 2.5**2, n))
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 5, n)
    return np.column_stack([r * np.cos(th), r * np.sin(th), z])


def random_bases(rng: np.random.Generator, m: int, k: int) -> np.ndarray:
    """Random orthonormal observation bases (m, 3, k)."""
    return np.stack([np.linalg.qr(rng.normal(size=(3, k)))[0] for _ in range(m)])


def affine_map(x: np.ndarray) -> np.ndarray:
    A = np.array([[1.08, 0.12, -0.03], [-0.05, 0.93, 0.06], [0.02, -0.04, 1.1]])
    return x @ A.T + np.array([0.4, -0.3, 0.25])


@pytest.fixture
def problem(rng):
    pts = shell_points(rng, 600)
    idx = rng.choice(len(pts), 120, replace=False)
    return pts, idx


# --------------------------------------------------------------------------- K and D


def test_K_matches_eq1_by_explicit_sum(rng):
    """||K T||^2 equals Eq. 1 summed edge by edge in raw mm coordinates."""
    pts = shell_points(rng, 40)
    graph = build_graph(pts, neighbors=6)
    vh = np.column_stack([pts, np.ones(len(pts))])
    K = build_K(vh, graph)
    T = rng.normal(size=(4 * len(pts), 3))
    blocks = T.reshape(len(pts), 4, 3)
    expected = sum(
        w**2 * np.sum((blocks[i].T @ vh[i] - blocks[j].T @ vh[i]) ** 2)
        for (i, j), w in zip(graph.edges, graph.weights, strict=True)
    )
    assert np.isclose(np.sum((K @ T) ** 2), expected, rtol=1e-12)
    D = build_D(vh)
    assert np.allclose(D @ T, np.einsum("na,nad->nd", vh, blocks))


def test_global_affine_is_in_null_space_of_K(rng):
    pts = shell_points(rng, 200)
    sdm = SparseDeformableModel(pts)
    T = np.tile(rng.normal(size=(4, 3)), (len(pts), 1))
    assert np.abs(sdm.K @ T).max() < 1e-12


def test_transforms_of_a_wider_embedding(rng):
    """Transforms acting on ``(x, e_r, 1)`` (6 columns): Eq. 1 edge by edge, and LDM
    reproduces a radial thickening ``c e_r`` plus an affine motion at every point (it is
    affine in the embedding, so free of internal energy)."""
    pts = shell_points(rng, 300)
    graph = build_graph(pts, neighbors=12)
    e_r = pts[:, :2] / np.linalg.norm(pts[:, :2], axis=1)[:, None]
    xi = np.column_stack([pts / 2.0, e_r, np.ones(len(pts))])
    K = build_K(xi, graph)
    T = rng.normal(size=(6 * len(pts), 3))
    blocks = T.reshape(len(pts), 6, 3)
    expected = sum(
        w**2 * np.sum((blocks[i].T @ xi[i] - blocks[j].T @ xi[i]) ** 2)
        for (i, j), w in zip(graph.edges[:200], graph.weights[:200], strict=True)
    )
    assert np.isclose(np.sum((K[:200] @ T) ** 2), expected, rtol=1e-12)
    assert np.allclose(build_D(xi) @ T, np.einsum("na,nad->nd", xi, blocks))
    u = affine_map(pts) - pts + 0.2 * np.column_stack([e_r, np.zeros(len(pts))])
    assert np.abs(K @ np.tile(np.linalg.lstsq(xi, u, rcond=None)[0], (len(pts), 1))).max() < 1e-9
    idx = rng.choice(len(pts), 60, replace=False)
    system = NormalSystem(K, xi, idx, None, lam=1.0, ridge=1e-11)
    fitted = system.displacements(u[idx].reshape(-1, 1))[0]
    assert np.abs(fitted - u).max() < 1e-6


# --------------------------------------------------------------------------- acceptance 1


@pytest.mark.parametrize("partial", [False, True], ids=["full", "partial"])
def test_ldm_reproduces_global_affine(problem, rng, partial):
    pts, idx = problem
    sdm = SparseDeformableModel(pts, neighbors=12)
    basis = random_bases(rng, len(idx), 2) if partial else None
    fit = sdm.fit(idx, affine_map(pts[idx]), method="ldm", basis=basis)
    assert np.abs(fit.positions - affine_map(pts)).max() < 1e-8


# --------------------------------------------------------------------------- acceptance 2


def _cvxpy_reference(pts, idx, targets, sdm, method, lam, gamma, basis, group):
    """Solve Eq. 3/4/5 with cvxpy in raw mm homogeneous coordinates."""
    cp = pytest.importorskip("cvxpy")
    vh = np.column_stack([pts, np.ones(len(pts))])
    K = build_K(vh, sdm.graph)
    Dc = build_D(vh, idx)
    T = cp.Variable((4 * len(pts), 3))
    X = Dc @ T - targets  # (m, 3) residual in mm
    B = np.broadcast_to(np.eye(3), (len(idx), 3, 3)) if basis is None else basis
    R = cp.hstack(
        [cp.reshape(cp.sum(cp.multiply(X, B[:, :, k]), axis=1), (len(idx), 1), order="C")
         for k in range(B.shape[2])]
    )
    if method == "ldm":
        data = cp.sum_squares(R)
    elif method == "l1":
        data = cp.sum(cp.norm(R, 2, axis=1)) if group else cp.sum(cp.abs(R))
    else:
        inner = cp.norm(R, 2, axis=1) if group else R
        data = cp.sum(cp.huber(inner, M=gamma / 2))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(K @ T) + lam * data))
    prob.solve(solver=cp.CLARABEL, tol_gap_rel=1e-12, tol_gap_abs=1e-12, tol_feas=1e-12)
    return prob.value, (vh[:, None, :] @ T.value.reshape(len(pts), 4, 3))[:, 0]


CONVEX_CASES = [
    (method, partial, group)
    for method in METHODS
    for partial in (False, True)
    for group in ((False,) if method == "ldm" else (False, True))
]


@pytest.mark.parametrize(
    "method,partial,group",
    CONVEX_CASES,
    ids=[f"{m}-{'partial' if p else 'full'}{'-group' if g else ''}" for m, p, g in CONVEX_CASES],
)
def test_matches_convex_solver(rng, method, partial, group):
    pts = shell_points(rng, 160)
    idx = rng.choice(len(pts), 40, replace=False)
    targets = affine_map(pts[idx]) + rng.normal(0, 0.05, (40, 3))
    targets[:4] += rng.normal(0, 1.5, (4, 3))
    basis = random_bases(rng, 40, 2) if partial else None
    sdm = SparseDeformableModel(pts, neighbors=10)
    lam, gamma = 0.7, 0.08
    # a tight tolerance: this test is about reaching the optimum, not about speed
    fit = sdm.fit(
        idx, targets, method=method, lam=lam, gamma=gamma, basis=basis, group=group, tol=1e-9
    )
    ref_value, ref_pos = _cvxpy_reference(pts, idx, targets, sdm, method, lam, gamma, basis, group)
    assert fit.converged
    assert abs(fit.energy[-1] - ref_value) <= 1e-6 * ref_value
    assert np.abs(fit.positions - ref_pos).max() < 1e-4


def _outlier_problem(rng: np.random.Generator, frames: int = 1):
    """160 shell points, 40 control points with noise and 4 gross errors per frame."""
    pts = shell_points(rng, 160)
    idx = rng.choice(len(pts), 40, replace=False)
    targets = affine_map(pts[idx]) + rng.normal(0, 0.05, (frames, 40, 3))
    targets[:, :4] += rng.normal(0, 1.5, (frames, 4, 3))
    return pts, idx, targets, SparseDeformableModel(pts, neighbors=10)


@pytest.mark.parametrize("factor", [0.03, 0.3, 3.0, 30.0], ids=lambda f: f"gamma_x{f}")
def test_l1l2_matches_convex_solver_across_gamma(rng, factor):
    """Eq. 5 for two samples at once, gamma from 0.03 to 30 x the default: the cvxpy minimizer.

    The validation (Fig. 2a) sweeps gamma over this range with many samples per call.
    Without the ridge (it lifts the objective by 1e-7 relative at the smallest gamma)
    the objectives agree to 1e-12.
    """
    pts, idx, targets, _ = _outlier_problem(rng, frames=2)
    sdm = SparseDeformableModel(pts, neighbors=10, ridge=0.0)
    gamma = factor * sdm.default_gamma()
    fit = sdm.fit(idx, targets, method="l1l2", gamma=gamma, tol=1e-10, max_iter=100_000)
    assert fit.converged
    value = 0.0
    for f in range(2):
        ref_value, ref_pos = _cvxpy_reference(pts, idx, targets[f], sdm, "l1l2", 1.0, gamma,
                                              None, False)
        np.testing.assert_allclose(fit.positions[f], ref_pos, rtol=0, atol=2e-4)
        value += ref_value
    assert fit.energy[-1] == pytest.approx(value, rel=1e-8)


@pytest.mark.parametrize("factor", [0.2, 1.0, 20.0], ids=lambda f: f"lam_x{f}")
def test_l1_on_a_factorization_at_another_lam_solves_eq4(rng, factor):
    """Eq. 4 with weight lam on a system factorized at lambda = 1 (the ADMM penalty)."""
    pts, idx, targets, sdm = _outlier_problem(rng)
    lam = factor * sdm.default_gamma()
    system = sdm.system(idx)
    fit = sdm.fit(idx, targets[0], method="l1", lam=lam, system=system, tol=1e-9,
                  max_iter=100_000)
    ref_value, ref_pos = _cvxpy_reference(pts, idx, targets[0], sdm, "l1", lam, None, None,
                                          False)
    assert fit.converged and system.lam == 1.0 and fit.lam == lam
    assert abs(fit.energy[-1] - ref_value) <= 1e-6 * ref_value
    assert np.abs(fit.positions - ref_pos).max() < 1e-4


@pytest.mark.parametrize("method", ["ldm", "l1l2"])
def test_system_at_another_lam_is_refused_but_for_l1(problem, method):
    pts, idx = problem
    sdm = SparseDeformableModel(pts)
    system = sdm.system(idx, lam=2.0)
    with pytest.raises(InputError, match="factorized with lam = 2"):
        sdm.fit(idx, pts[idx], method=method, lam=1.0, system=system)
    assert sdm.fit(idx, pts[idx], method=method, system=system).lam == 2.0


# --------------------------------------------------------------------------- acceptance 3


@pytest.mark.parametrize("group", [False, True], ids=["elementwise", "group"])
def test_l1l2_energy_monotone_and_fast(rng, group):
    """Monotone energy; 1e-6 relative change reached in typically < 30 iterations."""
    first_below = []
    for _ in range(5):
        pts = shell_points(rng, 800)
        idx = rng.choice(len(pts), 160, replace=False)
        targets = affine_map(pts[idx]) + rng.normal(0, 0.03, (160, 3))
        targets[:16] += rng.normal(0, 1.0, (16, 3))
        fit = SparseDeformableModel(pts).fit(idx, targets, method="l1l2", group=group)
        E = fit.energy
        assert np.all(np.diff(E) <= 1e-12 * E[0])
        assert fit.converged
        rel_change = -np.diff(E) / E[1:]
        first_below.append(int(np.argmax(rel_change < 1e-6)) + 1)
    assert np.median(first_below) < 30, first_below


def test_l1l2_settled_support_step_reaches_the_minimizer(rng, monkeypatch):
    """The direct step on a settled support ends at Eq. 5's minimizer in fewer iterations.

    Partial observations, missing entries and gross errors, the default tolerance: the
    fit lands on the cvxpy minimizer to rounding (measured 4e-13 mm; the plain
    iterations, the step disabled, stop 4e-5 mm from it at that tolerance).
    """
    pts = shell_points(rng, 160)
    idx = rng.choice(len(pts), 40, replace=False)
    targets = affine_map(pts[idx]) + rng.normal(0, 0.05, (40, 3))
    targets[:4] += rng.normal(0, 1.5, (4, 3))
    basis = random_bases(rng, 40, 2)
    valid = np.ones(40, bool)
    valid[[5, 11, 17, 23, 29]] = False
    sdm = SparseDeformableModel(pts, neighbors=10, ridge=0.0)
    system = sdm.system(idx, basis=basis)
    gamma = sdm.default_gamma()
    kw = dict(method="l1l2", gamma=gamma, basis=basis, valid=valid, system=system)
    fit = sdm.fit(idx, targets, **kw)
    monkeypatch.setattr(iterations, "STABLE_SUPPORT", 10**9)
    plain = sdm.fit(idx, targets, **kw)
    _, ref_pos = _cvxpy_reference(pts, idx[valid], targets[valid], sdm, "l1l2", 1.0, gamma,
                                  basis[valid], False)
    err, err_plain = (np.abs(f.positions - ref_pos).max() for f in (fit, plain))
    assert fit.converged and plain.converged
    assert fit.n_iter < plain.n_iter, (fit.n_iter, plain.n_iter)
    assert err < 1e-8, (err, err_plain)


# --------------------------------------------------------------------------- acceptance 4


def test_l1l2_rejects_gross_outliers(rng):
    pts = shell_points(rng, 1500)
    sdm = SparseDeformableModel(pts)
    idx = rng.choice(len(pts), 300, replace=False)
    truth = affine_map(pts)
    targets = truth[idx] + rng.normal(0, 0.02, (300, 3))
    outl = rng.choice(300, 30, replace=False)
    spacing = sdm.graph.median_distance
    direction = rng.normal(size=(30, 3))
    targets[outl] += 5 * spacing * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    held_out = np.setdiff1d(np.arange(len(pts)), idx)
    err = {}
    fits = {}
    for method in ("ldm", "l1l2"):
        fits[method] = sdm.fit(idx, targets, method=method)
        err[method] = np.linalg.norm(fits[method].positions - truth, axis=1)[held_out].mean()
    assert err["l1l2"] < 0.5 * err["ldm"]
    mag = np.linalg.norm(fits["l1l2"].outliers, axis=1)
    is_out = np.zeros(300, bool)
    is_out[outl] = True
    assert mag[is_out].sum() > 0.9 * mag.sum()
    assert np.all(mag[is_out] > 0)


# --------------------------------------------------------------------------- null space / ridge


def test_ridge_has_no_effect_on_positions(problem, rng):
    pts, idx = problem
    targets = affine_map(pts[idx]) + rng.normal(0, 0.05, (len(idx), 3))
    a = SparseDeformableModel(pts, ridge=1e-11).fit(idx, targets, method="l1l2", tol=1e-12)
    b = SparseDeformableModel(pts, ridge=1e-9).fit(idx, targets, method="l1l2", tol=1e-12)
    assert np.abs(a.positions - b.positions).max() < 1e-6


def test_frames_share_one_factorization(problem, rng):
    pts, idx = problem
    frames = np.stack([affine_map(pts[idx]) * s for s in (1.0, 1.05, 0.95)])
    frames += rng.normal(0, 0.03, frames.shape)
    sdm = SparseDeformableModel(pts)
    both = sdm.fit(idx, frames, method="l1l2")
    assert both.positions.shape == (3, len(pts), 3)
    for f in range(3):
        one = sdm.fit(idx, frames[f], method="l1l2", tol=1e-6)
        assert np.abs(one.positions - both.positions[f]).max() < 1e-4


@pytest.mark.parametrize("partial", [False, True])
def test_reweighted_fit_equals_a_new_factorization(problem, rng, partial):
    """``H_mu`` from the ``lam`` factorization equals the fit factorized with ``mu``."""
    pts, idx = problem
    basis = random_bases(rng, len(idx), 2) if partial else None
    sdm = SparseDeformableModel(pts)
    system = sdm.system(idx, lam=2.0, basis=basis, dense=True)
    S = rng.normal(size=(system.q, 3))
    for mu in (0.3, 7.0):
        direct = sdm.system(idx, lam=mu, basis=basis, dense=True).predict(S)
        assert np.abs(system.reweighted(mu)(S) - direct).max() <= 1e-8 * np.abs(direct).max()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_observation_operator_equals_elimination(problem, rng, k):
    """``H_q S`` (formed once) equals the fit with the unseen components eliminated."""
    pts, idx = problem
    basis = random_bases(rng, len(idx), k)
    if k > 1:
        basis[::3, :, k - 1] = 0.0  # padding: mixed numbers of observed directions
    system = SparseDeformableModel(pts).system(idx, basis=basis)
    assert system.Hq is not None
    S = rng.normal(size=(system.q, 4))
    fast = system.predict(S)
    Hq, system.Hq = system.Hq, None
    slow = system.predict(S)
    system.Hq = Hq
    assert np.abs(fast - slow).max() <= 1e-10 * np.abs(slow).max()
    assert np.abs(Hq - Hq.T).max() <= 1e-12


def test_dense_and_solve_paths_agree(problem, rng):
    pts, idx = problem
    sdm = SparseDeformableModel(pts)
    targets = affine_map(pts[idx]) + rng.normal(0, 0.05, (len(idx), 3))
    # the dense path rebalances the ADMM penalty, the solve path cannot: same optimum
    fits = [
        sdm.fit(idx, targets, method="l1", system=sdm.system(idx, dense=d), tol=1e-12)
        for d in (True, False)
    ]
    assert fits[0].n_iter < fits[1].n_iter
    assert np.abs(fits[0].positions - fits[1].positions).max() < 1e-9


def test_one_observed_direction_per_point(rng):
    """Tag-line points: one direction each (padding column zero)."""
    pts = shell_points(rng, 500)
    idx = rng.choice(len(pts), 200, replace=False)
    basis = random_bases(rng, 200, 2)
    basis[::2, :, 1] = 0.0
    fit = SparseDeformableModel(pts).fit(idx, affine_map(pts[idx]), method="ldm", basis=basis)
    assert np.abs(fit.positions - affine_map(pts)).max() < 1e-7
    assert np.all(fit.outliers[::2, 1] == 0)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        ({"lam": 0.0}, ParameterError, "lam"),
        ({"lam": -1.0}, ParameterError, "lam"),
        ({"gamma": -0.1}, ParameterError, "gamma"),
        ({"method": "l3"}, ParameterError, "method"),
        ({"basis": np.ones((120, 3, 2))}, InputError, "orthonormal"),
        ({"basis": np.ones((5, 3, 2))}, InputError, "basis"),
    ],
)
def test_bad_parameters(problem, kwargs, error, match):
    pts, idx = problem
    with pytest.raises(error, match=match):
        SparseDeformableModel(pts).fit(idx, pts[idx], **kwargs)


def test_bad_inputs(problem):
    pts, idx = problem
    sdm = SparseDeformableModel(pts)
    bad = pts[idx].copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="targets"):
        sdm.fit(idx, bad)
    with pytest.raises(InputError, match="targets"):
        sdm.fit(idx, pts[idx][:, :2])
    with pytest.raises(InputError, match="out of range"):
        sdm.fit(np.r_[idx[:-1], len(pts)], pts[idx])
    with pytest.raises(InputError, match="repeated"):
        sdm.fit(np.r_[idx[:-1], idx[0]], pts[idx])
    nan_pts = pts.copy()
    nan_pts[0] = np.inf
    with pytest.raises(InputError, match="NaN or inf"):
        SparseDeformableModel(nan_pts)


def test_coplanar_controls_are_unobservable(problem):
    pts, _ = problem
    idx = np.flatnonzero(np.abs(pts[:, 2] - 2.5) < 1e9)[:3]  # three points: never enough
    with pytest.raises(ObservabilityError, match="affinely independent"):
        SparseDeformableModel(pts).fit(idx, pts[idx])
    flat = pts.copy()
    flat[:10, 2] = 0.0
    with pytest.raises(ObservabilityError):
        SparseDeformableModel(flat).fit(np.arange(10), flat[:10])


def test_disconnected_graph():
    a = np.random.default_rng(1).uniform(0, 1, (50, 3))
    with pytest.raises(GraphError, match="disconnected"):
        SparseDeformableModel(np.vstack([a, a + 100.0]), neighbors=5)


# --------------------------------------------------------------------------- missing data


@pytest.mark.parametrize("method", METHODS)
def test_missing_observations_equal_dropping_them(rng, method):
    """A target marked invalid has no influence: same answer as without that point."""
    pts = shell_points(rng, 500)
    idx = rng.choice(len(pts), 100, replace=False)
    targets = affine_map(pts[idx]) + rng.normal(0, 0.03, (100, 3))
    targets[:5] += 1.0
    valid = np.ones(100, bool)
    valid[10:20] = False
    targets[10:20] = np.nan
    sdm = SparseDeformableModel(pts)
    a = sdm.fit(idx, targets, method=method, valid=valid, tol=1e-10)
    b = sdm.fit(idx[valid], targets[valid], method=method, tol=1e-10)
    # the same position tolerance as against the convex solver (acceptance 2)
    assert np.abs(a.positions - b.positions).max() < 1e-4
    assert np.isclose(a.energy[-1], b.energy[-1], rtol=1e-6)


@pytest.mark.parametrize("partial", [False, True])
def test_ldm_fills_missing_observations_exactly(rng, partial):
    """The direct fill-in of missing entries equals the iterative one (no dense responses)."""
    pts = shell_points(rng, 500)
    idx = rng.choice(len(pts), 100, replace=False)
    targets = np.stack([affine_map(pts[idx]) * s for s in (1.0, 1.04)])
    valid = rng.random((2, 100)) > 0.1
    basis = random_bases(rng, 100, 2) if partial else None
    sdm = SparseDeformableModel(pts)
    fits = [
        sdm.fit(idx, targets, method="ldm", valid=valid, basis=basis, tol=1e-12,
                max_iter=20000, system=sdm.system(idx, basis=basis, dense=d))
        for d in (True, False) if d or not partial  # partial observations need them
    ]
    assert fits[0].n_iter == 1 and fits[0].converged
    if len(fits) == 2:
        assert np.abs(fits[0].positions - fits[1].positions).max() < 1e-6
    # a missing observation has no influence: frame 0 equals the fit without those points
    keep = valid[0]
    b = basis[keep] if partial else None
    dropped = sdm.fit(idx[keep], targets[0, keep], method="ldm", basis=b)
    assert np.abs(fits[0].positions[0] - dropped.positions).max() < 1e-6


def test_axis_aligned_fast_path_equals_general_observations(problem, rng):
    """Full observation (reshape path) equals the same directions given as a basis."""
    pts, idx = problem
    sdm = SparseDeformableModel(pts)
    full = sdm.system(idx, dense=True)
    general = sdm.system(idx, basis=np.tile(np.eye(3), (len(idx), 1, 1)), dense=True)
    S = rng.normal(size=(3 * len(idx), 4))
    assert np.abs(full.predict(S) - general.predict(S)).max() < 1e-12
    assert np.abs(full.displacements(S) - general.displacements(S)).max() < 1e-12


# --------------------------------------------------------------------------- warm start


@pytest.mark.parametrize("method", ["l1l2", "l1"])
def test_start_from_a_nearby_fit_gives_the_same_answer_in_fewer_iterations(rng, method):
    """A fit to slightly moved targets, started from the first fit, reaches the cold answer."""
    pts = shell_points(rng, 800)
    idx = rng.choice(len(pts), 160, replace=False)
    sdm = SparseDeformableModel(pts)
    frames = np.stack([affine_map(pts[idx]) + rng.normal(0, 0.03, (160, 3)) for _ in range(3)])
    frames[:, :16] += rng.normal(0, 1.0, (3, 16, 3))
    valid = rng.random((3, 160)) > 0.2
    system = sdm.system(idx, lam=1.0)
    kw = dict(method=method, valid=valid, system=system)
    first = sdm.fit(idx, frames, **kw)
    moved = frames + rng.normal(0, 0.005, frames.shape)  # a small correction of the targets
    cold = sdm.fit(idx, moved, **kw)
    warm = sdm.fit(idx, moved, start=first, **kw)
    assert warm.converged and cold.converged
    assert abs(warm.energy[-1] - cold.energy[-1]) <= 1e-5 * cold.energy[-1]
    assert np.abs(warm.positions - cold.positions).max() < 1e-3 * sdm.graph.median_distance
    if method == "l1l2":  # ADMM restarts its dual variable: fewer iterations are not assured
        assert len(warm.energy) < 0.8 * len(cold.energy), (len(warm.energy), len(cold.energy))


def test_start_must_be_a_fit_of_the_same_frames(rng, problem):
    pts, idx = problem
    sdm = SparseDeformableModel(pts)
    targets = affine_map(pts[idx])
    system = sdm.system(idx, lam=1.0)
    single = sdm.fit(idx, targets, system=system)
    with pytest.raises(InputError, match="start was fitted to 1 frames"):
        sdm.fit(idx, np.stack([targets, targets]), system=system, start=single)
    with pytest.raises(ParameterError, match="start must be a Fit"):
        sdm.fit(idx, targets, system=system, start=np.zeros((120, 3)))
