"""Tests of the digital phantom: analytic motion, image formation, files, errors."""

from __future__ import annotations

import json
from dataclasses import replace
from types import SimpleNamespace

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
    # physical positions of the labeled pixels straight from SimpleITK
    img = sitk.ReadImage(str(paths["sa_labels"]))
    lab = sitk.GetArrayFromImage(img)
    m = small.motion
    # every pixel center is labeled as the analytic geometry says, so the label boundary is
    # within half a pixel of the analytic wall boundary along every image row and column
    pts = _sitk_points(img, np.argwhere(np.ones_like(lab, bool))[:, ::-1])
    expect = np.where(m.inside_myocardium(pts), 2, np.where(m.inside_cavity(pts), 3, 0))
    bad = expect != lab.ravel()  # only centers within float32 rounding of the wall surfaces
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


# ------------------------------------------------- tag options and protocols
def _fast(**changes) -> PhantomParameters:
    """A clean (noise- and blur-free), point-sampled, short phantom for the tag checks."""
    base = dict(image_size=(96, 96), n_frames=3, supersampling=1, slice_samples=1, n_sa=3,
                snr=1e9, psf_sigma=0.0)
    return PhantomParameters(**{**base, **changes})


def _spectrum_peak(
    img: np.ndarray, angle_deg: float, period_px: float
) -> tuple[float, float, float]:
    """Angle (deg mod 180), period (px) and power of the strongest spectral peak near a wave vector.

    The peak of ``|sum w img exp(-2 pi i k.x)|`` (Hann window ``w``, ``x = (i, j)``)
    is searched on a fine polar grid within 10 degrees and 10 % of frequency around
    ``(cos a, sin a) / period_px``, then refined by Nelder-Mead.
    """
    from scipy.optimize import minimize

    rows, cols = img.shape
    w = np.outer(np.hanning(rows), np.hanning(cols))
    a = (img - np.average(img, weights=w)) * w
    jj, ii = np.mgrid[0:rows, 0:cols]

    def power(k):
        return abs(np.sum(a * np.exp(-2j * np.pi * (k[0] * ii + k[1] * jj)))) ** 2

    grid = [(np.deg2rad(angle_deg + da), (1 + df) / period_px)
            for da in np.linspace(-10, 10, 41) for df in np.linspace(-0.1, 0.1, 11)]
    ks = [r * np.array([np.cos(t), np.sin(t)]) for t, r in grid]
    k0 = max(ks, key=power)
    k = minimize(lambda k: -power(k), k0, method="Nelder-Mead",
                 options={"xatol": 1e-7, "fatol": 1e-9}).x
    return float(np.rad2deg(np.arctan2(k[1], k[0])) % 180), 1 / np.hypot(*k), power(k)


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 90) % 180 - 90)


def test_explicit_default_tag_options_reproduce_the_default_images():
    p = replace(SMALL, n_sa=1, n_frames=3, tag_angle_deg=13.0)
    explicit = replace(p, la_angles_deg=(0.0, p.la_angle_deg), sa_tag_angle_deg=13.0,
                       la_tag_angle_deg=13.0, sa_tags="grid", la_tags="grid")
    a, b = simulate(p, seed=1), simulate(explicit, seed=1)
    for pa, pb in zip(a.study.planes, b.study.planes, strict=True):
        assert np.array_equal(pa.images, pb.images) and np.array_equal(pa.labels, pb.labels)


@pytest.mark.parametrize("model", ["raised_cosine", "spamm"])
def test_per_plane_tag_angles_measured_from_the_ed_spectrum(model):
    p = _fast(n_sa=1, la_angles_deg=(0.0,), sa_tag_angle_deg=20.0, la_tag_angle_deg=-33.0,
              tag_model=model)
    ph = simulate(p, seed=0)
    period = p.tag_spacing / p.pixel_spacing
    for k, (plane, want) in enumerate(zip(ph.study.planes, (20.0, -33.0), strict=True)):
        assert np.allclose(ph.tag_angles_deg(k), np.array([want, want + 90]) % 180)
        img = plane.images[0]
        for a in (want, want + 90):
            got, got_period, _ = _spectrum_peak(img, a, period)
            assert _angle_error(got, a) < 1.0, (plane.name, a, got)
            assert abs(got_period / period - 1) < 0.01, (plane.name, a, got_period)


def test_unequal_grid_spacings_measured_from_the_ed_spectrum():
    p = _fast(n_sa=1, la_angles_deg=(0.0,), tag_angle_deg=35.0, second_tag_spacing=1.1,
              tag_model="spamm")
    ph = simulate(p, seed=0)
    img = ph.study.planes[0].images[0]
    for a, period in ((35.0, 7.0), (125.0, 11.0)):
        got, got_period, _ = _spectrum_peak(img, a, period)
        assert _angle_error(got, a) < 1.0 and abs(got_period / period - 1) < 0.01, (a, got_period)
    ij = ph.tag_intersections(0, mask=np.ones((96, 96), bool))
    phase = ph.tag_phase(0, ph.study.planes[0].geometry.index_to_physical(ij)) / (2 * np.pi)
    assert len(ij) > 50 and np.allclose(phase, np.round(phase), atol=1e-9)
    assert np.allclose(ph.ground_truth(ph.motion.apex[None])["tag_spacings"], [0.7, 1.1])
    with pytest.raises(ParameterError, match="second_tag_spacing"):
        _fast(second_tag_spacing=0.1)


def test_stripe_planes_have_one_tag_direction():
    p = _fast(n_sa=1, la_angles_deg=(30.0, 100.0), sa_tags="stripe", la_tags="stripe",
              sa_tag_angle_deg=25.0, la_tag_angle_deg=10.0, tag_model="spamm")
    ph = simulate(p, seed=0)
    period = p.tag_spacing / p.pixel_spacing
    assert [t.n_sets for t in ph.tags] == [1, 1, 1]
    for k, (plane, tag) in enumerate(zip(ph.study.planes, ph.tags, strict=True)):
        if plane.kind == "LA":  # wave vector = the long axis: image j runs base -> apex
            assert np.allclose(np.abs(tag.directions[0] @ ph.motion.long_axis), 1)
        want = 25.0 if plane.kind == "SA" else 90.0
        assert np.allclose(ph.tag_angles_deg(k), [want])
        got, _, strong = _spectrum_peak(plane.images[0], want, period)
        _, _, across = _spectrum_peak(plane.images[0], want + 90, period)
        assert _angle_error(got, want) < 1.0 and across < 1e-2 * strong, (plane.name, got)
    with pytest.raises(InputError, match="stripe"):
        ph.tag_intersections(0)
    assert np.all(np.isnan(ph.ground_truth(ph.motion.apex[None])["tag_directions"][:, 1]))


def test_spamm_intensities_follow_the_formula():
    p = _fast(n_sa=3, la_angles_deg=(40.0,), sa_tag_angle_deg=25.0, la_tags="stripe",
              tag_model="spamm", n_frames=8, tag_delay=0.003)
    ph, m = simulate(p, seed=0), LVMotion(p)
    s, c = p.tag_spacing, np.asarray(p.heart_center)
    t = ph.study.frame_times + 0.003  # since the tagging pulses
    assert t[0] > 0 and ph.study.frame_times[0] == 0  # the ED frame stays at time 0

    def h(plane, X):  # independent of TagPattern: distance along the requested tag normals
        i, j = plane.geometry.basis.T
        a = np.deg2rad(25.0)
        normals = ([np.cos(a) * i + np.sin(a) * j, -np.sin(a) * i + np.cos(a) * j]
                   if plane.kind == "SA" else [m.long_axis])
        return np.prod([np.cos(np.pi * ((X - c) @ n) / s - np.pi / 2) for n in normals], axis=0)

    for plane in (ph.study.planes[1], ph.study.planes[3]):
        jj, ii = np.mgrid[0:96, 0:96]
        x = plane.geometry.index_to_physical(np.stack([ii, jj], -1).reshape(-1, 2).astype(float))
        env = _envelope_distance(m, x)
        chest = env > p.chest_gap + 0.5
        below_base = m.to_local(x)[:, 2] < m.z_base - 0.25 * p.long_axis_length  # at every frame
        blood = binary_erosion(plane.labels == 3, iterations=3).ravel() & below_base
        for f in (0, 1, ph.es_frame, p.n_frames - 1):
            img = plane.images[f].ravel().astype(float)
            fade = np.exp(-t[f] / p.tag_fading)
            fb = fade * np.exp(-t[f] / p.blood_washout)
            X = m.inverse(x, f)
            myo = np.isfinite(X[:, 0]) & m.inside_myocardium(np.nan_to_num(X))
            cav = blood & ~np.isfinite(X[:, 0])
            assert chest.sum() > 500 and myo.sum() > 300 and cav.sum() > 30
            for sel, rho, g, ff in ((chest, p.chest_signal, h(plane, x), fade),
                                    (myo, 1.0, h(plane, np.nan_to_num(X)), fade),
                                    (cav, p.blood_signal, h(plane, x), fb)):
                want = rho * np.abs(ff * g[sel] + 1 - ff)
                assert np.allclose(img[sel], want, rtol=1e-5, atol=1e-6), (plane.name, f)
    assert img[chest].min() < 0.05 * p.chest_signal  # magnitude: dark lines reach zero


def test_la_planes_at_any_angle_about_the_long_axis(tmp_path):
    views = (0.0, 30.0, 95.0, 150.0)
    p = _fast(la_angles_deg=views, n_frames=2)
    m = LVMotion(p)
    from sdm_logic.phantom.imaging import plane_geometries

    geos = [g for g, kind, _ in plane_geometries(p, m) if kind == "LA"]
    default = [g for g, kind, _ in plane_geometries(replace(p, la_angles_deg=None), m)
               if kind == "LA"]
    assert len(geos) == 4 and np.array_equal(geos[0].direction, default[0].direction)
    i0 = geos[0].basis[:, 0]
    for g, v in zip(geos, views, strict=True):
        assert abs(g.normal @ m.long_axis) < 1e-12 and abs(g.distance(m.apex)) < 1e-9
        i = g.basis[:, 0]
        got = np.rad2deg(np.arctan2(np.cross(i0, i) @ m.long_axis, i0 @ i))
        assert np.isclose(got, v, atol=1e-9)
    ph = simulate(_fast(la_angles_deg=(), n_frames=2, n_sa=1))
    assert [pl.name for pl in ph.study.planes] == ["SA0"]
    assert preview_figure(ph, tmp_path / "sa_only.png").exists()  # SA row only
    with pytest.raises(ParameterError, match="same plane"):
        _fast(la_angles_deg=(10.0, 190.0))
    with pytest.raises(ParameterError, match="0 to 4"):
        _fast(la_angles_deg=(0.0, 20.0, 40.0, 60.0, 80.0))


def test_preview_rejects_a_missing_la_plane(small, tmp_path):
    with pytest.raises(InputError, match="la_index"):
        preview_figure(small, tmp_path / "q.png", la_index=2)


def test_sa_stack_may_overhang_the_heart():
    p = _fast(n_sa=10, sa_base_offset=-0.6, sa_spacing=0.8, n_frames=2, la_angles_deg=())
    ph = simulate(p)
    m = ph.motion
    z = np.array([(pl.geometry.origin - m.apex) @ m.long_axis for pl in ph.study.planes])
    myo = [int((pl.labels == 2).sum()) for pl in ph.study.planes]
    assert z[0] > p.long_axis_length and z[-1] < 0  # above the base and below the apex
    assert myo[0] == 0 and myo[-1] == 0 and min(myo[1:-1]) > 0
    PhantomParameters(n_sa=14, sa_spacing=0.4, sa_base_offset=0.2)
    with pytest.raises(GeometryError, match="outside the heart"):  # no slice cuts the heart
        PhantomParameters(n_sa=1, sa_base_offset=6.5)
    with pytest.raises(GeometryError, match="above the ED base"):
        PhantomParameters(n_sa=3, sa_base_offset=-2.0)


def test_human_preset_is_adult_sized_and_clinical():
    p = PhantomParameters.preset("human")
    assert PhantomParameters.preset("mouse") == PhantomParameters()
    m = LVMotion(p)
    epi = m.epi_surface.points - m.origin
    r_epi = np.linalg.norm(epi - np.outer(epi @ m.long_axis, m.long_axis), axis=1).max()
    assert 26 <= r_epi <= 30 and 9 <= p.wall_thickness <= 11
    assert 85 <= np.linalg.norm(m.base_center - m.apex) <= 95
    assert 1.2 <= p.pixel_spacing <= 1.5 and 6 <= p.tag_spacing <= 8
    assert 6 <= p.sa_thickness <= 10 and 8 <= p.n_sa <= 14 and p.tag_model == "spamm"
    assert 20 <= p.n_frames <= 30 and 0.8 <= p.cycle_length <= 1.0
    assert 0.8 <= p.tag_fading <= 1.2 and 10 <= p.snr <= 20 and 160 <= p.image_size[0] <= 192
    from sdm_logic.phantom.imaging import ed_labels, plane_geometries

    planes = plane_geometries(p, m)
    la = [g.normal for g, kind, _ in planes if kind == "LA"]
    assert len(la) == 3 and np.allclose(np.rad2deg(np.arccos(abs(la[0] @ la[1]))), 60)
    labels = [ed_labels(m, g, p.image_size) for g, _, _ in planes]
    assert all((lab == 2).sum() > 100 for lab in labels)  # every slice cuts the LV
    for lab in labels:  # the heart and its chest-wall margin lie inside the field of view
        jj, ii = np.nonzero(lab > 0)
        margin = p.chest_gap / p.pixel_spacing + 10
        assert min(jj.min(), ii.min()) > margin and max(jj.max(), ii.max()) < 159 - margin
    z = [(g.origin - m.apex) @ m.long_axis for g, kind, _ in planes if kind == "SA"]
    assert z[0] > 0.85 * p.long_axis_length and z[-1] < 0.2 * p.long_axis_length  # apex to base
    X = m.sample_myocardium(3.0)
    es = int(round(p.systole_fraction * p.n_frames))
    d = np.linalg.norm(m.displacement(X, es), axis=1)
    assert 5 <= np.median(d) <= 10  # clinical ES displacement, mm
    E = m.strain(X[_midwall(m, X, 0.35, 0.65)], es).mean(0)
    assert 0.3 <= E[0] <= 0.5 and -0.2 <= E[1] <= -0.15 and -0.16 <= E[2] <= -0.1, E


def test_scaled_phantom_is_the_same_study_at_another_scale():
    p = replace(SMALL, n_sa=2, n_frames=4, la_tags="stripe", tag_model="spamm")
    q = p.scaled(length=10.0, time=8.0)
    assert q.pixel_spacing == 1.0 and q.tag_spacing == 7.0 and q.cycle_length == 0.96
    assert q.heart_center == (20.0, -15.0, 100.0) and q.chest_gap == 3.5
    a, b = simulate(p, seed=5), simulate(q, seed=5)
    assert np.allclose(b.study.frame_times, 8 * a.study.frame_times, rtol=1e-12)
    X = a.motion.sample_myocardium(0.3)
    for f in range(p.n_frames):
        assert np.allclose(b.motion.displacement(10 * X, f), 10 * a.motion.displacement(X, f),
                           rtol=0, atol=1e-9)
        assert np.allclose(b.motion.strain(10 * X, f), a.motion.strain(X, f), atol=1e-10)
    for pa, pb in zip(a.study.planes, b.study.planes, strict=True):
        assert np.allclose(pb.geometry.origin, 10 * pa.geometry.origin, atol=1e-9)
        assert np.allclose(pa.images, pb.images, rtol=0, atol=1e-5)
        # labels agree except where a pixel center lies on a wall surface (to rounding)
        ij = np.argwhere(pa.labels != pb.labels)[:, ::-1].astype(float)
        w, _, _ = a.motion.wall_coordinates(pa.geometry.index_to_physical(ij))
        assert len(ij) <= 2 and np.all(np.minimum(abs(w), abs(w - 1)) < 1e-9)
    with pytest.raises(ParameterError, match="positive"):
        p.scaled(length=0.0)


def test_preset_flag_of_the_cli(tmp_path, monkeypatch):
    import sdm_logic.phantom as phantom_pkg

    seen = []
    real = phantom_pkg.simulate

    def fake(params=None, *, seed, progress):
        seen.append(params)
        return real(replace(params, n_sa=1, n_frames=2, la_angles_deg=()), seed=seed)

    monkeypatch.setattr(phantom_pkg, "simulate", fake)
    assert cli.main(["phantom", "--preset", "human", "--out", str(tmp_path / "h")]) == 0
    assert seen == [PhantomParameters.preset("human")]
    info = json.loads((tmp_path / "h" / "phantom.json").read_text())
    assert info["parameters"]["pixel_spacing"] == 1.3
    assert info["tags"]["SA0"] == {"angles_deg": [0.0, 90.0], "spacings_mm": [7.0, 7.0],
                                   "model": "spamm"}
    with pytest.raises(ParameterError, match="unknown phantom preset"):
        PhantomParameters.preset("rat")
    import sdm_logic.demo as demo_mod

    calls = []
    verdict = SimpleNamespace(verdict="good", reasons=[])  # run_demo's result carries one
    monkeypatch.setattr(demo_mod, "run_demo",
                        lambda out, **kw: calls.append(kw) or {"table": {}, "quality": verdict})
    assert cli.main(["demo", "--preset", "human", "--out", str(tmp_path / "d")]) == 0
    assert cli.main(["demo", "--out", str(tmp_path / "d")]) == 0
    assert [c["preset"] for c in calls] == ["human", "mouse"]
