"""The fit certainty completed up to the blood pool's edge (sdm_logic.tagging.cavity)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from sdm_logic.tagging import track_plane
from sdm_logic.tagging.cavity import complete_to_cavity


def _disk_fraction(shape, center, radius, ss=8) -> np.ndarray:
    """Area fraction (rows, cols) of every pixel inside a disk (supersampled)."""
    rows, cols = shape
    jj, ii = np.mgrid[0:rows, 0:cols].astype(float)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    frac = np.zeros(shape)
    for a in off:
        for b in off:
            frac += np.hypot(ii + a - center[0], jj + b - center[1]) <= radius
    return frac / ss**2


def _tagged_annulus(r_endo, blood, rng, *, spacing=7.0, noise=0.067, r_epi=26.0, f=0.75):
    """Magnitude 1-1 SPAMM myocardium (an annulus, tagged fraction ``f``, as at end-systole
    in the mouse phantom) around a flat blood pool of level ``blood``."""
    shape, center = (80, 80), np.array([40.3, 39.6])
    jj, ii = np.mgrid[0:80, 0:80].astype(float)
    k = np.pi / spacing  # |cos| has the period of the tag spacing
    tags = np.abs(f * np.cos(k * (ii + jj) / np.sqrt(2)) * np.cos(k * (ii - jj) / np.sqrt(2))
                  + 1 - f)
    myo = _disk_fraction(shape, center, r_epi) - _disk_fraction(shape, center, r_endo)
    pool = _disk_fraction(shape, center, r_endo)
    image = ndimage.gaussian_filter(myo * tags + pool * blood, 0.5)
    image = image + noise * rng.standard_normal(shape)
    return image, myo, pool, center


@pytest.mark.parametrize(
    ("r_endo", "blood", "tol"),
    # tol, pixels: the tracked ring lags by 1.6; dark blood has half the contrast
    [(9.0, 1.2, 0.3), (14.0, 1.2, 0.3), (9.0, 0.0, 0.7), (14.0, 0.0, 0.7)],
    ids=["bright-9px", "bright-14px", "dark-9px", "dark-14px"],
)
def test_completed_certainty_reaches_the_true_endocardium(r_endo, blood, tol, rng):
    image, myo, pool, center = _tagged_annulus(r_endo, blood, rng)
    lagging = (myo > 0.5) & (_disk_fraction(myo.shape, center, r_endo + 1.6) < 0.5)
    out = complete_to_cavity(image, lagging.astype(float), 7.0, 0.067)
    assert np.all(out[lagging] == 1.0)
    # the weight added in the hole of the tracked ring is the true myocardium there
    hole = ndimage.binary_fill_holes(lagging) & ~lagging
    assert np.sum(myo[hole]) > 50
    r_found = np.sqrt((hole.sum() - np.sum(out[hole])) / np.pi)
    r_true = np.sqrt(np.sum(pool[hole]) / np.pi)
    assert abs(r_found - r_true) < tol, (r_found, r_true)
    # no weight deep in the blood pool
    assert np.all(out[_disk_fraction(myo.shape, center, r_endo - 1.5) > 0.99] == 0)


def test_certainty_unchanged_without_contrast_or_cavity(rng):
    image, myo, _, center = _tagged_annulus(12.0, 0.37, rng)  # blood at the myocardium's mean
    lagging = (myo > 0.5) & (_disk_fraction(myo.shape, center, 13.6) < 0.5)
    np.testing.assert_array_equal(complete_to_cavity(image, lagging.astype(float), 7.0, 0.067),
                                  lagging.astype(float))
    open_ring = lagging.copy()
    open_ring[:, 38:43] = False  # a cut wall (a long-axis view): no enclosed cavity
    np.testing.assert_array_equal(complete_to_cavity(image, open_ring.astype(float), 7.0, 0.067),
                                  open_ring.astype(float))


def test_phantom_endocardial_tracks_follow_the_thickening():
    """Mid-ventricular SA plane at end-systole: the endocardial third of the tracks is not
    pushed outward (the certainty of the Gabor dense field alone: +0.31 px)."""
    phantom_mod = pytest.importorskip("sdm_logic.phantom")
    params = phantom_mod.PhantomParameters(
        n_sa=1, sa_base_offset=2.5, supersampling=2, slice_samples=3, sa_tag_angle_deg=45.0,
    )
    ph = phantom_mod.simulate(params, seed=0)
    plane, es = ph.study.planes[0], ph.es_frame
    mask = plane.labels == ph.study.myocardium_label
    tracks = track_plane(plane.images[: es + 1], mask, plane.geometry, dense_spacing="auto")
    ed = tracks.pixels[0]
    radial = ed - np.argwhere(mask)[:, ::-1].mean(axis=0)
    radial /= np.hypot(*radial.T)[:, None]
    err = np.sum((tracks.pixels[es] - ph.apparent_inplane(0, ed, es)) * radial, axis=1)
    w = ph.motion.wall_coordinates(tracks.ed_positions)[0]
    endo = tracks.valid[es] & np.isfinite(err) & (w < 1 / 3)
    mid = tracks.valid[es] & np.isfinite(err) & (w >= 1 / 3) & (w < 2 / 3)
    assert endo.sum() > 30
    assert np.mean(err[endo]) < 0.27, np.mean(err[endo])
    assert abs(np.mean(err[mid])) < 0.1
