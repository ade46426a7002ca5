"""The myocardium certainty of the local tag fits, completed up to the blood pool's edge.

The tracked myocardium of a frame (the ED myocardial pixels carried by the Gabor
dense field, :func:`~sdm_logic.tagging.tracking.track_plane`) lags the true
endocardium at end-systole: the Gabor phase is biased where the wall truncates
its window, outward at the endocardium, so the tracked pixels sit up to a pixel
outside their true positions and the innermost one or two pixel rings of the
thickened wall are not in the certainty.  The local tag-model fits
(:mod:`.refine`) of the endocardial points then see a one-sided window, which
carries the same outward bias into the refined tracks (the wall thickening is
under-reported).  Here the pixels between the tracked myocardium and the blood
pool that it encloses (the cavity of a short-axis slice) are added back where the
image says they are myocardium: the image low-passed over the tag period (which
removes the tag modulation) is closer there to the myocardium's mean level than
to the blood's.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .harp import dilate
from .refine import MAX_JUMP_TAGS

__all__ = ["CAVITY_REACH_TAGS", "complete_to_cavity"]

CAVITY_REACH_TAGS = MAX_JUMP_TAGS
"""Farthest pixel from the tracked myocardium that may be added, tag spacings (the
largest correction the local tag fits accept, ``DenseRefiner``'s ``max_jump``)."""
_CONTRAST = 6.0  # least |blood - myocardium| level difference, low-passed noise sigmas


def complete_to_cavity(
    image: np.ndarray, certainty: np.ndarray, spacing: float, noise: float
) -> np.ndarray:
    """Add to a myocardium certainty the enclosed pixels the image shows as myocardium.

    Parameters
    ----------
    image : ndarray of shape (rows, cols)
        The tagged frame.
    certainty : ndarray of shape (rows, cols)
        Tracked myocardium, weights in [0, 1] (> 0: myocardium).
    spacing : float
        Tag spacing, pixels: the low-pass (Gaussian of half a spacing) and the
        reach (:data:`CAVITY_REACH_TAGS` spacings) scale with it.
    noise : float
        Standard deviation of the image noise, image units.

    Returns
    -------
    certainty : ndarray of shape (rows, cols)
        ``certainty`` raised, at the pixels in a hole of the tracked myocardium
        (the cavity it encloses) within the reach of it, to the fraction of the
        pixel on the myocardium side of the blood pool's edge (sub-pixel,
        :func:`_myocardium_fraction`): where the low-passed intensity is
        half-way between the myocardium's mean (over the tracked wall within a
        spacing of the hole) and the blood's (the hole's pixels farther than
        twice the reach from the myocardium).  Unchanged when no hole holds
        such blood, or when blood and myocardium levels differ by less than
        ``_CONTRAST`` noise standard deviations of the low-passed image.
    """
    myo = certainty > 0
    hole = ndimage.binary_fill_holes(myo) & ~myo
    if not hole.any():
        return certainty
    img = np.asarray(image, float)
    dist = ndimage.distance_transform_edt(~myo)
    reach = CAVITY_REACH_TAGS * spacing
    core = hole & (dist > 2 * reach)  # blood however far the tracked wall lags
    if core.sum() < np.pi * reach**2:  # too little blood to compare with
        return certainty
    # the myocardium's level beside the cavity: its mean over one tag period of wall
    wall = myo & dilate(hole, spacing)
    b, m = float(np.mean(img[core])), float(np.mean(img[wall]))
    sigma = 0.5 * spacing  # the tag fundamental is attenuated to exp(-pi^2 / 2) < 1 %
    if abs(b - m) < _CONTRAST * noise / (2 * np.sqrt(np.pi) * sigma):
        return certainty
    near = hole & (dist <= reach)
    return np.maximum(certainty, _myocardium_fraction(img, sigma, hole, near, b, m))


def _myocardium_fraction(image, sigma, hole, near, blood, myo) -> np.ndarray:
    """Fraction (rows, cols) of each pixel of ``near`` on the myocardium side of the edge.

    ``sigma`` is the low-pass (pixels), ``hole`` the cavity the tracked myocardium
    encloses, ``near`` its pixels within reach of it, ``blood`` and ``myo`` the two
    mean levels.

    The edge is the half-way level between the blood and myocardium means of the
    low-passed image, with its sub-pixel distance from a pixel center
    ``(level - low) / |grad low|``, moved outward by ``sigma^2 / (2 R)`` (the
    half-way contour of a blurred disk of radius ``R`` lies that far inside the
    disk; ``R`` from the area of the blood pool).
    """
    side = np.sign(blood - myo)
    low = ndimage.gaussian_filter(image, sigma, mode="nearest")
    slope = ndimage.gaussian_gradient_magnitude(image, sigma, mode="nearest")
    into_blood = side * (low - 0.5 * (blood + myo)) / np.maximum(slope, 1e-12 * abs(blood - myo))
    radius = np.sqrt(max(np.count_nonzero(hole & (into_blood > 0)), 1) / np.pi)
    fraction = np.clip(0.5 - into_blood - sigma**2 / (2 * radius), 0.0, 1.0)
    return np.where(near, fraction, 0.0)
