"""Tests of the digital phantom: analytic motion, image formation, files, errors."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import SimpleITK as sitk
from scipy.ndimage import binary_erosion

from sdm_logic import cli
from sdm_logic.errors import GeometryError, InputError, OutputError, ParameterError
from sdm_logic.imageio import read_labels, read_stack
from sdm_logic.phantom import (
    LVMotion,
    PhantomParameters,
    activation_curve,
    preview_figure,
    simulate,
    write_phantom,
)
from sdm_logic.phantom.imaging import _envelope_distance

SMALL = PhantomParameters(
    image_size=(72, 72), n_frames=10, supersampling=2, slice_samples=3, n_sa=5
)
INFARCT = replace(PhantomParameters(), infarct=True)


@pytest.fixture(scope="module")
def small() -> object:
    return simulate(SMALL, seed=3)


@pytest.fixture(scope="module")
def clean() -> object:
    """Noise- and blur-free small phantom, for checks of the signal model."""
    return simulate(replace(SMALL, snr=1e9, psf_sigma=0.0), seed=0)


def _points(motion: LVMotion, spacing: float = 0.25) -> np.ndarray:
    return motion.sample_myocardium(spacing)


def _midwall(motion: LVMotion, X: np.ndarray, lo: float, hi: float) -> np.ndarray:
    w, zeta, _ = motion.wall_coordinates(X)
    return (np.abs(w - 0.5) < 0.15) & (zeta > lo) & (zeta < hi)


# ----------------------------------------------------------------- motion
@pytest.mark.parametrize("params", [PhantomParameters(), INFARCT], ids=["normal", "infarct"])
def test_inverse_of_forward_is_identity(params):
    m = LVMotion(params)
    X = _points(m, 0.3)
    X = np.vstack([X, m.epi_surface.points, m.endo_surface.points])
    for f in range(params.n_frames):
        x = m.forward(X, f)
        assert np.max(np.abs(m.inverse(x, f) - X)) < 1e-9
        assert np.max(np.abs(m.forward(m.inverse(x, f), f) - x)) < 1e-9


@pytest.mark.parametrize("params", [PhantomParameters(), INFARCT], ids=["normal", "infarct"])
def test_deformation_gradient_matches_finite_differences(params):
    m = LVMotion(params)
    X = _points(m, 0.5)
    f = 8
    F = m.deformation_gradient(X, f)
    h = 1e-5
    fd = np.stack(
        [(m.forward(X + h * e, f) - m.forward(X - h * e, f)) / (2 * h) for e in np.eye(3)], -1
    )
    assert np.max(np.abs(F - fd)) < 1e-7
    assert np.allclose(m.deformation_gradient(X, 0), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("params", [PhantomParameters(), INFARCT], ids=["normal", "infarct"])
def test_det_F_in_documented_band(params):
    m = LVMotion(params)
    X = _points(m, 0.3)
    s = activation_curve(m.frame_times, params)
    a = m.contractility(X)
    for f in range(params.n_frames):
        J = np.linalg.det(m.deformation_gradient(X, f))
        assert np.all(J >= 1 - params.volume_change - 1e-12) and np.all(J <= 1 + 1e-12)
        assert np.allclose(J, 1 - s[f] * params.volume_change * a, atol=1e-10)


def test_peak_strains_and_twist_in_published_mouse_ranges():
    p = PhantomParameters()
    m = LVMotion(p)
    X = _points(m, 0.2)
    es = int(round(p.systole_fraction * p.n_frames))
    E = m.strain(X[_midwall(m, X, 0.35, 0.65)], es).mean(0)
    assert 0.30 <= E[0] <= 0.40, E
    assert -0.18 <= E[1] <= -0.13, E
    assert -0.15 <= E[2] <= -0.10, E
    # twist: mid-wall rotation at the apical minus the basal SA slice level, viewed from the apex
    q0, q1 = m.to_local(X), m.to_local(m.forward(X, es))
    rot = -np.rad2deg(
        np.angle(np.exp(1j * (np.arctan2(q1[:, 1], q1[:, 0]) - np.arctan2(q0[:, 1], q0[:, 0]))))
    )
    z_ap = (m.z_base - p.sa_base_offset - (p.n_sa - 1) * p.sa_spacing - m.z_apex) / 6.0
    z_ba = (m.z_base - p.sa_base_offset - m.z_apex) / 6.0
    twist = (
        rot[_midwall(m, X, z_ap - 0.05, z_ap + 0.05)].mean()
        - rot[_midwall(m, X, z_ba - 0.05, z_ba + 0.05)].mean()
    )
    assert 10 <= twist <= 15
    # the strain is zero at ED and returns to zero after relaxation
    assert np.allclose(m.strain(X, 0), 0, atol=1e-12)
    assert np.allclose(m.strain(X, p.n_frames - 1), 0, atol=1e-12)


def test_cardiac_frame_and_strain_convention():
    m = LVMotion(PhantomParameters())
    X = _points(m, 0.6)
    Q = m.cardiac_frame(X)
    assert np.allclose(np.swapaxes(Q, 1, 2) @ Q, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(Q), 1)
    rel = X - m.origin
    assert np.allclose(Q[:, :, 0] @ m.long_axis, 0, atol=1e-12)  # radial perpendicular to axis
    assert np.all(np.einsum("ni,ni->n", Q[:, :, 0], rel) > 0)  # outward
    assert np.allclose(Q[:, :, 2], m.long_axis)
    F = m.deformation_gradient(X, 8)
    E = 0.5 * (np.swapaxes(F, 1, 2) @ F - np.eye(3))
    Ecyl = m.strain(X, 8)
    # Err/Ecc/Ell are normal strains along the frame vectors: (|F e|^2 - 1) / 2
    for k in range(3):
        e = Q[:, :, k]
        assert np.allclose(Ecyl[:, k], 0.5 * (np.sum((F @ e[..., None])[..., 0] ** 2, 1) - 1))
    assert np.allclose(Ecyl[:, 0] + Ecyl[:, 1] + Ecyl[:, 2], np.trace(E, axis1=1, axis2=2))


def test_ed_geometry_is_mouse_sized_and_surfaces_bound_the_wall():
    p = PhantomParameters()
    m = LVMotion(p)
    assert np.isclose(np.linalg.norm(m.base_center - m.apex), 6.0)
    assert np.isclose(np.linalg.norm(m.long_axis), 1) and np.allclose(
        (m.base_center - m.apex) / 6.0, m.long_axis
    )
    X = _points(m, 0.25)
    r = np.linalg.norm((X - m.origin) - np.outer((X - m.origin) @ m.long_axis, m.long_axis), axis=1)
    assert 2.6 < r.max() <= 2.75  # outer SA diameter 5.5 mm
    epi, endo = m.epi_surface, m.endo_surface
    assert epi.n_cells > 1000 and endo.is_all_triangles
    w_epi, _, _ = m.wall_coordinates(epi.points)
    w_endo, _, _ = m.wall_coordinates(endo.points)
    assert np.allclose(w_epi, 1) and np.allclose(w_endo, 0, atol=1e-12)
    # the beating heart never moves more than the dynamic band outside the ED epicardium
    assert all(
        np.max(_envelope_distance(m, m.forward(epi.points, f))) <= 1e-9 for f in range(p.n_frames)
    )


def test_infarct_territory_loses_contraction_with_smooth_border():
    m_n, m_i = LVMotion(PhantomParameters()), LVMotion(INFARCT)
    X = _points(m_n, 0.2)
    assert np.all(m_n.contractility(X) == 1)
    a = m_i.contractility(X)
    _, zeta, ang = m_i.wall_coordinates(X)
    core = (np.abs(ang - 60) < 25) & (zeta > 0.3) & (zeta < 0.55)
    remote = (np.abs(ang - 240) < 40) & (zeta > 0.3) & (zeta < 0.55)
    assert np.allclose(a[core], 0) and np.allclose(a[remote], 1)
    assert np.any((a > 0.2) & (a < 0.8))  # smooth border zone
    mid = _midwall(m_i, X, 0, 1)
    Ecc_i = m_i.strain(X, 8)[:, 1]
    Ecc_n = m_n.strain(X, 8)[:, 1]
    assert Ecc_i[core & mid].mean() > -0.03  # no active shortening left
    assert Ecc_n[core & mid].mean() < -0.13
    assert abs(Ecc_i[remote & mid].mean() - Ecc_n[remote & mid].mean()) < 0.02


# ------------------------------------------------------------------ images
def test_study_layout_orientation_and_labels(small):
    st = small.study
    p = SMALL
    assert [pl.name for pl in st.planes] == [f"SA{k}" for k in range(p.n_sa)] + ["LA1", "LA2"]
    m = small.motion
    z = [(pl.geometry.origin - m.apex) @ m.long_axis for pl in st.sa_planes]
    assert np.all(np.diff(z) < 0)  # base to apex
    for pl in st.planes:
        d = pl.geometry.direction
        assert np.isclose(np.linalg.det(d), 1) and np.max(np.abs(d)) < 0.95  # oblique
        assert pl.labels.shape == p.image_size and {2, 3} <= set(np.unique(pl.labels))
        if pl.kind == "SA":
            assert np.allclose(pl.geometry.normal, -m.long_axis)
        else:
            assert abs(pl.geometry.normal @ m.long_axis) < 1e-12
            assert abs(pl.geometry.distance(m.apex)) < 1e-9
    n1, n2 = (pl.geometry.normal for pl in st.la_planes)
    assert np.isclose(np.rad2deg(np.arccos(n1 @ n2)), p.la_angle_deg)
    assert st.rv_insertion.shape == (3,) and np.isclose(
        m.wall_coordinates(st.rv_insertion[None])[0][0], 1
    )
    assert st.frame_times.shape == (p.n_frames,) and np.isclose(st.frame_times[1], 0.012)


def test_tags_carried_by_myocardium_fade_and_wash_out(clean):
    pl = clean.study.planes[2]
    myo, blood = binary_erosion(pl.labels == 2), pl.labels == 3
    jj, ii = np.nonzero(myo)
    X = pl.geometry.index_to_physical(np.stack([ii, jj], 1).astype(float))
    g = clean.tags[2].magnetisation(X)
    last = clean.study.n_frames - 1
    corr = [np.corrcoef(pl.images[f][myo], g)[0, 1] for f in (0, last)]
    assert corr[0] > 0.9 and corr[1] > 0.9  # the motion has relaxed: same tags, faded
    depth = [np.std(pl.images[f][myo]) for f in (0, last)]
    fade = np.exp(-clean.study.frame_times[last] / SMALL.tag_fading)
    assert 0.2 < fade and np.isclose(depth[1] / depth[0], fade, rtol=0.1)
    es = clean.es_frame
    assert np.corrcoef(pl.images[es][myo], g)[0, 1] < corr[0] - 0.4  # deformed at ES
    r = np.hypot(*(np.mgrid[0:72, 0:72] - 35.5)) * SMALL.pixel_spacing
    inner = blood & (r < 0.8)
    assert inner.sum() > 100
    assert pl.images[es][inner].std() < 0.01 < 0.1 < pl.images[0][inner].std()  # washed out


def test_chest_wall_is_static(clean):
    pl = clean.study.planes[1]
    g = pl.geometry
    jj, ii = np.mgrid[0:72, 0:72]
    c = g.index_to_physical(np.stack([ii, jj], -1).astype(float))
    far = _envelope_distance(clean.motion, c) > SMALL.chest_gap + 0.4
    ratio = (SMALL.chest_signal - pl.images[:, far]) / (
        SMALL.chest_signal - pl.images[0, far] + 1e-3
    )
    fades = np.exp(-clean.study.frame_times / SMALL.tag_fading)
    sel = pl.images[0, far] < 0.5 * SMALL.chest_signal  # on the tag lines
    assert sel.sum() > 50
    assert np.allclose(ratio[:, sel], fades[:, None], rtol=0.05)


def test_noise_is_rician_and_seeded(small):
    one = replace(SMALL, n_sa=1)
    again = simulate(one, seed=3)
    assert np.array_equal(again.study.planes[0].images, small.study.planes[0].images)
    other = simulate(one, seed=4)
    assert not np.array_equal(other.study.planes[0].images, small.study.planes[0].images)
    noise_free = simulate(replace(one, snr=1e9), seed=3).study.planes[0].images
    diff = small.study.planes[0].images - noise_free
    bright = noise_free > 8 / SMALL.snr  # Rician ~ Gaussian at high signal
    assert np.isclose(diff[bright].std(), 1 / SMALL.snr, rtol=0.05)
    dark = noise_free < 0.01  # Rician floor: mean sigma * sqrt(pi / 2)
    assert dark.sum() > 200
    assert np.isclose(diff[dark].mean(), np.sqrt(np.pi / 2) / SMALL.snr, rtol=0.15)


def test_apparent_inplane_motion(small):
    m = small.motion
    for k in (1, len(small.study.planes) - 1):
        pl = small.study.planes[k]
        jj, ii = np.nonzero(pl.labels == 2)
        ij = np.stack([ii, jj], 1).astype(float)
        assert np.allclose(small.apparent_inplane(k, ij, 0), ij, atol=1e-9)
        a = small.apparent_inplane(k, ij, small.es_frame)
        ok = np.isfinite(a[:, 0])
        assert ok.mean() > 0.9
        Xr = m.inverse(pl.geometry.index_to_physical(a[ok]), small.es_frame)
        X0 = pl.geometry.index_to_physical(ij[ok])
        assert np.max(np.abs(small.tag_phase(k, Xr) - small.tag_phase(k, X0))) < 1e-8
        assert np.all(m.inside_myocardium(Xr))
        # close to, but not equal to, the in-plane projection of the material point
        proj = pl.geometry.physical_to_index(m.forward(X0, small.es_frame))
        d = np.linalg.norm(proj - a[ok], axis=1) * SMALL.pixel_spacing
        assert d.max() < 0.3 and d.max() > 1e-4
    assert np.all(np.isnan(small.apparent_inplane(0, np.array([[0.0, 0.0]]), 3)))


def test_progress_callback_counts_every_image():
    calls = []
    simulate(replace(SMALL, n_sa=1, n_frames=2), progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (6, 6) and len(calls) == 6


# -------------------------------------------------------------------- files
def _sitk_points(img: sitk.Image, ijk: np.ndarray) -> np.ndarray:
    """Physical points of indices ``(N, 3)`` (x, y, slice) from SimpleITK's image geometry."""
    D = np.array(img.GetDirection()).reshape(3, 3)
    pts = np.array(img.GetOrigin()) + (ijk * np.array(img.GetSpacing())) @ D.T
    for v, q in zip(ijk[:: max(len(ijk) // 5, 1)], pts[:: max(len(ijk) // 5, 1)], strict=True):
        assert np.allclose(img.TransformContinuousIndexToPhysicalPoint(tuple(map(float, v))), q)
    return pts


def test_files_round_trip_and_match_analytic_geometry(small, tmp_path):
    paths = write_phantom(small, tmp_path / "ph")
    assert {"sa", "la1", "la2", "sa_labels", "ground_truth", "parameters"} <= set(paths)
    planes, ft = read_stack(paths["sa"], kind="SA")
    read_labels(paths["sa_labels"], planes)
    assert np.allclose(ft, small.study.frame_times, atol=1e-6)
    for a, b in zip(planes, small.study.sa_planes, strict=True):
        assert np.array_equal(a.images, b.images) and np.array_equal(a.labels, b.labels)
        assert np.allclose(a.geometry.origin, b.geometry.origin, atol=1e-5)
        assert np.allclose(a.geometry.direction, b.geometry.direction, atol=1e-6)
    la, _ = read_stack(paths["la2"], kind="LA", name="LA2")
    read_labels(paths["la2_labels"], la)
    assert np.array_equal(la[0].labels, small.study.planes[-1].labels)
    # physical positions of the labelled pixels straight from SimpleITK
    img = sitk.ReadImage(str(paths["sa_labels"]))
    lab = sitk.GetArrayFromImage(img)
    m = small.motion
    # every pixel centre is labelled as the analytic geometry says, so the label boundary is
    # within half a pixel of the analytic wall boundary along every image row and column
    pts = _sitk_points(img, np.argwhere(np.ones_like(lab, bool))[:, ::-1])
    expect = np.where(m.inside_myocardium(pts), 2, np.where(m.inside_cavity(pts), 3, 0))
    bad = expect != lab.ravel()  # only centres within float32 rounding of the wall surfaces
    w, _, _ = m.wall_coordinates(pts[bad])
    z = m.to_local(pts[bad])[:, 2] - m.z_base
    assert np.all(np.minimum.reduce([abs(w), abs(w - 1), abs(z)]) < 1e-5)
    assert bad.sum() <= 5 and (lab == 2).sum() > 1000
    gt = np.load(paths["ground_truth"])
    n = gt["points"].shape[0]
    assert gt["positions"].shape == (SMALL.n_frames, n, 3) and gt["strain"].shape[2] == 6
    assert np.allclose(gt["positions"][0], gt["points"])
    info = json.loads(paths["parameters"].read_text())
    assert PhantomParameters.from_dict(info["parameters"]) == SMALL and info["seed"] == 3
    with pytest.raises(OutputError, match="not empty"):
        write_phantom(small, tmp_path / "ph")


def test_preview_and_cli(small, tmp_path, monkeypatch):
    png = preview_figure(small, tmp_path / "p.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import sdm_logic.phantom as phantom_pkg

    real = phantom_pkg.simulate
    monkeypatch.setattr(
        phantom_pkg,
        "simulate",
        lambda seed, progress: real(replace(SMALL, n_sa=2, n_frames=4), seed=seed),
    )
    out = tmp_path / "cli"
    assert cli.main(["phantom", "--out", str(out), "--preview", "--seed", "5"]) == 0
    assert (out / "preview.png").exists() and (out / "sa.nii.gz").exists()
    assert cli.main(["phantom", "--out", str(out)]) == 2  # not empty: refused before simulating


# ------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"snr": -3.0}, ParameterError, "snr"),
        ({"tag_spacing": 0.15}, ParameterError, "below 2 pixels"),
        ({"n_sa": 12}, GeometryError, "outside the heart"),
        ({"sa_base_offset": 7.0}, GeometryError, "outside the heart"),
        ({"image_size": (40, 40)}, GeometryError, "field of view"),
        ({"n_frames": 1}, ParameterError, "n_frames"),
        ({"wall_thickness": 3.0}, ParameterError, "wall_thickness"),
        ({"infarct_lower": 0.02}, ParameterError, "apex"),
        ({"systole_fraction": 0.95}, ParameterError, "systole_fraction"),
        ({"cycle_length": float("nan")}, ParameterError, "finite"),
    ],
)
def test_bad_parameters_raise_clear_errors(kwargs, error, match):
    with pytest.raises(error, match=match):
        PhantomParameters(**kwargs)


def test_bad_frame_and_plane_index(small):
    with pytest.raises(InputError, match="frame"):
        small.motion.forward(np.zeros((1, 3)), SMALL.n_frames)
    with pytest.raises(InputError, match="plane_index"):
        small.tag_phase(99, np.zeros((1, 3)))
