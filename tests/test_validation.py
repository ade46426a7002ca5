"""Tests of the synthetic validation (Sec. 3.1, Fig. 2): data, fast path, findings, outputs."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sdm_logic import OutputError, ParameterError, SparseDeformableModel
from sdm_logic.cli import main
from sdm_logic.validation import (
    LVShape,
    Perturbation,
    ValidationSettings,
    random_motions,
    run_validation,
    synthetic_lv,
    write_validation,
)
from sdm_logic.validation.fast import fista_l1l2
from sdm_logic.validation.synthetic import _draw

FINDINGS_SAMPLES = 20
FINDINGS_SEED = 7


# --------------------------------------------------------------------------- synthetic data


def test_synthetic_lv_fills_the_wall_evenly():
    s = LVShape()
    lv = synthetic_lv(s)
    rho = np.hypot(lv.points[:, 0], lv.points[:, 1])
    z = lv.points[:, 2]
    assert np.all((rho / s.epi_radius) ** 2 + (z / s.epi_length) ** 2 <= 1 + 1e-9)
    assert np.all((rho / s.endo_radius) ** 2 + (z / s.endo_length) ** 2 >= 1 - 1e-9)
    assert z.max() == 0 and z.min() > -s.epi_length
    np.testing.assert_allclose(np.diff(lv.slice_z), -s.spacing)
    nearest = cKDTree(lv.points).query(lv.points, k=2)[0][:, 1]
    lo, hi = np.percentile(nearest, [5, 95])
    assert 0.7 * s.spacing < lo and hi < 1.2 * s.spacing


def test_control_points_are_whole_sa_slices_at_equal_intervals():
    lv = synthetic_lv()
    n_slices = len(lv.slice_z)
    assert len(lv.control_slices) == round(0.2 * n_slices)
    assert np.all(np.diff(lv.control_slices) == 5)
    np.testing.assert_array_equal(
        lv.control_idx, np.flatnonzero(np.isin(lv.slice_of, lv.control_slices))
    )
    assert len(lv.control_idx) + len(lv.evaluation_idx) == len(lv.points)
    assert not np.intersect1d(lv.control_idx, lv.evaluation_idx).size


def test_bad_shape_is_refused():
    with pytest.raises(ParameterError, match="spacing"):
        synthetic_lv(LVShape(spacing=2.0))
    with pytest.raises(ParameterError, match="endo_radius"):
        synthetic_lv(LVShape(endo_radius=3.0))


def _still(**kw) -> Perturbation:
    base = dict(radial_scale=(1, 1), long_scale=(1, 1), twist_deg=0, rotation_deg=0, translation=0)
    return Perturbation(**{**base, **kw})


def test_twist_rotates_each_slice_by_an_angle_linear_in_height():
    pts = synthetic_lv().points
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 1e-9]  # angles need a radius
    X = random_motions(pts, 5, length=6.0, perturbation=_still(twist_deg=30), seed=3)
    rho = np.broadcast_to(np.hypot(pts[:, 0], pts[:, 1]), X.shape[:2])
    np.testing.assert_allclose(X[..., 2], np.broadcast_to(pts[:, 2], X.shape[:2]), atol=1e-12)
    np.testing.assert_allclose(np.hypot(X[..., 0], X[..., 1]), rho)
    dtheta = np.angle((X[..., 0] + 1j * X[..., 1]) / (pts[:, 0] + 1j * pts[:, 1]))
    tau = dtheta[:, np.argmin(pts[:, 2])] / pts[:, 2].min()
    np.testing.assert_allclose(dtheta, tau[:, None] * pts[:, 2], atol=1e-9)
    assert np.all(np.abs(np.rad2deg(tau) * 6.0) <= 30) and np.ptp(tau) > 0


def test_scaling_and_rigid_parts():
    pts = synthetic_lv().points
    X = random_motions(
        pts,
        4,
        length=6.0,
        perturbation=_still(radial_scale=(0.8, 0.9), long_scale=(0.85, 0.95)),
        seed=1,
    )
    sr = X[:, :, 0] / np.where(pts[:, 0] == 0, np.nan, pts[:, 0])
    sr = np.nanmedian(sr, axis=1)
    np.testing.assert_allclose(X[..., :2], sr[:, None, None] * pts[:, :2], atol=1e-12)
    assert np.all((sr >= 0.8) & (sr <= 0.9))
    rigid = random_motions(
        pts, 3, length=6.0, perturbation=_still(rotation_deg=15, translation=0.5), seed=2
    )
    d0 = np.linalg.norm(pts[:50, None] - pts[None, :50], axis=2)
    for Xs in rigid:
        np.testing.assert_allclose(
            np.linalg.norm(Xs[:50, None] - Xs[None, :50], axis=2), d0, atol=1e-12
        )
    again = random_motions(
        pts, 3, length=6.0, perturbation=_still(rotation_deg=15, translation=0.5), seed=2
    )
    np.testing.assert_array_equal(rigid, again)


def test_noise_and_nested_gross_errors():
    lv = synthetic_lv()
    d, sigma = 0.4, 0.05
    draws = _draw(lv, 40, 12, d, Perturbation(), np.random.SeedSequence(1))
    clean = draws.truth[:, lv.control_idx]
    diff7 = draws.targets(lv.control_idx, sigma, 7) - clean
    diff3 = draws.targets(lv.control_idx, sigma, 3) - clean
    big7 = np.linalg.norm(diff7, axis=2) > 1.0
    big3 = np.linalg.norm(diff3, axis=2) > 1.0
    assert np.all(big7.sum(axis=1) == 7) and np.all(big3.sum(axis=1) == 3)
    assert np.all(big7[big3])  # the 3 outliers are among the 7
    jumps = np.linalg.norm(diff7[big7], axis=1)
    assert jumps.min() > 5 * d - 0.3 and jumps.max() < 10 * d + 0.3
    assert abs(diff7[~big7].std() / sigma - 1) < 0.02
    np.testing.assert_allclose(draws.targets(lv.control_idx, 0.0, 0), clean)


# --------------------------------------------------------------------------- fast path


@pytest.fixture(scope="module")
def small():
    lv = synthetic_lv(LVShape(spacing=0.5))
    sdm = SparseDeformableModel(lv.points)
    system = sdm.system(lv.control_idx)
    d = sdm.graph.median_distance
    draws = _draw(lv, 6, 8, d, Perturbation(), np.random.SeedSequence(5))
    return lv, sdm, system, draws.targets(lv.control_idx, 0.1 * d, 8)


@pytest.mark.parametrize("factor", [0.03, 0.3, 3.0, 30.0], ids=lambda f: f"gamma_x{f}")
def test_fista_reaches_the_minimizer_of_fit(small, factor):
    """Same positions and Eq. 5 objective as the solver's alternation run to 1e-10."""
    lv, sdm, system, targets = small
    gamma = factor * sdm.default_gamma()
    pos, out, _, converged = fista_l1l2(
        system, sdm.points, targets, gamma, tol=1e-7, max_iter=20000
    )
    ref = sdm.fit(
        lv.control_idx,
        targets,
        method="l1l2",
        gamma=gamma,
        system=system,
        tol=1e-10,
        max_iter=100000,
    )
    assert converged and ref.converged
    np.testing.assert_allclose(pos, ref.positions, rtol=0, atol=2e-4)

    def objective(e):
        Y = (targets - sdm.points[lv.control_idx]).transpose(1, 2, 0).reshape(-1, len(targets))
        S = Y + e.transpose(1, 2, 0).reshape(Y.shape)
        return float(
            (system.quadratic_min(S, system.predict(S)) + gamma * np.abs(S - Y).sum(0)).sum()
        )

    assert objective(out) == pytest.approx(objective(ref.outliers), rel=1e-8)


@pytest.mark.parametrize("factor", [0.2, 1.0, 20.0], ids=lambda f: f"lam_x{f}")
def test_l1_on_the_shared_factorization_solves_eq4(small, factor):
    """Eq. 4 with weight lam on a system factorized at lambda = 1 equals ``fit`` at lam."""
    lv, sdm, system, targets = small
    lam = factor * sdm.default_gamma()
    shared = sdm.fit(
        lv.control_idx, targets, method="l1", lam=lam, system=system, tol=1e-8, max_iter=100000
    )
    pos, converged = shared.positions, shared.converged
    ref = sdm.fit(lv.control_idx, targets, method="l1", lam=lam, tol=1e-8, max_iter=100000)
    assert converged and ref.converged and system.lam == 1.0
    np.testing.assert_allclose(pos, ref.positions, rtol=0, atol=1e-4)


# --------------------------------------------------------------------------- findings of Fig. 2


@pytest.fixture(scope="module")
def result():
    return run_validation(
        ValidationSettings(samples=FINDINGS_SAMPLES, seed=FINDINGS_SEED), progress=False
    )


def test_default_noise_is_the_default_gamma(result):
    assert result.default_sigma == pytest.approx(result.default_gamma)
    assert result.default_gamma == pytest.approx(0.1 * result.neighbor_distance)
    assert result.summary()["all_converged"]


def test_a_error_vs_gamma(result):
    """High at gamma -> 0, sharp drop, minimum near the noise level, LDM plateau."""
    a = result.experiments["gamma"]
    err = a.stats("l1l2")["mean"]
    ldm, l1 = a.stats("ldm")["mean"][0], a.stats("l1")["mean"][0]
    i = int(np.argmin(err))
    assert err[0] > 2 * err[i] and err[0] > l1  # high as gamma -> 0
    assert np.all(np.diff(err[: i + 1]) < 0) and a.values[i] <= 100 * a.values[0]  # sharp drop
    assert result.default_sigma / 5 <= a.values[i] <= 5 * result.default_sigma
    assert np.all(np.diff(err[i:]) > -1e-6) and err[-1] == pytest.approx(ldm, rel=1e-6)
    assert err[i] < l1 < ldm


def test_default_gamma_within_2x_of_the_minimum(result):
    g = result.summary()["gamma"]
    assert g["default_to_minimum_error_ratio"] <= 2.0
    assert 0.5 <= g["interpolated_minimum_to_default_gamma_ratio"] <= 2.0


def test_b_error_vs_noise(result):
    b = result.experiments["noise"]
    mean = {m: b.stats(m)["mean"] for m in ("ldm", "l1", "l1l2")}
    assert np.all(mean["ldm"] > np.maximum(mean["l1"], mean["l1l2"]))
    moderate = b.values >= result.default_sigma
    assert np.all(mean["l1l2"][moderate] < mean["l1"][moderate])
    assert np.all(np.diff(mean["l1"]) > 0) and np.all(np.diff(mean["l1l2"]) > 0)


def test_b_l1_best_at_lowest_noise(result):
    b = result.experiments["noise"]
    assert b.values[0] == 0 and result.l1_lam == pytest.approx(result.default_gamma)
    mean = {m: b.stats(m)["mean"][0] for m in ("ldm", "l1", "l1l2")}
    assert mean["l1"] < mean["l1l2"] < mean["ldm"]


def test_errors_scale_with_the_length_unit():
    """Lengths x 8 give errors x 8 with SDM-L1's weight lam x gamma (a length); a
    fixed weight (1 in every unit) is another SDM-L1 in every unit.  A power of two
    keeps every rounding, hence the k-NN ties among equidistant points, the same."""
    small = dict(
        samples=3,
        seed=5,
        gamma_factors=(0.1, 1.0, 10.0),
        noise_levels=(0.0, 0.1),
        outlier_counts=(0, 5),
    )
    mm = LVShape(spacing=0.5)
    big = LVShape(**{k: 8 * v for k, v in vars(mm).items() if k != "control_fraction"})
    runs = {
        (c, l1_lam): run_validation(
            ValidationSettings(
                **small,
                shape=mm if c == 1 else big,
                perturbation=Perturbation(translation=0.5 * c),
                l1_lam=l1_lam,
            ),
            progress=False,
        )
        for c in (1, 8)
        for l1_lam in (None, 1.0)
    }
    for name, ex in runs[1, None].experiments.items():
        for m, err in ex.errors.items():
            np.testing.assert_allclose(
                runs[8, None].experiments[name].errors[m], 8 * err, rtol=1e-9
            )
    l1 = [runs[c, 1.0].experiments["noise"].errors["l1"] / c for c in (1, 8)]
    assert np.abs(l1[1] / l1[0] - 1).max() > 0.1


def test_c_error_vs_outliers(result):
    c = result.experiments["outliers"]
    fits = result.summary()["outliers"]["linear_fit"]
    for method in ("ldm", "l1", "l1l2"):
        assert fits[method]["slope_mm_per_outlier"] > 0 and fits[method]["r2"] > 0.95
    mean = {m: c.stats(m)["mean"] for m in ("ldm", "l1", "l1l2")}
    some = c.values > 0
    assert np.all(mean["l1l2"][some] < np.minimum(mean["ldm"], mean["l1"])[some])


def test_same_seed_same_numbers():
    small_settings = ValidationSettings(
        samples=3,
        seed=3,
        gamma_factors=(0.1, 1.0, 10.0),
        noise_levels=(0.1,),
        outlier_counts=(0, 5),
        shape=LVShape(spacing=0.5),
    )
    r1 = run_validation(small_settings, progress=False)
    r2 = run_validation(small_settings, progress=False)
    for name in r1.experiments:
        for m in r1.experiments[name].errors:
            np.testing.assert_array_equal(
                r1.experiments[name].errors[m], r2.experiments[name].errors[m]
            )


def test_fast_path_and_tolerance_do_not_change_the_errors():
    """FISTA equals ``fit`` when both converge; tol = 1e-4 stays within 2 um of converged.

    At small gamma Eq. 5 is nearly flat along some directions, so two converged
    solvers agree on the objective (tested above to 1e-8) but on positions only
    to ~1e-5 mm; hence 5e-5 mm on mean errors.
    """
    common = dict(
        samples=4,
        seed=2,
        gamma_factors=(0.01, 0.03, 1.0, 30.0),
        noise_levels=(0.0, 0.2),
        outlier_counts=(10,),
        shape=LVShape(spacing=0.5),
    )
    tight = dict(tol=1e-8, max_iter=100_000)
    fit = run_validation(ValidationSettings(**common, **tight, accelerated=False), progress=False)
    ref = run_validation(ValidationSettings(**common, **tight), progress=False)
    fast = run_validation(ValidationSettings(**common), progress=False)
    for name, ex in ref.experiments.items():
        for m, err in ex.errors.items():
            np.testing.assert_allclose(fit.experiments[name].errors[m], err, rtol=0, atol=5e-5)
            bound = np.where(ex.values[:, None] < 0.02 * ref.default_gamma, 2e-3, 1e-3)
            bound = bound if name == "gamma" else 1e-3
            assert np.all(np.abs(fast.experiments[name].errors[m] - err) <= bound)


def test_bad_settings_are_refused():
    with pytest.raises(ParameterError, match="samples"):
        ValidationSettings(samples=1)
    with pytest.raises(ParameterError, match="seed"):
        ValidationSettings(seed=-1)
    with pytest.raises(ParameterError, match="gamma_factors"):
        ValidationSettings(gamma_factors=(0.5, 2.0))
    with pytest.raises(ParameterError, match="l1_lam"):
        ValidationSettings(l1_lam=0.0)
    with pytest.raises(ParameterError, match="exceed"):
        run_validation(ValidationSettings(samples=2, outlier_counts=(0, 10_000)), progress=False)


# --------------------------------------------------------------------------- outputs and CLI


def test_write_validation(result, tmp_path):
    out = tmp_path / "val"
    paths = write_validation(result, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(paths)
    with open(out / "noise.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["setting", "method", "mean", "std", "median"]
    n_noise = len(result.experiments["noise"].values)
    assert len(rows) == 1 + 3 * n_noise
    b = result.experiments["noise"].stats("l1l2")
    l1l2 = [r for r in rows[1:] if r[1] == "l1l2"]
    np.testing.assert_allclose([float(r[2]) for r in l1l2], b["mean"])
    import matplotlib.image as mpimg

    for name in ("fig2.png", "fig2a_gamma.png", "fig2b_noise.png", "fig2c_outliers.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 400 and img.std() > 0.05
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == FINDINGS_SAMPLES and summary["n_control"] == result.n_control
    with pytest.raises(OutputError, match="not empty"):
        write_validation(result, out)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_cli_validate(result, tmp_path, capsys, monkeypatch):
    """The CLI passes its options on, refuses a non-empty --out before running, honors --force."""
    import sdm_logic.validation as validation

    seen = []

    def fake_run(settings, *, progress):
        seen.append((settings, progress))
        return result

    monkeypatch.setattr(validation, "run_validation", fake_run)
    out = tmp_path / "v"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["validate", "--samples", "7", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err and (out / "keep.txt").exists() and not seen
    assert main(["validate", "--quick", "--seed", "4", "--out", str(out), "--force"]) == 0
    assert "minimum" in capsys.readouterr().out
    settings, progress = seen[0]
    assert (settings.samples, settings.seed, progress) == (50, 4, True)
    assert (out / "summary.json").exists() and not (out / "keep.txt").exists()
    assert main(["validate", "--out", str(tmp_path / "w")]) == 0
    assert seen[1][0].samples == 1000
