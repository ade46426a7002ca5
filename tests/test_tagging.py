"""Tests of sdm_logic.tagging: Gabor phase maps, tag points and tag tracking.

Two kinds of ground truth: an analytic tagged annulus (known displacement, tag
phases and wave vectors) for unit tests, and a reduced project phantom (one SA
and two LA planes, mouse resolution, SNR and fading unchanged) for acceptance.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from sdm_logic import GeometryError, ParameterError, PlaneGeometry, TrackingError
from sdm_logic.tagging import (
    DENSE,
    INTERSECTION,
    TAG_LINE,
    ControlTracks,
    TagOptions,
    TrackingOptions,
    estimate_tag_wavevectors,
    gabor_bank,
    phase_maps,
    track_plane,
    track_study,
    wrap,
)
from sdm_logic.tagging.lattice import signed_family
from sdm_logic.tagging.refine import DenseRefiner, LocalTagFit, local_gradients

PIXEL = 0.1  # mm


def tagged_annulus(
    *, n_frames=20, size=100, spacing=7.0, angles=(20.0, 110.0), snr=14.0, seed=0, fading=0.35
):
    """Analytic 1-1 SPAMM cine of a contracting, twisting annulus.

    Myocardium (radius 15-25 px, tags fading to ``fading`` of their ED depth),
    bright blood whose tags wash out within a frame, a static tagged chest wall
    (radius 32-44 px), dark lung, Rician noise at ``snr``.  Dark tag lines lie at
    phase 0 of ``phase(X) = k . X + offset``.
    """
    rng = np.random.default_rng(seed)
    c = np.array([size / 2 - 0.3, size / 2 + 0.4])
    th = np.deg2rad(angles)
    k = 2 * np.pi / spacing * np.stack([np.cos(th), np.sin(th)], 1)
    offset = rng.uniform(-np.pi, np.pi, 2)
    r0, r1, t_es = 15.0, 25.0, 8
    t = np.arange(n_frames)
    s = np.where(
        t <= t_es,
        (1 - np.cos(np.pi * t / t_es)) / 2,
        0.05 + 0.95 * (1 + np.cos(np.pi * (t - t_es) / (n_frames - 1 - t_es))) / 2,
    )

    def endo(f):
        return r0 * (1 - 0.3 * s[f])

    def forward(X, f):
        p = X - c
        R, A = np.hypot(*p.T), np.arctan2(p[:, 1], p[:, 0])
        r = np.sqrt(np.maximum(R**2 - r0**2 + endo(f) ** 2, 0))
        a = A + s[f] * (0.2 * np.clip((R - r0) / (r1 - r0), 0, 1) + 0.08)
        return c + np.array([1.5, -1.0]) * s[f] + np.stack([r * np.cos(a), r * np.sin(a)], 1)

    def inverse(x, f):
        p = x - c - np.array([1.5, -1.0]) * s[f]
        r, a = np.hypot(*p.T), np.arctan2(p[:, 1], p[:, 0])
        R = np.sqrt(np.maximum(r**2 + r0**2 - endo(f) ** 2, 0))
        A = a - s[f] * (0.2 * np.clip((R - r0) / (r1 - r0), 0, 1) + 0.08)
        return c + np.stack([R * np.cos(A), R * np.sin(A)], 1), R

    jj, ii = np.mgrid[0:size, 0:size]
    x = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)
    rs = np.hypot(*(x - c).T)
    depth = fading ** (t / (n_frames - 1))
    images = np.empty((n_frames, size, size))
    for f in range(n_frames):
        X, R = inverse(x, f)
        g = np.prod((1 - np.cos(X @ k.T + offset)) / 2, axis=1)
        g_static = np.prod((1 - np.cos(x @ k.T + offset)) / 2, axis=1)
        myo, blood = (R >= r0) & (R <= r1), R < r0
        chest = (rs >= 32) & (rs <= 44)
        mz_myo = 1 - (1 - g) * depth[f]
        mz_blood = 1 - (1 - g) * depth[f] * np.exp(-f / 1.0)
        mz_static = 1 - (1 - g_static) * depth[f]
        rho = np.where(myo, 1.0, np.where(blood, 1.2, np.where(chest, 0.75, 0.08)))
        mz = np.where(myo, mz_myo, np.where(blood, mz_blood, mz_static))
        images[f] = (rho * mz).reshape(size, size)
    noise = rng.normal(0, 1 / snr, (2, *images.shape))
    images = np.hypot(images + noise[0], noise[1])
    mask = ((rs >= r0) & (rs <= r1)).reshape(size, size)
    return dict(images=images, mask=mask, k=k, offset=offset, forward=forward, t_es=t_es)


@pytest.fixture(scope="module")
def annulus():
    return tagged_annulus()


def _geometry(oblique=False):
    if not oblique:
        return PlaneGeometry(np.zeros(3), np.eye(3), (PIXEL, PIXEL), 1.0)
    q, _ = np.linalg.qr(np.array([[0.8, 0.3, 0.5], [-0.4, 0.9, 0.1], [0.2, -0.1, 0.95]]))
    q[:, 2] = np.cross(q[:, 0], q[:, 1])
    return PlaneGeometry(np.array([12.0, -4.0, 30.0]), q, (PIXEL, PIXEL), 0.8)


@pytest.fixture(scope="module")
def annulus_tracks(annulus):
    tracks, phase = track_plane(annulus["images"], annulus["mask"], _geometry(True),
                                return_phase=True)
    return tracks, phase


def test_estimate_wavevectors_recovers_the_grid(annulus):
    k = estimate_tag_wavevectors(annulus["images"][0])
    np.testing.assert_allclose(k, annulus["k"], rtol=0, atol=0.01 * np.hypot(*annulus["k"][0]))


def test_gabor_bank_is_centered_on_the_nominal_wavevector():
    bank = gabor_bank(np.array([0.9, 0.1]), n_orientations=3, n_spacings=5)
    assert bank.shape == (15, 2)
    np.testing.assert_allclose(np.median(np.hypot(*bank.T)), np.hypot(0.9, 0.1), rtol=0.05)
    np.testing.assert_allclose(bank[len(bank) // 2], [0.9, 0.1], atol=0.1)


def test_phase_map_of_a_pure_grid_is_exact():
    k = np.array([[0.8, 0.25], [-0.2, 0.85]])
    jj, ii = np.mgrid[0:64, 0:64]
    phase = np.stack([k[d, 0] * ii + k[d, 1] * jj + 0.3 * d for d in range(2)])
    image = np.prod((1 - np.cos(phase)) / 2, axis=0)
    pm = phase_maps(image, k)
    inner = (slice(12, -12), slice(12, -12))  # windows fully inside the image (3 sigma)
    err = np.abs(wrap(pm.phase[:, inner[0], inner[1]] - (phase[:, inner[0], inner[1]] + np.pi)))
    assert np.median(err) < 1e-3 and err.max() < 0.05


def test_ed_phase_matches_the_truth_in_the_myocardium(annulus):
    pm = phase_maps(annulus["images"][0], estimate_tag_wavevectors(annulus["images"][0]),
                    certainty=annulus["mask"].astype(float))
    jj, ii = np.nonzero(annulus["mask"])
    truth = np.stack([ii, jj], 1) @ annulus["k"].T + annulus["offset"] + np.pi
    err = np.abs(wrap(pm.phase[:, jj, ii].T - truth))
    assert np.median(err) < 0.1


def test_tracks_follow_the_known_motion(annulus, annulus_tracks):
    tracks, _ = annulus_tracks
    truth = np.stack([annulus["forward"](tracks.pixels[0], f) for f in range(tracks.n_frames)])
    err = np.hypot(*(tracks.pixels - truth).transpose(2, 0, 1))[1:]
    assert np.median(err) < 0.4
    assert np.percentile(err, 90) < 1.0
    assert np.mean(err > 3.5) < 0.02  # gross errors (> half a tag spacing)


def test_tracks_follow_the_contract(annulus_tracks):
    tracks, phase = annulus_tracks
    geo = _geometry(True)
    m, n_frames = tracks.n_points, tracks.n_frames
    assert tracks.positions.shape == (n_frames, m, 3) and tracks.basis.shape == (m, 3, 2)
    assert tracks.valid.shape == tracks.confidence.shape == (n_frames, m)
    np.testing.assert_array_equal(tracks.positions[0], tracks.ed_positions)
    np.testing.assert_allclose(tracks.positions, geo.index_to_physical(tracks.pixels))
    np.testing.assert_allclose(geo.distance(tracks.positions), 0, atol=1e-9)
    inter, line = tracks.kind == INTERSECTION, tracks.kind == TAG_LINE
    assert inter.sum() >= 15 and line.sum() >= inter.sum()
    np.testing.assert_allclose(tracks.basis[inter], np.broadcast_to(geo.basis, (inter.sum(), 3, 2)))
    b0 = tracks.basis[line, :, 0]
    np.testing.assert_allclose(np.linalg.norm(b0, axis=1), 1)
    np.testing.assert_allclose(tracks.basis[line, :, 1], 0)
    np.testing.assert_allclose(b0 @ geo.normal, 0, atol=1e-9)
    assert np.all((tracks.confidence >= 0) & (tracks.confidence <= 1))
    assert phase.phase.shape == (n_frames, 2, 100, 100)


def test_tag_line_normals_are_the_tag_normals(annulus, annulus_tracks):
    tracks, _ = annulus_tracks
    geo = _geometry(True)
    k3 = annulus["k"] @ geo.basis.T  # pixels are square: k in mm^-1 is k_px / PIXEL
    k3 /= np.linalg.norm(k3, axis=1, keepdims=True)
    b0 = tracks.basis[tracks.kind == TAG_LINE, :, 0]
    assert np.all(np.max(np.abs(b0 @ k3.T), axis=1) > 0.95)


@pytest.fixture(scope="module")
def annulus_dense(annulus):
    return track_plane(annulus["images"], annulus["mask"], _geometry(True),
                       dense_spacing=2 * PIXEL)


def test_dense_tracks_follow_the_known_motion(annulus, annulus_tracks, annulus_dense):
    tags, _ = annulus_tracks
    geo = _geometry(True)
    tracks = annulus_dense
    dense = tracks.kind == DENSE
    # the same tag points at ED; with dense tracks they are placed on the local tag-model fits
    # too (unbiased at the wall boundary): no less accurate than on the Gabor phase alone
    np.testing.assert_allclose(tracks.pixels[0, ~dense], tags.pixels[0])
    true_tags = np.stack([annulus["forward"](tags.pixels[0], f) for f in range(tags.n_frames)])
    e_gabor = np.hypot(*(tags.pixels - true_tags).transpose(2, 0, 1))[1:][tags.valid[1:]]
    e_fit = np.hypot(*(tracks.pixels[:, ~dense] - true_tags).transpose(2, 0, 1))[1:]
    assert np.median(e_fit[tracks.valid[1:, ~dense]]) <= np.median(e_gabor)
    assert tracks.valid[:, ~dense].mean() >= tags.valid.mean() - 0.02
    ed = tracks.pixels[0, dense]
    np.testing.assert_array_equal(ed % 2, 0)  # on the 2-pixel image grid
    assert np.all(annulus["mask"][ed[:, 1].astype(int), ed[:, 0].astype(int)])
    assert dense.sum() > 0.8 * annulus["mask"].sum() / 4 - tags.n_points
    np.testing.assert_allclose(tracks.basis[dense], np.broadcast_to(geo.basis, (dense.sum(), 3, 2)))
    np.testing.assert_allclose(tracks.positions, geo.index_to_physical(tracks.pixels))
    truth = np.stack([annulus["forward"](ed, f) for f in range(tracks.n_frames)])
    err = np.hypot(*(tracks.pixels[:, dense] - truth).transpose(2, 0, 1))[1:]
    ok = tracks.valid[1:, dense]
    assert ok.mean() > 0.9
    assert np.median(err[ok]) < 0.3 and np.percentile(err[ok], 90) < 0.8
    with pytest.raises(ParameterError, match="dense_s"):
        track_plane(annulus["images"], annulus["mask"], geo, dense_spacing=0.0)
    with pytest.raises(ParameterError, match="dense_s"):
        track_plane(annulus["images"], annulus["mask"], geo, dense_spacing=0.2,
                    options=TrackingOptions(dense_sigma=0.1))


def _transmural_slope(ed, es, center):
    """Slope of the radial displacement ``(es - ed) . e_r`` against the ED radius."""
    r = ed - center
    radius = np.hypot(*r.T)
    return np.polyfit(radius, np.sum((es - ed) * r, axis=1) / radius, 1)[0]


def test_dense_tracks_keep_the_wall_thickening(annulus, annulus_dense):
    # the Gabor-field tracks give 0.49 of the true slope here (boundary-truncated windows)
    tracks, t_es = annulus_dense, annulus["t_es"]
    dense = (tracks.kind == DENSE) & tracks.valid[t_es]
    ed = tracks.pixels[0, dense]
    center = np.array([49.7, 50.4])
    truth = _transmural_slope(ed, annulus["forward"](ed, t_es), center)
    ours = _transmural_slope(ed, tracks.pixels[t_es, dense], center)
    assert truth > 0.1
    assert 0.7 * truth < ours < 1.15 * truth, (ours, truth)


def _grid_image(phase, x):
    """Noise-free 1-1 SPAMM grid ``1 - 0.7 (1 - g)`` with an intensity ramp, (64, 64)."""
    g = 0.25 * (1 - np.cos(phase[:, 0])) * (1 - np.cos(phase[:, 1]))
    return (1 - 0.7 * (1 - g) + 0.002 * x[:, 0]).reshape(64, 64)


@pytest.fixture(scope="module")
def deformed_grid():
    """Uniformly deformed tag grid, an oblique 10-pixel band of myocardium in it."""
    k0 = np.array([[0.8, 0.3], [-0.3, 0.8]])
    k = k0 @ np.linalg.inv(np.array([[1.25, 0.1], [0.0, 0.85]]))  # K = K_0 F^-1
    jj, ii = np.mgrid[0:64, 0:64]
    x = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)
    band = (jj - 0.3 * ii >= 22) & (jj - 0.3 * ii <= 32) & (ii > 8) & (ii < 56)
    pts = np.stack(np.nonzero(band)[::-1], 1).astype(float)
    return dict(k=k, x=x, band=band, pts=pts, offset=np.array([0.4, -1.1]))


def test_local_fit_phase_is_exact_at_the_wall_boundary(deformed_grid):
    g = deformed_grid
    k, pts, band = g["k"], g["pts"], g["band"].astype(float)
    image = _grid_image(g["x"] @ k.T + g["offset"], g["x"])
    truth = pts @ k.T + g["offset"] + np.pi  # dark tag lines at phase pi
    phase, amp, support = LocalTagFit(3.5)(image, band, pts, np.broadcast_to(k, (len(pts), 2, 2)))
    assert support.mean() > 0.95
    assert np.abs(wrap(phase - truth))[support].max() < 1e-3
    np.testing.assert_allclose(amp[support], 0.7 / 4, rtol=1e-3)
    # the Gabor phase of the same band is biased where the band truncates the window
    gabor = phase_maps(image, k, certainty=band, sigma=3.5).phase
    p = pts.astype(int)
    assert np.abs(wrap(gabor[:, p[:, 1], p[:, 0]].T - truth)).max() > 0.3


def test_local_fit_follows_phase_curvature(deformed_grid):
    g = deformed_grid
    k, pts, band = g["k"], g["pts"], g["band"].astype(float)
    hess = np.array([[[0.004, 0.001], [0.001, -0.003]], [[-0.002, 0.0015], [0.0015, 0.003]]])

    def phase(x):
        d = x - 32.0
        return x @ k.T + g["offset"] + 0.5 * np.einsum("pa,nab,pb->pn", d, hess, d)

    image = _grid_image(phase(g["x"]), g["x"])
    k_local = k[None] + np.einsum("nab,pb->pna", hess, pts - 32.0)
    fit = LocalTagFit(3.5)
    errors = []
    for dk in (None, np.broadcast_to(hess, (len(pts), 2, 2, 2))):
        ph, _, support = fit(image, band, pts, k_local, dk)
        errors.append(np.abs(wrap(ph - phase(pts) - np.pi))[support].max())
    assert errors[1] < 1e-3 < 0.01 < errors[0]


def test_local_fit_sees_no_myocardium_and_the_edge_pixels_outside_the_image():
    """Windows crossing the image edge, or wholly outside it, fit as on a larger canvas that
    extends the image by its edge pixels and the certainty by zeros (exactly equal)."""
    rng = np.random.default_rng(3)
    image, cert = rng.random((20, 30)), rng.random((20, 30))
    x = np.array([[0.375, 0.625], [29.5, 19.25], [15.0, 10.5], [-4.625, 7.0], [32.0, -6.5],
                  [-30.0, 45.125], [12.5, 3.0]])
    k = np.broadcast_to(np.array([[0.8, 0.3], [-0.3, 0.8]]), (len(x), 2, 2))
    dk = np.broadcast_to(0.01 * np.eye(2), (len(x), 2, 2, 2))
    pad = 60
    canvas = np.pad(image, pad, mode="edge"), np.pad(cert, pad)
    fit = LocalTagFit(2.5)
    for a, b in zip(fit(image, cert, x, k, dk), fit(*canvas, x + pad, k, dk), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fit.wavevectors(image, cert, x, k),
                                  fit.wavevectors(*canvas, x + pad, k))
    support = fit(image, cert, x, k)[2]
    assert support[[2, 6]].all() and not support[[4, 5]].any()  # inside; wholly outside


def _spamm_image(phase, f):
    """Magnitude 1-1 SPAMM ``|f cos(a/2) cos(b/2) + 1 - f|`` of tag phases (P, 2), (64, 64)."""
    return np.abs(f * np.prod(np.cos(0.5 * phase), axis=1) + 1 - f).reshape(64, 64)


def test_local_fit_wavevectors_of_a_deformed_grid(deformed_grid):
    """LocalTagFit.wavevectors recovers the wave vectors of a deformed grid from K_0."""
    g = deformed_grid
    k, pts, band = g["k"], g["pts"], g["band"].astype(float)
    image = _grid_image(g["x"] @ k.T + g["offset"], g["x"])
    start = np.broadcast_to(np.array([[0.8, 0.3], [-0.3, 0.8]]), (len(pts), 2, 2))  # K_0
    fitted = LocalTagFit(5.0).wavevectors(image, band, pts, start, n_iter=3)
    error = np.linalg.norm(fitted - k, axis=2) / np.linalg.norm(k, axis=1)
    assert np.linalg.norm(start - k, axis=2).min() / np.linalg.norm(k, axis=1).max() > 0.1
    assert np.median(error) < 0.005 and np.percentile(error, 95) < 0.02


def test_refiner_wavevectors_after_the_hand_off_come_from_the_image(deformed_grid):
    """In the signed-family regime the wave vectors of the fits are fitted to the frame:
    seeds whose deformation under-reports the stretch (the Gabor field's bias) do not bias
    them (the deformation of the seeds alone: 6 % off)."""
    g = deformed_grid
    k0, x, band = np.array([[0.8, 0.3], [-0.3, 0.8]]), g["x"], g["band"]
    pts = g["pts"][::3]
    refiner = DenseRefiner(3.5, k0, _spamm_image(x @ k0.T, 1.0), band.astype(float), pts)
    signed, a = signed_family(k0)
    refiner.hand_off(signed, a, _spamm_image(x @ k0.T, 0.7), band.astype(float), pts)
    c = pts.mean(axis=0)
    stretch = np.array([[1.15, 0.05], [0.0, 0.9]])  # F about c

    def deform(p, F):
        return (p - c) @ F.T + c

    frame = _spamm_image(deform(x, np.linalg.inv(stretch)) @ k0.T, 0.6)  # phases of X
    moved = np.round(deform(g["pts"], stretch)).astype(int)
    cert = np.zeros(band.shape, bool)
    cert[moved[:, 1], moved[:, 0]] = True
    cert = ndimage.binary_closing(cert).astype(float)
    truth = deform(pts, stretch)
    placed, residual = refiner.step(frame, cert, deform(pts, 0.5 * (stretch + np.eye(2))))
    good = np.isfinite(residual)
    k_true = signed @ np.linalg.inv(stretch)
    k_error = np.linalg.norm(refiner.k[good] - k_true, axis=2) / np.linalg.norm(k_true, axis=1)
    assert good.mean() > 0.9
    assert np.median(k_error) < 0.03
    assert np.median(np.hypot(*(placed - truth)[good].T)) < 0.3

def _ring_at_the_hand_off(handoff_error=(0.0, 0.0)):
    """A ring of radius 12-22 px thickening incompressibly (through-plane stretch 0.85,
    endocardium to 9 px), signed 1-1 SPAMM of 7 px tags (the family's period 9.9 px, about
    the wall), no noise: a refiner of its points handed off to the signed family at ES, from
    the points' positions there off by ``handoff_error`` (pixels, common to all)."""
    size, spacing, c = 72, 7.0, np.array([35.7, 36.2])
    r_in, r_out, endo, lam_l = 12.0, 22.0, 9.0, 0.85
    th = np.deg2rad([45.0, -45.0])
    k0 = 2 * np.pi / spacing * np.stack([np.cos(th), np.sin(th)], 1)
    jj, ii = np.mgrid[0:size, 0:size]
    x = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)

    def es_radius(radius):  # the ring's area divided by lam_l
        return np.sqrt(endo**2 + (radius**2 - r_in**2) / lam_l)

    def image(X, f, inside):
        g = np.prod(np.cos(0.5 * X @ k0.T), axis=1)
        return np.where(inside, np.abs(f * g + 1 - f), 0.0).reshape(size, size)

    rs = np.hypot(*(x - c).T)
    ed_ring = (rs >= r_in) & (rs <= r_out)
    ed_radius = np.sqrt(np.maximum(r_in**2 + lam_l * (rs**2 - endo**2), 0))
    es_ring = (ed_radius >= r_in) & (ed_radius <= r_out) & (rs >= endo)
    X = c + (x - c) * (ed_radius / np.maximum(rs, 1e-9))[:, None]  # ED position of each pixel
    pts = x[ed_ring & (x[:, 0] % 3 == 0) & (x[:, 1] % 3 == 0)]
    refiner = DenseRefiner(0.5 * spacing, k0, image(x, 1.0, ed_ring),
                           ed_ring.reshape(size, size).astype(float), pts)
    radius = np.hypot(*(pts - c).T)
    moved = c + (pts - c) * (es_radius(radius) / radius)[:, None]
    frame, cert = image(X, 0.3, es_ring), es_ring.reshape(size, size).astype(float)
    signed, a = signed_family(k0)
    refiner.hand_off(signed, a, frame, cert, moved + np.asarray(handoff_error))
    u = (moved - c) / np.hypot(*(moved - c).T)[:, None]
    stretch = (radius / (lam_l * es_radius(radius)), es_radius(radius) / radius)
    return refiner, frame, cert, moved, u, stretch, signed


def test_refiner_keeps_the_radial_stretch_of_a_thickening_ring_after_the_hand_off():
    """After the hand-off the wave vectors fitted to the frame keep the wall's radial
    stretch where it varies across the wall (largest at the endocardium,
    :func:`_ring_at_the_hand_off`).  A single window's fit averages the stretch over the
    wall and comes out 0.11 short."""
    refiner, frame, cert, moved, u, stretch, signed = _ring_at_the_hand_off()
    _, residual = refiner.step(frame, cert, moved)
    F = np.linalg.inv(np.linalg.solve(signed, refiner.k))  # K = K_0 F^-1
    good = np.isfinite(residual)
    bias = [np.median((np.einsum("na,nab,nb->n", v, F, v) - true)[good])
            for v, true in ((u, stretch[0]), (u[:, ::-1] * [-1, 1], stretch[1]))]
    assert good.mean() > 0.9
    assert abs(bias[0]) < 0.06 and abs(bias[1]) < 0.02


def test_refiner_reaches_the_phase_pair_in_the_first_frame_after_the_hand_off():
    """No correction is carried into the first frame of the signed family, and the Gabor
    start lies off at the wall: from 0.6 px off radially, one Newton step left a median phase
    residual of 0.0074 rad (the human apical SA8: 0.13 rad); the refiner takes two there."""
    refiner, frame, cert, moved, u, _, _ = _ring_at_the_hand_off()
    placed, residual = refiner.step(frame, cert, moved + 0.6 * u)
    good = np.isfinite(residual)
    assert good.mean() > 0.9
    assert np.median(residual[good]) < 1e-3
    assert np.median(np.hypot(*(placed - moved)[good].T)) < 0.2


def test_refiner_targets_after_the_hand_off_carry_no_error_of_its_frame():
    """The hand-off resolves the signed family's sign where the points were tracked in its
    frame, here 0.8 px off the truth along both axes (the signed wave vectors): the targets
    stay those of the material, so the refiner places the points where it does after a
    hand-off from the true positions, on the material (a free offset took over the error:
    median 1.1 px off)."""
    placed = []
    for error in ((0.0, 0.0), (0.8, -0.8)):
        refiner, frame, cert, moved, _, _, _ = _ring_at_the_hand_off(handoff_error=error)
        x, residual = refiner.step(frame, cert, moved)
        placed.append(np.where(np.isfinite(residual)[:, None], x, np.nan))
    good = np.isfinite(placed[1][:, 0])
    assert good.mean() > 0.9
    assert np.nanmax(np.abs(placed[1] - placed[0])) < 1e-6
    assert np.median(np.hypot(*(placed[1] - moved)[good].T)) < 0.2


def test_local_gradients_of_an_affine_map():
    rng = np.random.default_rng(4)
    ref = rng.uniform(0, 20, (40, 2))
    grad = np.array([[1.2, -0.3], [0.25, 0.9]])
    cur = ref @ grad.T + [3.0, -1.0]
    nbr = np.argsort(np.linalg.norm(ref[:, None] - ref[None], axis=2), axis=1)[:, :8]
    use = np.ones(nbr.shape, bool)
    use[:, 5:] = rng.random((40, 3)) < 0.5  # neighborhoods of unequal size
    np.testing.assert_allclose(local_gradients(ref, cur, nbr, use),
                               np.broadcast_to(grad, (40, 2, 2)), atol=1e-9)
    # a point without neighbors (a sparse dense grid) or with collinear ones: NaN, no error
    use[0, 1:] = False
    line = np.column_stack([np.arange(40.0), 2 * np.arange(40.0)])
    assert np.isnan(local_gradients(ref, cur, nbr, use)[0]).all()
    assert np.isnan(local_gradients(line, line, nbr, np.ones(nbr.shape, bool))).all()


def test_lost_contrast_is_flagged_not_dropped(annulus):
    images = annulus["images"].copy()
    rng = np.random.default_rng(3)
    images[12:] = np.abs(1 + rng.normal(0, 1 / 14, images[12:].shape))  # tags gone
    tracks = track_plane(images, annulus["mask"], _geometry())
    assert tracks.valid[:12].mean() > 0.9
    assert tracks.valid[14:].mean() < 0.1
    assert np.all(np.isfinite(tracks.positions))


@pytest.mark.parametrize(
    "case",
    ["untagged", "untagged, tags given", "empty mask", "mask grid", "spacing too fine",
     "spacing given too fine"],
)
def test_bad_input_gets_a_clear_error(annulus, case):
    images, mask, geo = annulus["images"], annulus["mask"], _geometry()
    kwargs = {}
    if case.startswith("untagged"):
        rng = np.random.default_rng(1)
        images = np.abs(1 + rng.normal(0, 1 / 14, images.shape))
        if case.endswith("given"):
            kwargs = dict(tags=TagOptions(spacing=0.7, angles=(20.0, 110.0)))
    elif case == "empty mask":
        mask = np.zeros_like(mask)
    elif case == "mask grid":
        mask = mask[:-4]
    elif case == "spacing too fine":
        images = tagged_annulus(n_frames=2, spacing=2.2)["images"]
    else:
        kwargs = dict(tags=TagOptions(spacing=0.25, angles=(0.0, 90.0)))
    error = GeometryError if case == "mask grid" else TrackingError
    with pytest.raises(error, match="mask|tag"):
        track_plane(images, mask, geo, **kwargs)


# ------------------------------------------------------------------ phantom
@pytest.fixture(scope="module")
def phantom():
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters(
        n_sa=1, sa_base_offset=2.1, supersampling=2, slice_samples=3
    )
    return phantom_mod.simulate(params, seed=0)


@pytest.fixture(scope="module")
def phantom_tracks(phantom):
    return track_study(phantom.study)


def test_phantom_phase_maps(phantom):
    plane = phantom.study.planes[0]
    mask = plane.labels == phantom.study.myocardium_label
    _, pm = track_plane(plane.images, mask, plane.geometry, return_phase=True)
    geo, es = plane.geometry, phantom.es_frame
    rows, cols = mask.shape
    jj, ii = np.mgrid[0:rows, 0:cols]
    pix = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)
    for frame, limit in ((0, 0.2), (es, 0.35)):
        X = phantom.motion.inverse(geo.index_to_physical(pix), frame)
        inside = np.all(np.isfinite(X), axis=1)
        inside[inside] = phantom.motion.inside_myocardium(X[inside])
        truth = phantom.tag_phase(0, X[inside]) + np.pi  # dark lines at phantom phase 0
        p = pix[inside].astype(int)
        err = np.abs(wrap(pm.phase[frame][:, p[:, 1], p[:, 0]].T - truth))
        assert np.median(err) < limit, (frame, np.median(err))


def test_phantom_tracking_accuracy(phantom, phantom_tracks):
    tracks = phantom_tracks
    assert set(np.unique(tracks.plane)) == {0, 1, 2}
    errs = []
    for n in range(3):
        sel = tracks.plane == n
        truth = np.stack([
            phantom.apparent_inplane(n, tracks.pixels[0, sel], f) for f in range(tracks.n_frames)
        ])
        errs.append(np.hypot(*(tracks.pixels[:, sel] - truth).transpose(2, 0, 1))[1:].ravel())
    err = np.concatenate(errs)
    err = err[np.isfinite(err)]
    assert np.median(err) < 0.4
    assert np.percentile(err, 90) < 1.0


def test_phantom_intersections_are_found(phantom, phantom_tracks):
    found = total = 0
    for n, plane in enumerate(phantom.study.planes):
        mask = plane.labels == phantom.study.myocardium_label
        truth = phantom.tag_intersections(n, mask)
        ours = phantom_tracks.pixels[0][(phantom_tracks.plane == n)
                                        & (phantom_tracks.kind == INTERSECTION)]
        d = np.linalg.norm(truth[:, None] - ours[None], axis=2).min(axis=1)
        found += np.sum(d < 1.0)
        total += len(truth)
    assert total > 30 and found / total >= 0.8


def test_track_study_concatenates_planes(phantom, phantom_tracks):
    counts = np.bincount(phantom_tracks.plane)
    assert np.all(counts > 20)
    assert isinstance(phantom_tracks, ControlTracks)
    for n, plane in enumerate(phantom.study.planes):
        sel = phantom_tracks.plane == n
        np.testing.assert_allclose(
            plane.geometry.distance(phantom_tracks.positions[:, sel]), 0, atol=1e-9
        )


def test_phantom_dense_tracks(phantom):
    plane, es = phantom.study.planes[0], phantom.es_frame
    mask = plane.labels == phantom.study.myocardium_label
    tracks = track_plane(plane.images, mask, plane.geometry, dense_spacing=0.2)
    dense = tracks.kind == DENSE
    ed = tracks.pixels[0, dense]
    truth = np.stack([phantom.apparent_inplane(0, ed, f) for f in range(tracks.n_frames)])
    err = np.hypot(*(tracks.pixels[:, dense] - truth).transpose(2, 0, 1))[1:]
    ok = tracks.valid[1:, dense] & np.isfinite(err)
    assert tracks.valid[1:, dense].mean() > 0.9
    assert np.median(err[ok]) < 0.3 and np.percentile(err[ok], 90) < 1.0
    use = tracks.valid[es, dense] & np.all(np.isfinite(truth[es]), axis=1)
    center = np.argwhere(mask)[:, ::-1].mean(axis=0)
    ours = _transmural_slope(ed[use], tracks.pixels[es, dense][use], center)
    true = _transmural_slope(ed[use], truth[es, use], center)
    assert abs(ours - true) < 0.05, (ours, true)


def test_phantom_stripe_plane_is_tracked_along_its_normal():
    """LA stripes (tag planes normal to the long axis): one observed direction per point.

    Magnitude SPAMM with the myocardial T1 of a mouse at 7 T (tags stay above half their
    ED depth; strong fading changes the SPAMM spectrum, see the README's limitations).
    """
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters(
        n_sa=1, sa_base_offset=2.1, supersampling=2, slice_samples=3, la_tags="stripe",
        tag_model="spamm", tag_fading=1.5, la_angles_deg=(0.0,), n_frames=12,
    )
    ph = phantom_mod.simulate(params, seed=1)
    n = [p.kind for p in ph.study.planes].index("LA")
    plane = ph.study.planes[n]
    mask = plane.labels == ph.study.myocardium_label
    tracks = track_plane(plane.images, mask, plane.geometry, dense_spacing=0.3, plane_index=n)
    assert np.all(tracks.kind != INTERSECTION)
    np.testing.assert_allclose(tracks.basis[:, :, 1], 0.0)
    long_axis = ph.motion.rotation[:, 2]
    assert np.all(np.abs(tracks.basis[:, :, 0] @ long_axis) > 0.97)  # normal ~ long axis
    # phase invariance: the material at a tracked position carries the point's ED tag phase
    phase_ed = ph.tag_phase(n, tracks.ed_positions)[:, 0]
    err = np.full((11, tracks.n_points), np.nan)
    for f in range(1, 12):
        X = ph.motion.inverse(tracks.positions[f], f)
        ok = np.all(np.isfinite(X), axis=1)
        err[f - 1, ok] = np.abs(wrap(ph.tag_phase(n, X[ok])[:, 0] - phase_ed[ok]))
    err *= params.tag_spacing / (2 * np.pi) / params.pixel_spacing  # pixels along the normal
    ok = tracks.valid[1:] & np.isfinite(err)
    assert ok.mean() > 0.8
    assert np.median(err[ok]) < 0.4 and np.percentile(err[ok], 90) < 1.0


def test_human_stripe_plane_stays_on_the_material_through_the_handoff():
    """A human LA stripe plane (1.3 mm pixels, 7 mm magnitude-SPAMM stripes, T1 1 s over
    900 ms: f = 0.70 at ES): the tracker hands off to the stripes' signed family k/2, whose
    Gabor window is twice as wide, while its tracked pixels do not follow the wall's motion
    along the stripes (thickening, inward motion).  The filters' myocardium must still cover
    the moving wall: tracks stay on their ED tag phase (unwrapped: a period slip counts) and
    valid up to past ES, where a certainty of the tracked pixels alone loses most of them."""
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters.preset(
        "human", n_sa=1, la_angles_deg=(0.0,), la_tags="stripe", supersampling=2,
        slice_samples=3, n_frames=13,
    )
    ph = phantom_mod.simulate(params, seed=0)
    n = [p.kind for p in ph.study.planes].index("LA")
    plane = ph.study.planes[n]
    tracks = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                         plane.geometry, dense_spacing="auto", plane_index=n)
    frames = range(1, ph.es_frame + 4)
    f = np.exp(-(ph.motion.frame_times[frames[-1]] + params.tag_delay) / params.tag_fading)
    assert f < 0.6  # through the hand-off (below 0.8) into the signed-family regime
    phase_ed = ph.tag_phase(n, tracks.ed_positions)[:, 0]
    err = np.full((len(frames), tracks.n_points), np.nan)
    for row, t in enumerate(frames):
        X = ph.motion.inverse(tracks.positions[t], t)
        ok = np.all(np.isfinite(X), axis=1)
        err[row, ok] = np.abs(ph.tag_phase(n, X[ok])[:, 0] - phase_ed[ok])
    err *= params.tag_spacing / (2 * np.pi) / params.pixel_spacing  # pixels along the normal
    valid = tracks.valid[frames[0]:frames[-1] + 1]
    assert valid.mean(axis=1).min() > 0.9
    seen = np.isfinite(err)
    assert np.median(err[seen]) < 0.3 and np.percentile(err[seen], 90) < 1.2
    kept = track_plane(plane.images, plane.labels == ph.study.myocardium_label, plane.geometry,
                       dense_spacing="auto", plane_index=n,
                       options=TrackingOptions(handoff=False)).valid[frames[0]:frames[-1] + 1]
    assert kept.mean(axis=1).min() < 0.85  # the hand-off happened: the faded stripes lose points


def _human_slice(index=0, **changes):
    """SA slice ``index`` of the human preset (the slices above it simulated too, so its noise
    is the full study's) tracked with the dense grid: the tracks and their in-plane error
    (F, N) against where the phantom shows them, pixels (NaN out of the slab)."""
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters.preset("human", n_sa=index + 1, la_angles_deg=(),
                                                  **changes)
    ph = phantom_mod.simulate(params, seed=0)
    plane = ph.study.planes[index]
    tracks = track_plane(plane.images, plane.labels == ph.study.myocardium_label,
                         plane.geometry, dense_spacing="auto")
    truth = np.stack([ph.apparent_inplane(index, tracks.pixels[0], f)
                      for f in range(tracks.n_frames)])
    return ph, tracks, np.hypot(*(tracks.pixels - truth).transpose(2, 0, 1))


def test_apical_human_spamm_slice_keeps_its_tracks_after_end_systole():
    """The human preset's apical SA7 alone (magnitude SPAMM, T1 ~1 s, 1.3 mm pixels, wall about
    one signed-family period across): measured over the one-pixel eroded certainty of its
    tracked pixels, whose boundary grows ragged in the transition, the signed family never
    passed the hand-off test and the fading tag family's tracks ran away (0.25 of them valid
    after ES, 3.4 px off).  Its filters see the tracked myocardium uneroded."""
    ph, tracks, err = _human_slice(sa_base_offset=62.0)
    after = slice(ph.es_frame + 1, None)
    seen = np.isfinite(err[after])
    valid = tracks.valid[after] & seen
    assert valid.sum() / seen.sum() > 0.75
    assert np.median(err[after][valid]) < 1.0


def test_small_apical_slice_keeps_its_tracks_on_the_signed_family():
    """The most apical SA9 of the human preset at 1.5 mm pixels and 6 mm tags (a ring of 272
    pixels, its wall a few pixels thick, the signed family's period 5.7 px): its ED Gabor
    phases depart from the straight ED lattice at the wall's boundary, where most of its
    points lie.  The signed family's filter does not share that bias, so targets that kept
    each point's departure put a share of the points a fraction of a period off the pattern:
    the plane never passed the hand-off test and lost its tracks (0.08 of them valid after
    ES, 1.5 px off).  The targets come from the straight ED lattice."""
    ph, tracks, err = _human_slice(9, pixel_spacing=1.5, tag_spacing=6.0, image_size=(140, 140))
    after = slice(ph.es_frame + 1, None)
    seen = np.isfinite(err[after])
    valid = tracks.valid[after] & seen
    assert valid.sum() / seen.sum() > 0.75
    assert np.median(err[after][valid]) < 0.6


@pytest.mark.parametrize("tag_angle_deg", [0.0, 20.0])
def test_basal_human_slice_finds_its_tracks_again_when_its_material_returns(tag_angle_deg):
    """The human preset's basal SA0 alone: its material leaves the slab in systole (frames
    6-15 show no myocardium) and returns in diastole, with the tags faded past the tag
    family meanwhile.  Searches over a frame without tags followed the noise, and the tracks
    came back 9-10 px off (0.19 of them valid in the last third of the cycle).  The points
    hold their positions while the plane shows no tags and the hand-off is tried when the
    tags return.  With the tags at 20 degrees the plane's tag SNR is 2.55 in frame 14, one
    frame before the signed family carries the tags: the hold ended there, the faded tag
    family's searches left the material and the hand-off never passed (0.07-0.18 valid after
    it, 2-5 px off); the hold lasts until the tags are back at the contrast floor."""
    _, tracks, err = _human_slice(tag_angle_deg=tag_angle_deg)
    seen = np.isfinite(err)
    assert seen[tracks.n_frames // 3].mean() == 0  # the material left the slab
    late = slice(2 * tracks.n_frames // 3, None)
    valid = tracks.valid[late] & seen[late]
    assert valid.sum() / seen[late].sum() > 0.8
    assert np.median(err[late][valid]) < 1.0
    assert not tracks.valid[tracks.n_frames // 3].any()  # nothing observed without tags



def test_human_slice_at_snr_10_hands_off_once_the_signed_family_is_trackable():
    """The human preset's SA1 alone at SNR 10 (the low end of clinical tagged MRI): its
    signed SPAMM family passes every hand-off test in frame 5 (SNR 5.4, 1.2x the fading tag
    family's, coherence 0.74) but stayed under the fixed SNR 6 the hand-off asked for, so the
    fading tag family was tracked on, the coherence decayed and the tracks ran off (0.05-0.28
    valid after ES, 1-6 px).  The hand-off asks for the contrast floor."""
    ph, tracks, err = _human_slice(1, snr=10.0)
    after = slice(ph.es_frame + 1, None)
    seen = np.isfinite(err[after])
    valid = tracks.valid[after] & seen
    assert valid.sum() / seen.sum() > 0.8
    assert np.median(err[after][valid]) < 0.6

def test_faded_magnitude_spamm_is_tracked_on_the_signed_family():
    """Tags fading below half their ED depth: |f cos a cos b + 1 - f| has no energy left at the
    tag frequency; the tracker hands off to (k1 +- k2)/2 and stays on the material, where
    tracking the tag frequency throughout does not."""
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters(
        n_sa=1, sa_base_offset=2.1, supersampling=2, slice_samples=3, la_angles_deg=(),
        tag_model="spamm", tag_fading=0.1, tag_angle_deg=30.0,
    )
    ph = phantom_mod.simulate(params, seed=2)
    plane = ph.study.planes[0]
    assert np.exp(-ph.motion.frame_times[-1] / params.tag_fading) < 0.35  # deep in the regime
    late = slice(14, None)  # f < 0.5 from frame 12 on
    errors = {}
    for handoff in (True, False):
        tracks = track_plane(plane.images, plane.labels == 2, plane.geometry, dense_spacing=0.3,
                             options=TrackingOptions(handoff=handoff))
        truth = np.stack([ph.apparent_inplane(0, tracks.pixels[0], f)
                          for f in range(tracks.n_frames)])[late]
        err = np.hypot(*(tracks.pixels[late] - truth).transpose(2, 0, 1))
        ok = tracks.valid[late] & np.isfinite(err)
        errors[handoff] = err[ok]
        if handoff:
            assert ok.mean() > 0.7
    assert np.median(errors[True]) < 0.5
    assert np.median(errors[True]) < 0.5 * np.median(errors[False])
    assert np.percentile(errors[True], 90) < np.percentile(errors[False], 90)


def test_tracking_reports_every_frame_and_cancels_mid_plane(annulus):
    from sdm_logic.errors import CancelledError

    seen = []

    def progress(done, total):
        seen.append((done, total))
        return done < 3  # False at frame 3: cancel

    with pytest.raises(CancelledError, match="frame 3"):
        track_plane(annulus["images"], annulus["mask"], _geometry(), progress=progress)
    assert seen == [(1, 19), (2, 19), (3, 19)]


def test_saturation_tags_over_a_bright_blood_pool_never_hand_off():
    """Saturation tags have no signed SPAMM family.  In an apical mouse slice whose faded
    tags (SNR 20 at ED) lie over a bright, untagged blood pool, the signed family's filters
    reach the hand-off's SNR rule on the anatomy alone (seed 0: frame 16, without the
    coherence rule 0.67 of the late tracks valid instead of 0.95); its phases do not follow
    the ED lattice, so the tracker keeps the tags: its tracks equal those of a tracker
    without hand-off."""
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters(n_sa=1, sa_base_offset=4.9, la_angles_deg=(),
                                           snr=20.0, supersampling=2, slice_samples=3)
    ph = phantom_mod.simulate(params, seed=0)
    plane = ph.study.planes[0]
    mask = plane.labels == ph.study.myocardium_label
    tracks = [track_plane(plane.images, mask, plane.geometry, dense_spacing="auto",
                          options=TrackingOptions(handoff=handoff)) for handoff in (True, False)]
    np.testing.assert_array_equal(tracks[0].positions, tracks[1].positions)
    assert tracks[0].valid[15:].mean() > 0.9


def test_stripe_pixels_are_spread_along_the_stripes_by_their_motion_across():
    """A stripe plane's tracked pixels are copied along the stripes (never across them) in
    half-pixel steps out to the median motion they made across the stripes: the reach of the
    plane's motion, which the stripes do not observe along themselves."""
    from sdm_logic.tagging.tracking import _spread_along

    rng = np.random.default_rng(3)
    normal = 0.9 * np.array([np.cos(0.7), np.sin(0.7)])  # any length
    across = normal / np.linalg.norm(normal)
    along = np.array([-across[1], across[0]])
    points = rng.uniform(0, 50, size=(40, 2))
    motion = rng.uniform(0.5, 3.5, size=40) * rng.choice([-1.0, 1.0], size=40)
    moved = motion[:, None] * across + rng.normal(0, 5.0, size=40)[:, None] * along
    reach = np.median(np.abs(motion))
    spread = _spread_along(points, moved, normal).reshape(-1, 40, 2)
    shift = spread - points[None]
    assert np.abs(shift @ across).max() < 1e-12  # nothing moves across the stripes
    steps = np.unique(np.round(shift @ along, 9), axis=0)
    assert np.all(np.ptp(steps, axis=1) < 1e-9)  # each copy shifts every point alike
    offsets = np.sort(steps[:, 0])
    assert offsets[0] == -offsets[-1] and reach - 0.25 <= offsets[-1] <= reach + 0.25
    assert np.allclose(np.diff(offsets), 0.5) and 0.0 in offsets
    assert np.array_equal(_spread_along(points, 0.0 * moved, normal), points)


def test_tag_snr_off_the_certainty_is_no_contrast(recwarn):
    """A point whose filters gave no response (NaN amplitude, off the certainty) has tag SNR
    0, silently: the plane's median SNR, which decides the hold and the hand-off, stays a
    number (one NaN made it NaN, so a plane without tags was not held)."""
    from sdm_logic.tagging.tracking import _snr

    amp = np.array([[3.0, 4.0], [np.nan, 5.0], [0.0, 0.0], [2.0, 6.0]])
    noise = np.array([[1.0, 1.0], [1.0, 0.0]])  # (rows, cols); 0 where no pixel was averaged
    x = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [1.0, 0.0]])  # (i, j): 0 / 0 third
    snr = _snr(amp, noise, x)
    np.testing.assert_array_equal(snr, [3.0, 0.0, 0.0, 2.0])
    assert np.median(snr) == 1.0
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
