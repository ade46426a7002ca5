"""Tests of sdm_logic.tagging.lattice and .geometry: which tags a plane has.

Analytic images of the two SPAMM signal models (the magnitude of
``f cos a cos b + (1 - f)`` and the saturation model ``1 - (1 - g) f``), with a
blood pool whose tags carry a large relaxed offset (so that the harmonics at
``(k1 +- k2) / 2`` are strong), statically tagged chest wall, dark lung and
Rician noise.  Detection is judged against the wave vectors put in.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdm_logic import ParameterError, PlaneGeometry, TrackingError
from sdm_logic.tagging import (
    TagLattice,
    TagOptions,
    detect_lattice,
    parse_tag_options,
    plane_lattice,
)
from sdm_logic.tagging.geometry import SMALL_PLANE_CELLS
from sdm_logic.tagging.lattice import (
    _coherent_amplitude,
    canonical,
    signed_family,
    signed_targets,
    straight_lattice,
    wrap,
)


def tagged_disc(
    *, size=128, spacing=7.0, angles=(45.0, -45.0), snr=10.0, f_myo=0.97, f_blood=0.35,
    model="spamm", stripe=False, seed=0, spacing2=None,
):
    """ED image (rows, cols) of a tagged heart-like disc and its myocardium mask."""
    rng = np.random.default_rng(seed)
    jj, ii = np.mgrid[0:size, 0:size].astype(float)
    c = size / 2 + 0.3
    r = np.hypot(ii - c, jj - c)
    spacings = (spacing, spacing if spacing2 is None else spacing2)
    th = np.deg2rad(angles)
    psi = [np.pi / s * (np.cos(t) * ii + np.sin(t) * jj) + 0.7 * n
           for n, (s, t) in enumerate(zip(spacings, th, strict=True))]
    psi = psi[:1] if stripe else psi

    def pattern(f):
        if model == "spamm":
            return np.abs(f * np.prod([np.cos(p) for p in psi], 0) + 1 - f)
        return 1 - (1 - np.prod([np.sin(p) ** 2 for p in psi], 0)) * f

    myo = (r >= 0.18 * size) & (r <= 0.27 * size)
    blood = r < 0.18 * size
    chest = (r >= 0.33 * size) & (r <= 0.45 * size)
    img = np.where(myo, pattern(f_myo), np.where(
        blood, 1.2 * pattern(f_blood), np.where(chest, 0.75 * pattern(f_myo), 0.08)))
    noise = rng.normal(0, 1 / snr, (2, size, size))
    return np.hypot(img + noise[0], noise[1]), myo


def _line_errors(found: np.ndarray, spacings, angles) -> tuple[np.ndarray, np.ndarray]:
    """Angle (deg, as lines) and relative spacing errors of found wave vectors vs the truth."""
    th = np.deg2rad(angles)
    truth = canonical(2 * np.pi / np.asarray(spacings)[:, None]
                      * np.stack([np.cos(th), np.sin(th)], 1))
    a_f = np.degrees(np.arctan2(found[:, 1], found[:, 0]))
    a_t = np.degrees(np.arctan2(truth[:, 1], truth[:, 0]))
    d = np.abs((a_f[:, None] - a_t[None] + 90) % 180 - 90)
    match = d.argmin(axis=1)
    assert len(set(match)) == len(match), "two found sets matched one true set"
    sp_f = 2 * np.pi / np.hypot(*found.T)
    sp_t = 2 * np.pi / np.hypot(*truth.T)
    return d.min(axis=1), np.abs(sp_f / sp_t[match] - 1)


@pytest.mark.parametrize("model", ["spamm", "saturation"])
@pytest.mark.parametrize("spacing", [4.0, 7.0, 12.0])
def test_grid_sweep_over_angles(model, spacing):
    """Every 15 degrees: both sets within 1 degree and 2 %, never a harmonic."""
    worst_angle = worst_spacing = 0.0
    for n, a in enumerate(np.arange(0.0, 180.0, 15.0)):
        img, mask = tagged_disc(spacing=spacing, angles=(a, a + 90), model=model, seed=n)
        lat = detect_lattice(img, mask)
        assert lat.pattern == "grid", (a, lat)
        da, ds = _line_errors(lat.wavevectors, [spacing] * 2, (a, a + 90))
        worst_angle, worst_spacing = max(worst_angle, da.max()), max(worst_spacing, ds.max())
    assert worst_angle < 1.0 and worst_spacing < 0.02, (worst_angle, worst_spacing)


@pytest.mark.parametrize("model", ["spamm", "saturation"])
def test_stripes_are_one_set_not_their_half_harmonic(model):
    for n, (sp, a) in enumerate([(4.0, 10.0), (7.0, 100.0), (10.0, 57.0)]):
        img, mask = tagged_disc(spacing=sp, angles=(a, a + 90), model=model, stripe=True, seed=n)
        lat = detect_lattice(img, mask)
        assert lat.pattern == "stripe"
        da, ds = _line_errors(lat.wavevectors, [sp], (a,))
        assert da.max() < 1.0 and ds.max() < 0.02


def test_unequal_spacings_and_oblique_sets():
    img, mask = tagged_disc(spacing=5.0, spacing2=8.0, angles=(20.0, 95.0), snr=8.0)
    lat = detect_lattice(img, mask)
    da, ds = _line_errors(lat.wavevectors, [5.0, 8.0], (20.0, 95.0))
    assert lat.pattern == "grid" and da.max() < 1.0 and ds.max() < 0.02


def test_the_offset_harmonic_is_not_a_tag_set():
    """Blood's (k1 +- k2)/2 peaks (45 degrees off, 1/sqrt 2 of the frequency) are strong."""
    img, mask = tagged_disc(spacing=7.0, angles=(0.0, 90.0), f_blood=0.2)
    lat = detect_lattice(img, mask)
    da, ds = _line_errors(lat.wavevectors, [7.0, 7.0], (0.0, 90.0))
    assert da.max() < 1.0 and ds.max() < 0.02
    assert lat.harmonics >= 2  # sums/differences or halves were seen and explained


def test_untagged_and_too_fine_tags_are_refused():
    rng = np.random.default_rng(0)
    _, mask = tagged_disc()
    flat = np.abs(1 + rng.normal(0, 0.1, mask.shape))
    with pytest.raises(TrackingError, match="untagged"):
        detect_lattice(flat, mask)
    fine, mask = tagged_disc(spacing=2.4, angles=(0.0, 90.0), snr=30)
    with pytest.raises(TrackingError, match="finer than 3 pixels|untagged"):
        detect_lattice(fine, mask)


def test_nearly_parallel_sets_are_refused():
    img, mask = tagged_disc(spacing=7.0, spacing2=6.0, angles=(30.0, 40.0), snr=20)
    with pytest.raises(TrackingError, match="parallel"):
        detect_lattice(img, mask)


def test_expected_pattern_mismatch_names_what_was_found():
    img, mask = tagged_disc(stripe=True)
    with pytest.raises(TrackingError, match="one tag set .* but grid tags were given"):
        detect_lattice(img, mask, pattern="grid", name="LA2")


# ------------------------------------------------------------------ options
GEO = PlaneGeometry(np.zeros(3), np.eye(3), (1.3, 1.3), 8.0)


def test_given_spacing_and_angles_need_no_spectrum():
    flat = np.ones((64, 64))
    lat = plane_lattice(flat, None, GEO, TagOptions(spacing=7.0, angles=(0.0, 90.0)))
    assert lat.source == "given" and lat.pattern == "grid"
    np.testing.assert_allclose(lat.spacing_px(), 7.0 / 1.3)
    d = lat.describe(GEO.spacing, GEO.basis)
    assert d["angle_deg"] == [0.0, 90.0] and d["spacing_mm"] == [7.0, 7.0]
    np.testing.assert_allclose(d["normal_lps"], [[1, 0, 0], [0, 1, 0]], atol=1e-12)


def test_given_angles_correct_a_detected_spacing():
    img, mask = tagged_disc(spacing=7.0, angles=(30.0, 120.0))
    lat = plane_lattice(img, mask, GEO, TagOptions(angles=(31.0, 121.0)))
    assert lat.source == "mixed"
    d = lat.describe(GEO.spacing, GEO.basis)
    assert d["angle_deg"] == [31.0, 121.0]
    np.testing.assert_allclose(lat.spacing_px(), 7.0, rtol=0.02)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"angles": (10.0, 20.0)}, "nearly parallel"),
        ({"angles": (1.0, 2.0, 3.0)}, "one .stripes. or two"),
        ({"spacing": -1.0}, "positive"),
        ({"pattern": "diamond"}, "pattern"),
        ({"angles": (0.0,), "pattern": "grid"}, "stripe tags, not grid"),
    ],
)
def test_bad_tag_options(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        TagOptions(**kwargs)


def test_too_fine_given_spacing_is_refused():
    with pytest.raises(TrackingError, match="below the 3-pixel minimum"):
        plane_lattice(np.ones((64, 64)), None, GEO, TagOptions(spacing=3.0, angles=(0.0, 90.0)))


def test_cli_words_parse_to_per_plane_options():
    spec = parse_tag_options(["7"], ["SA:45,-45", "LA1:0,90", "LA2:stripe"])
    assert spec == {
        "*": TagOptions(spacing=7.0),
        "SA": TagOptions(spacing=7.0, angles=(45.0, -45.0)),
        "LA1": TagOptions(spacing=7.0, angles=(0.0, 90.0)),
        "LA2": TagOptions(spacing=7.0, pattern="stripe"),
    }
    assert parse_tag_options(None, ["30,120"]) == TagOptions(angles=(30.0, 120.0))
    assert parse_tag_options(None, None) is None
    with pytest.raises(ParameterError, match="cannot read 'LA1:zero'"):
        parse_tag_options(None, ["LA1:zero"])


def test_lattice_describe_reports_lps_normals_of_an_oblique_plane():
    q, _ = np.linalg.qr(np.array([[0.8, 0.3, 0.5], [-0.4, 0.9, 0.1], [0.2, -0.1, 0.95]]))
    geo = PlaneGeometry(np.zeros(3), q, (0.1, 0.2), 1.0)
    k = np.array([[2 * np.pi / 7, 0.0]])  # 7 px = 0.7 mm stripes, normal along i
    d = TagLattice(k, np.array([100.0])).describe(geo.spacing, geo.basis)
    np.testing.assert_allclose(d["normal_lps"][0], q[:, 0], atol=1e-5)
    assert d["spacing_mm"] == [0.7] and d["pattern"] == "stripe"


# ------------------------------------------------------------------ phantom sweep
def _phantom_plane(**changes):
    from sdm_logic.phantom import PhantomParameters, simulate

    p = PhantomParameters(n_frames=2, n_sa=1, sa_base_offset=2.5, la_angles_deg=(),
                          image_size=(80, 80), supersampling=2, slice_samples=3, **changes)
    plane = simulate(p, seed=int(1000 * changes.get("tag_angle_deg", 0.0)) % 2**31).study.planes[0]
    return plane.images[0], plane.labels == 2


@pytest.mark.parametrize("spacing_px", [4.0, 6.0, 8.0, 10.0, 12.0])
def test_phantom_grid_sweep(spacing_px):
    """Magnitude SPAMM phantom, every 7.5 degrees: within 1 degree and 2 % on every case.

    ED 15 ms after the tagging pulses: the myocardial tags have faded to 0.9 of their depth and
    the blood's to 0.14 (a strong tag offset: its (k1 +- k2)/2 peaks are strong), SNR 8.
    """
    worst = (0.0, 0.0)
    for angle in np.arange(0.0, 180.0, 7.5):
        img, mask = _phantom_plane(tag_model="spamm", tag_angle_deg=float(angle),
                                   tag_spacing=0.1 * spacing_px, snr=8.0, tag_delay=0.015)
        lat = detect_lattice(img, mask)
        assert lat.pattern == "grid", angle
        da, ds = _line_errors(lat.wavevectors, [spacing_px] * 2, (angle, angle + 90))
        worst = (max(worst[0], da.max()), max(worst[1], ds.max()))
    assert worst[0] < 1.0 and worst[1] < 0.02, worst


def test_phantom_stripes_and_untagged():
    img, mask = _phantom_plane(tag_model="spamm", sa_tags="stripe", tag_angle_deg=30.0)
    lat = detect_lattice(img, mask)
    assert lat.pattern == "stripe"
    da, ds = _line_errors(lat.wavevectors, [7.0], (30.0,))
    assert da.max() < 1.0 and ds.max() < 0.02
    img, mask = _phantom_plane(tag_spacing=0.7, snr=15.0)
    rng = np.random.default_rng(5)
    smooth = np.abs(np.where(mask, 1.0, 0.3) + rng.normal(0, 1 / 15, img.shape))
    with pytest.raises(TrackingError, match="untagged"):
        detect_lattice(smooth, mask)


def test_a_small_plane_without_tags_is_left_out_a_large_one_is_refused():
    """An apical cap shows too little myocardium for its tags; a full slice without tags is bad
    input."""
    from sdm_logic.imageio import CinePlane, CineStudy
    from sdm_logic.tagging import study_lattices

    img, mask = tagged_disc(spacing=7.0, angles=(30.0, 120.0), snr=15.0)
    rng = np.random.default_rng(3)
    flat = np.abs(1 + rng.normal(0, 0.1, img.shape))
    cap = np.zeros_like(mask)
    cap[60:66, 60:66] = True  # 36 px: under 4 tag cells of 7 px
    labels = (mask * 2).astype(np.int16)

    def plane(images, lab, name, z):
        geo = PlaneGeometry(np.array([0.0, 0.0, z]), np.eye(3), (1.0, 1.0), 1.0)
        return CinePlane(np.stack([images, images]), geo, lab, "SA", name)

    def study(*planes):
        return CineStudy(list(planes), np.array([0.0, 0.05]), name="cap")

    found = study_lattices(study(plane(img, labels, "SA0", 0.0),
                                 plane(flat, (cap * 2).astype(np.int16), "SA1", 8.0)))
    assert list(found) == ["SA0"]
    with pytest.raises(TrackingError, match="SA1: no tag set"):
        study_lattices(study(plane(img, labels, "SA0", 0.0), plane(flat, labels, "SA1", 8.0)))
    with pytest.raises(TrackingError, match="no tag set"):
        study_lattices(study(plane(flat, (cap * 2).astype(np.int16), "SA1", 8.0)))


@pytest.mark.parametrize("n_sets", [1, 2])
def test_signed_targets_follow_the_ed_lattice_not_the_noisy_measurement(n_sets):
    """The signed-family phase of every point is a phi / 2 of its unwrapped ED tag phase plus
    one global offset: exact up to that offset's estimate, with no point a half period off,
    from a measurement whose noise (1 rad) would flip a tenth of the points' signs if each
    were read from its own measurement; a measurement that does not carry the lattice has
    coherence near 0."""
    rng = np.random.default_rng(0)
    angles = np.radians([30.0, 120.0][:n_sets])
    k = 2 * np.pi / 7.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    positions = rng.uniform(0, 60, size=(3000, 2))
    unwrapped = positions @ k.T + 2.5 + rng.normal(0, 0.2, size=(3000, n_sets))
    s, a = signed_family(k)
    truth = unwrapped @ a.T / 2 + np.pi  # the global sign the magnitude hides
    measured = wrap(truth + rng.normal(0, 1.0, size=truth.shape))
    assert (np.abs(wrap(measured - truth)) > np.pi / 2).mean() > 0.1
    targets, coherence = signed_targets(wrap(unwrapped), a, measured, positions, k)
    error = wrap(targets - truth)
    assert np.abs(error).max() < 0.1  # the offset's estimate from 3000 points
    assert np.ptp(error, axis=0).max() < 1e-9  # one offset for all points
    assert np.all(coherence > 0.5)
    _, incoherent = signed_targets(wrap(unwrapped), a, rng.uniform(-np.pi, np.pi, truth.shape),
                                   positions, k)
    assert np.all(incoherent < 0.1)


@pytest.mark.parametrize("n_sets", [1, 2])
def test_signed_targets_carry_no_common_error_of_the_tracked_positions(n_sets):
    """The measurement is taken where the points were tracked in the hand-off frame, off the
    truth by a common error (human LA3, 20-degree tags: up to 0.05 signed periods along a
    wave vector).  Halved unwrapped tag phases are the signed phases modulo pi, so the
    measurement only picks the global sign: the targets are exact, where a free offset
    takes over the positions' mean error (here 0.5-0.6 rad, every later frame off by it)."""
    rng = np.random.default_rng(3)
    angles = np.radians([20.0, 110.0][:n_sets])
    k = 2 * np.pi / 7.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    positions = rng.uniform(0, 60, size=(2000, 2))
    unwrapped = positions @ k.T - 1.2 + rng.normal(0, 0.2, size=(2000, n_sets))
    s, a = signed_family(k)
    truth = unwrapped @ a.T / 2 + np.pi
    error = np.array([1.2, 0.3])  # pixels, common to the tracked positions
    assert np.abs(s @ error).min() > 0.35
    measured = wrap(truth + s @ error + rng.normal(0, 0.3, size=truth.shape))
    targets, coherence = signed_targets(wrap(unwrapped), a, measured, positions, k)
    assert np.abs(wrap(targets - truth)).max() < 1e-9
    assert np.all(coherence > 0.9)
    flipped = signed_targets(wrap(unwrapped), a, wrap(measured + np.pi), positions, k)[0]
    assert np.abs(wrap(flipped - truth - np.pi)).max() < 1e-9  # the sign from the measurement


def test_straight_lattice_drops_the_boundary_bias_of_the_ed_phases():
    """A small ring whose ED phases carry a boundary bias of 1 rad, equal along both tag
    directions and of either sign (the human apical SA12: departures up to 0.85 rad at the
    90th percentile) on a third of its points: the straight lattice is the truth up to the
    common offset's estimate, and the signed targets from it are right where the raw phases
    put the biased points' ``(k1 + k2) / 2`` targets about 1 rad off."""
    rng = np.random.default_rng(2)
    k = 2 * np.pi / 5.4 * np.eye(2)
    angle = rng.uniform(0, 2 * np.pi, 300)
    positions = 30.0 + rng.uniform(3.0, 5.5, 300)[:, None] * np.stack(
        [np.cos(angle), np.sin(angle)], axis=1)
    truth = positions @ k.T + [0.7, -1.9]
    edge = rng.random(300) < 1 / 3  # toward the wall's middle from either boundary
    bias = np.where(edge, rng.choice([-1.0, 1.0], 300), 0.0)[:, None] * [1.0, 1.0]
    phi = wrap(truth + bias)
    lattice = straight_lattice(phi, positions, k)
    error = wrap(lattice - truth)
    assert np.ptp(error, axis=0).max() < 1e-9 and np.abs(error).max() < 0.1
    _, a = signed_family(k)
    signed = truth @ a.T / 2
    measured = wrap(signed + rng.normal(0, 0.2, signed.shape))
    raw = signed_targets(phi, a, measured, positions, k)[0]
    fixed = signed_targets(lattice, a, measured, positions, k)[0]
    assert np.abs(wrap(raw - signed)).max() > 0.9
    assert np.abs(wrap(fixed - signed)).max() < 0.1


def test_signed_targets_leave_out_points_that_were_not_measured():
    """Points without a measurement (NaN: a window the fit cannot see) neither move the one
    offset nor dilute the coherence: the targets and coherence are those of the measured
    points alone, where their rows replaced by arbitrary phases lower the coherence."""
    rng = np.random.default_rng(1)
    k = 2 * np.pi / 7.0 * np.array([[np.cos(0.4), np.sin(0.4)], [-np.sin(0.4), np.cos(0.4)]])
    positions = rng.uniform(0, 60, size=(2000, 2))
    unwrapped = positions @ k.T + 1.0 + rng.normal(0, 0.2, size=(2000, 2))
    _, a = signed_family(k)
    measured = wrap(unwrapped @ a.T / 2 + rng.normal(0, 0.5, size=(2000, 2)))
    seen = rng.random(2000) > 0.4
    alone, alone_coherence = signed_targets(wrap(unwrapped[seen]), a, measured[seen],
                                            positions[seen], k)
    partial = np.where(seen[:, None], measured, np.nan)
    targets, coherence = signed_targets(wrap(unwrapped), a, partial, positions, k)
    assert np.all(np.isfinite(targets))
    assert np.abs(wrap(targets[seen] - alone)).max() < 1e-9
    assert np.allclose(coherence, alone_coherence, atol=1e-12)
    garbage = np.where(seen[:, None], measured, rng.uniform(-np.pi, np.pi, measured.shape))
    assert np.all(signed_targets(wrap(unwrapped), a, garbage, positions, k)[1]
                  < coherence - 0.2)


def test_a_grazing_sliver_of_myocardium_is_left_out_not_tracked_as_noise():
    """A slice grazing the base labels scattered partial-volume pixels over many tag cells but
    leaves the filters (which erode the myocardium by a pixel) nothing: its tags cannot be
    measured, so the plane is left out, without NaN contrast slipping past the ED check."""
    import warnings

    from sdm_logic.imageio import CinePlane, CineStudy
    from sdm_logic.tagging import track_study

    img, mask = tagged_disc(spacing=7.0, angles=(30.0, 120.0), snr=15.0)
    rows, cols = np.indices(mask.shape)
    sliver = mask & ((rows + cols) % 2 == 0)  # a checkerboard: no pixel survives the erosion
    assert sliver.sum() > SMALL_PLANE_CELLS * 7.0**2  # not small by its area alone

    def plane(lab, name, z):
        geo = PlaneGeometry(np.array([0.0, 0.0, z]), np.eye(3), (1.0, 1.0), 1.0)
        return CinePlane(np.stack([img, img]), geo, (lab * 2).astype(np.int16), "SA", name)

    study = CineStudy([plane(mask, "SA0", 0.0), plane(sliver, "SA1", 8.0)],
                      np.array([0.0, 0.05]), name="sliver")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tracks = track_study(study, dense_spacing="auto")
    assert set(np.unique(tracks.plane)) == {0}


def test_coherent_amplitude_equals_the_direct_sum():
    """The separable sum equals ``|sum w (I - mean_w) exp(-i k.x)| / sum w`` pixel by pixel."""
    rng = np.random.default_rng(3)
    img = rng.normal(size=(23, 31))
    weight = rng.random((23, 31))
    weight[5:9, 10:20] = 0.0  # a left-out cavity
    k = rng.uniform(-2.0, 2.0, (5, 2))
    jj, ii = np.nonzero(weight > 0)
    w, v = weight[jj, ii], img[jj, ii]
    v = v - np.sum(w * v) / np.sum(w)
    direct = [abs(np.sum(w * v * np.exp(-1j * (a * ii + b * jj)))) / np.sum(w) for a, b in k]
    np.testing.assert_allclose(_coherent_amplitude(img, weight, k), direct, rtol=1e-12)
