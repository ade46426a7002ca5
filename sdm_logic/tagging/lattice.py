"""The tag lattice of a tagged image: grid or stripes, from the ED spectrum.

A 1-1 SPAMM magnitude image ``|f cos(a) cos(b) + (1 - f)|`` (``a``, ``b`` the
half tag phases, ``f`` the fraction of the tagging not yet relaxed) has spectral
peaks at the tag wave vectors ``k_1``, ``k_2`` (period = tag spacing), at their
sums and differences ``k_1 +- k_2`` and second harmonics ``2 k_n``, and, where
the offset ``1 - f`` is large (blood at ED, late frames), at the signed
pattern's own ``(k_1 +- k_2) / 2``: 45 degrees off the tags at ``1/sqrt(2)`` of
their frequency.  Any of these can be the strongest peak of a whole image, so
the tags are found as a lattice:

1. every strong local maximum of the windowed power spectrum (its power over
   the median power of its frequency ring), of the whole image and of the ED
   myocardium alone, is a candidate, located to a fraction of a bin on a
   zero-padded grid;
2. candidates are ranked by their coherent amplitude over the ED myocardium,
   where the tags are freshly applied (``f`` near 1) and the fundamentals
   dominate every harmonic (by 2x or more in amplitude, in both the magnitude
   and the saturation model of SPAMM);
3. the strongest is the first tag set; the second is the strongest candidate
   that is not collinear with it and is not a harmonic of the pair it would
   form; when there is none with the strength of a tag set, the plane is
   stripe-tagged (one set).

Wave vectors are ``(k_i, k_j)`` in rad/pixel of arrays indexed ``[j, i]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft, ndimage

from ..errors import InputError, TrackingError

__all__ = ["TagLattice", "detect_lattice", "mean_spacing", "signed_family", "signed_targets",
           "straight_lattice", "wrap", "MIN_SPACING_PX"]

MIN_SPACING_PX = 3.0
"""Smallest tag spacing (pixels) a Gabor bank can resolve without aliasing."""
TAG_PEAK_RATIO = 40.0
"""Without a myocardium mask: a tag set's spectral power over the median power of its ring."""
HARMONIC_RATIO = 12.0
"""Least ring ratio of a spectral peak that is a candidate (tag set or harmonic)."""
MYOCARDIUM_SNR = 10.0
"""With a mask: least coherent tag amplitude over the myocardium, in units of the coherent
amplitude of the image noise over the same pixels (untagged myocardium: about 1-3)."""
SECOND_SET = 0.6
"""Least myocardial amplitude of a second tag set relative to the first: the sets of a grid
are equally strong, its harmonics at most ~0.45 of a set (measured on SPAMM magnitude and
saturation models, 4-12 px, SNR 8-20)."""
PARALLEL_DEG = 20.0
"""Tag sets closer than this in angle are one set (or an error when both are strong)."""
_PAD = 2  # zero padding factor of the spectrum: sub-bin peak positions
_MAX_CANDIDATES = 16


@dataclass(frozen=True)
class TagLattice:
    """Tag sets of one plane found in (or given for) its ED image.

    Attributes
    ----------
    wavevectors : ndarray of shape (D, 2)
        Tag wave vectors ``(k_i, k_j)``, rad/pixel; D = 2 for a grid, 1 for
        stripes; each in the half plane of angles [-45, 135) degrees, sorted by
        angle.
    ratios : ndarray of shape (D,)
        Spectral peak power over the median power of its frequency ring (NaN
        for sets given by the user).
    harmonics : int
        Further strong peaks of the spectrum explained as harmonics of the
        lattice (sums, differences, halves and doubles).
    source : {"detected", "given", "mixed"}
        Whether the sets were detected, given, or detected then corrected.
    """

    wavevectors: np.ndarray
    ratios: np.ndarray
    harmonics: int = 0
    source: str = "detected"

    @property
    def pattern(self) -> str:
        """``"grid"`` (two tag sets) or ``"stripe"`` (one)."""
        return "grid" if len(self.wavevectors) == 2 else "stripe"

    def spacing_px(self) -> np.ndarray:
        """Tag spacings, pixels, shape (D,)."""
        return 2 * np.pi / np.hypot(*self.wavevectors.T)

    def describe(self, spacing: np.ndarray, basis: np.ndarray) -> dict:
        """Plain-data description for reports.

        Parameters
        ----------
        spacing : ndarray of shape (2,)
            Pixel spacing ``(di, dj)``, mm.
        basis : ndarray of shape (3, 2)
            The image's ``i`` and ``j`` axes in LPS (unit columns).

        Returns
        -------
        dict
            ``pattern``; per set: ``spacing_mm``, ``spacing_px``, ``angle_deg``
            (tag normal from the image ``i`` axis toward ``j``, physical
            units), ``normal_lps`` (unit 3-vector) and ``peak_ratio``; ``source``.
        """
        kphys = self.wavevectors / np.asarray(spacing, float)
        normals = kphys / np.linalg.norm(kphys, axis=1, keepdims=True)
        lps = normals @ np.asarray(basis, float).T
        return {
            "pattern": self.pattern,
            "source": self.source,
            "spacing_mm": [round(float(s), 5) for s in 2 * np.pi / np.hypot(*kphys.T)],
            "spacing_px": [round(float(s), 4) for s in self.spacing_px()],
            "angle_deg": [round(float(np.degrees(np.arctan2(k[1], k[0]))), 3) for k in kphys],
            "normal_lps": [[round(float(c), 5) for c in n] for n in lps],
            "peak_ratio": [None if not np.isfinite(r) else round(float(r), 1)
                           for r in self.ratios],
            "harmonics": int(self.harmonics),
        }


def canonical(k: np.ndarray) -> np.ndarray:
    """Wave vectors ``(..., 2)`` flipped into the half plane of angles [-45, 135) degrees."""
    k = np.asarray(k, float)
    s = k[..., 0] + k[..., 1]
    keep = (s > 0) | ((s == 0) & (k[..., 0] > 0))
    return np.where(keep[..., None], k, -k)


def signed_family(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wave vectors of the signed SPAMM pattern of tags ``k`` (D, 2), rad/pixel.

    ``(k_1 + k_2) / 2`` and ``(k_1 - k_2) / 2`` for a grid, ``k / 2`` for
    stripes: the frequencies of ``f cos(a) cos(b) + (1 - f)`` itself, which
    carry the tags once ``f < 1/2`` (no zero crossings left, so no energy at
    ``k``).  Their phases are material like those of ``k``.

    Returns
    -------
    s : ndarray of shape (D, 2)
        The signed family, canonical half plane.
    a : ndarray of shape (D, D), int
        ``s = a k / 2``: the phases of ``s`` are ``a phi / 2`` of the phases
        ``phi`` of ``k``, up to a multiple of pi (the sign a magnitude image
        hides).
    """
    k = np.asarray(k, float)
    s = canonical(k / 2) if len(k) == 1 else canonical(
        np.array([(k[0] + k[1]) / 2, (k[0] - k[1]) / 2]))
    a = np.rint(2 * s @ np.linalg.pinv(k)).astype(int)
    return s, a


def signed_targets(
    phi: np.ndarray, a: np.ndarray, measured: np.ndarray, positions: np.ndarray, k: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Signed-family phases of points from their ED tag phases and one measurement.

    The ED tags are straight, so a point's tag phases are those of the linear
    phase ``k x + c`` of the ED lattice at its ED position plus a small local
    departure: unwrapped that way, ``a phi / 2`` is the point's signed-family
    phase up to ONE offset common to all points, a multiple of pi (the
    magnitude of any sinusoid ``cos(psi)`` has its fundamental at ``2 psi``, so
    the halved tag phase is the signed phase modulo pi; the unwrapping adds
    multiples of 2 pi per tag set).  The measurement only picks that global
    sign, the one a magnitude image hides: the one of 0 and pi nearer the
    circular mean of its differences.  No point's sign rests on its own, noisy,
    measurement, and the targets carry no error of the tracked positions the
    measurement was taken at (a free offset would take over their mean error
    along the signed wave vectors).

    Parameters
    ----------
    phi : ndarray of shape (N, D)
        The points' ED phases in the tag family, rad.
    a : ndarray of shape (D, D), int
        From :func:`signed_family`.
    measured : ndarray of shape (N, D)
        Their signed-family phases measured once (any frame, at the points'
        tracked positions), rad; NaN where not measured (left out of the
        offset and the coherence).
    positions : ndarray of shape (N, 2)
        The points' ED positions, pixels.
    k : ndarray of shape (D, 2)
        The tag family's wave vectors, rad/pixel (phases increase along them).

    Returns
    -------
    targets : ndarray of shape (N, D)
        The points' signed-family phases, rad, exact to the precision of ``phi``
        (whatever the measurement's common error, short of a quarter period).
    coherence : ndarray of shape (D,)
        Per direction the mean resultant length of ``measured - targets``, in
        [0, 1]: near 1 when the measured family carries the ED lattice, near 0
        when it shows something else (anatomy, noise).
    """
    linear, c = _lattice_fit(phi, positions, k)
    pred = (linear + c + wrap(phi - linear - c)) @ a.T / 2
    seen = np.isfinite(measured)
    diff = seen * np.exp(1j * np.where(seen, measured - pred, 0.0))
    mean = np.sum(diff, axis=0) / np.maximum(seen.sum(axis=0), 1)
    offset = np.pi * (mean.real < 0)
    return wrap(pred + offset), np.abs(mean)


def straight_lattice(phi: np.ndarray, positions: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The straight ED lattice's tag phases at points, fitted to their measured ED phases.

    ``k x + c`` with ``c`` the circular mean of ``phi - k x``: the phases the
    points carry when the ED tags are straight, without the departure of each
    point's own ED measurement.  That departure is the ED Gabor filter's bias
    (largest at the wall's boundary, where a small or thin wall puts most
    points); the tag family's later measurements share it, another family's
    filter does not, so the signed family's targets
    (:func:`signed_targets`) are derived from these phases.

    Parameters
    ----------
    phi : ndarray of shape (N, D)
        The points' measured ED tag phases, rad.
    positions : ndarray of shape (N, 2)
        Their ED positions, pixels.
    k : ndarray of shape (D, 2)
        The tag family's wave vectors, rad/pixel.

    Returns
    -------
    lattice : ndarray of shape (N, D)
        Wrapped phases ``k x + c``, rad.
    """
    linear, c = _lattice_fit(phi, positions, k)
    return wrap(linear + c)


def _lattice_fit(phi, positions, k) -> tuple[np.ndarray, np.ndarray]:
    """The straight ED lattice ``k x + c`` of points' ED phases ``phi`` (N, D): the linear
    phases ``k x`` (N, D) at ``positions`` (N, 2) and ``c`` (D,), the circular mean of
    ``phi - k x``, rad."""
    linear = np.asarray(positions, float) @ np.asarray(k, float).T
    return linear, np.angle(np.mean(np.exp(1j * (phi - linear)), axis=0))


def mean_spacing(k: np.ndarray) -> float:
    """Mean tag spacing, pixels, of tag sets with wave vectors ``k`` (D, 2), rad/pixel."""
    return float(np.mean(2 * np.pi / np.hypot(*np.asarray(k, float).T)))


def wrap(angle: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _spectrum(
    img: np.ndarray, window: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Windowed (default Hann), zero-padded power spectrum and its frequencies (rad/pixel)."""
    rows, cols = img.shape
    win = np.outer(np.hanning(rows), np.hanning(cols)) if window is None else window
    x = (img - np.sum(img * win) / np.sum(win)) * win
    shape = (_PAD * rows, _PAD * cols)
    power = np.abs(fft.fft2(x, s=shape)) ** 2
    wj = 2 * np.pi * np.fft.fftfreq(shape[0])
    wi = 2 * np.pi * np.fft.fftfreq(shape[1])
    wi, wj = np.meshgrid(wi, wj)
    return power, wi, wj


def _refine(logp: np.ndarray, j: int, i: int) -> tuple[float, float]:
    """Sub-bin offsets (di, dj) of a peak by a parabola through the log power per axis."""
    rows, cols = logp.shape
    out = []
    for lo, hi in ((logp[j, (i - 1) % cols], logp[j, (i + 1) % cols]),
                   (logp[(j - 1) % rows, i], logp[(j + 1) % rows, i])):
        curv = lo - 2 * logp[j, i] + hi
        out.append(float(np.clip(0.5 * (lo - hi) / curv, -0.5, 0.5)) if curv < 0 else 0.0)
    return out[0], out[1]


def _candidates(
    img: np.ndarray, lo_rad: float, hi_rad: float, window: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Strong spectral peaks in a band: wave vectors (C, 2) rad/pixel and ring ratios (C,)."""
    power, wi, wj = _spectrum(img, window)
    radius = np.hypot(wi, wj)
    s = wi + wj
    band = (radius >= lo_rad) & (radius <= hi_rad) & ((s > 0) | ((s == 0) & (wi > 0)))
    if not band.any():
        return np.zeros((0, 2)), np.zeros(0)
    # ring medians: bins one unpadded frequency step wide
    step = 2 * np.pi / max(img.shape)
    ring = np.round(radius / step).astype(int)
    nbins = ring[band].max() + 2
    med = np.zeros(nbins)
    for b in np.unique(ring[band]):
        sel = band & (np.abs(ring - b) <= max(1, int(0.1 * b)))
        med[b] = np.median(power[sel])
    ratio = power / np.maximum(med[np.clip(ring, 0, nbins - 1)], 1e-300)
    is_max = power == ndimage.maximum_filter(power, size=3, mode="wrap")
    flat = np.flatnonzero(band & is_max & (ratio >= HARMONIC_RATIO))
    flat = flat[np.argsort(ratio.ravel()[flat])[::-1][:_MAX_CANDIDATES]]
    logp = np.log(power + 1e-300)
    rows, cols = power.shape
    k = []
    for f in flat:
        j, i = np.unravel_index(f, power.shape)
        di, dj = _refine(logp, j, i)
        k.append([wi[j, i] + di * 2 * np.pi / cols, wj[j, i] + dj * 2 * np.pi / rows])
    return canonical(np.array(k).reshape(-1, 2)), ratio.ravel()[flat]


def _coherent_amplitude(img: np.ndarray, weight: np.ndarray, k: np.ndarray) -> np.ndarray:
    """``|sum w (I - mean_w) exp(-i k.x)| / sum w`` for wave vectors ``k`` (C, 2), shape (C,).

    The sum over pixels ``(i, j)`` is separable, ``sum_j exp(-i k_j j) sum_i u_ji
    exp(-i k_i i)`` (``u = w (I - mean_w)``, zero where ``w`` is): one small
    product instead of an exponential per pixel and wave vector.
    """
    w = np.where(weight > 0, weight, 0.0)
    total = np.sum(w)
    u = w * (img - np.sum(w * img) / total)
    rows, cols = img.shape
    along_i = np.exp(-1j * np.outer(k[:, 0], np.arange(cols)))  # (C, cols)
    along_j = np.exp(-1j * np.outer(k[:, 1], np.arange(rows)))  # (C, rows)
    return np.abs(np.einsum("cj,jc->c", along_j, u @ along_i.T)) / total


def _without_cavity(mask: np.ndarray) -> np.ndarray:
    """Hann window over the image with the LV cavity (convex hull of the wall) left out."""
    from skimage.morphology import convex_hull_image

    cavity = ndimage.binary_dilation(convex_hull_image(mask) & ~mask, iterations=2) & ~mask
    return np.outer(np.hanning(mask.shape[0]), np.hanning(mask.shape[1])) * ~cavity


def _refine_on(img: np.ndarray, weight: np.ndarray, k: np.ndarray, step: float) -> np.ndarray:
    """The wave vector near ``k`` (2,) maximizing the coherent amplitude under ``weight``.

    Parabolic fits on 3 x 3 grids of offsets, the step (rad/pixel) halved each round.
    """
    k = np.asarray(k, float)
    for _ in range(4):
        off = step * np.array([-1.0, 0.0, 1.0])
        grid = k + np.stack(np.meshgrid(off, off, indexing="ij"), -1).reshape(-1, 2)
        amp = np.log(_coherent_amplitude(img, weight, grid) + 1e-300).reshape(3, 3)
        shift = []
        for lo, mid, hi in (amp[:, 1], amp[1, :]):
            curv = lo - 2 * mid + hi
            shift.append(float(np.clip(0.5 * (lo - hi) / curv, -1, 1)) if curv < 0 else 0.0)
        k = k + step * np.array(shift)
        step /= 2
    return canonical(k)


def noise_sigma(image: np.ndarray) -> float:
    """Robust image noise standard deviation: MAD of the 2x2 checkerboard difference."""
    c = (image[:-1, :-1] - image[:-1, 1:] - image[1:, :-1] + image[1:, 1:]) / 2
    return float(1.4826 * np.median(np.abs(c - np.median(c))))


def _noise_amplitude(img: np.ndarray, weight: np.ndarray) -> float:
    """Coherent amplitude ``sigma sqrt(sum w^2) / sum w`` of white image noise (robust sigma)."""
    return float(max(noise_sigma(img), 1e-12 * np.abs(img).max(), 1e-300)
                 * np.sqrt(np.sum(weight**2)) / np.sum(weight))


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees, in [0, 90]) between the lines of two wave vectors."""
    c = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))


def _explained(q: np.ndarray, sets: list[np.ndarray], tol: float) -> bool:
    """Whether ``q`` is a lattice harmonic (+-halves, doubles, sums, differences) of ``sets``."""
    combos = []
    for a in sets:
        combos += [a, 2 * a, 0.5 * a]
    if len(sets) == 2:
        a, b = sets
        for s in (a + b, a - b):
            combos += [s, 0.5 * s]
        combos += [2 * a + b, 2 * a - b, a + 2 * b, a - 2 * b]
    c = np.array(combos)
    return bool(np.min(np.minimum(np.linalg.norm(c - q, axis=1),
                                  np.linalg.norm(c + q, axis=1))) <= tol)


def detect_lattice(
    image: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    min_spacing: float = MIN_SPACING_PX,
    max_spacing: float | None = None,
    pattern: str = "auto",
    name: str = "image",
) -> TagLattice:
    """Tag sets of a tagged ED image (module docstring).

    Parameters
    ----------
    image : ndarray of shape (rows, cols)
        End-diastolic tagged magnitude image.
    mask : ndarray of shape (rows, cols), bool, optional
        ED myocardium; ranks the peaks by their amplitude there.  Without it
        the whole image's spectral power ranks them.
    min_spacing, max_spacing : float
        Tag spacings searched, pixels; ``max_spacing`` defaults to a quarter of
        the smaller image side.
    pattern : {"auto", "grid", "stripe"}
        Expected tag pattern; "auto" decides from the spectrum.
    name : str
        Plane name for error messages.

    Returns
    -------
    TagLattice

    Raises
    ------
    TrackingError
        No tag set (untagged image or tags finer than ``min_spacing``), two
        nearly parallel tag sets, or a pattern other than the one expected.
    """
    img = _check_image(image, name)
    max_spacing = float(max_spacing or min(img.shape) / 4)
    f_lo, f_hi = 2 * np.pi / max_spacing, 2 * np.pi / min_spacing
    # harmonics lie up to sqrt(2) and 2x beyond the tag band: search there too
    band = (f_lo / 2.2, min(np.pi, 2.2 * f_hi))
    k, ratio = _candidates(img, *band)
    weight = _mask_weight(mask, img.shape)
    if mask is not None:  # the myocardium's own peaks: anatomy can bury tags in the whole image
        k_m, ratio_m = _candidates(img, *band, window=weight)
        k, ratio = np.concatenate([k, k_m]), np.concatenate([ratio, ratio_m])
    amp = _coherent_amplitude(img, weight, k) if len(k) else np.zeros(0)
    mag = np.hypot(*k.T) if len(k) else np.zeros(0)
    if mask is None:
        strength, need, what = ratio, TAG_PEAK_RATIO, "spectral peak ratio"
    else:
        strength = amp / _noise_amplitude(img, weight)
        need, what = MYOCARDIUM_SNR, "myocardial tag amplitude / noise"
    tag_band = (mag >= f_lo) & (mag <= f_hi) & (strength >= need)
    if not tag_band.any():
        finer = np.any((mag > f_hi) & (strength >= need))
        best = strength[(mag >= f_lo) & (mag <= f_hi)]
        raise TrackingError(
            f"{name}: no tag set in the ED spectrum between spacings {min_spacing:.1f} and "
            f"{max_spacing:.1f} px (best {what} {(best.max() if best.size else 0):.1f}, need "
            f"{need:.0f})"
            + ("; there are tags finer than 3 pixels: use images with finer pixels"
               if finer else "; the images look untagged")
            + ". If the tags are there, give --tag-spacing (mm) and --tag-angles (deg)"
        )
    order = np.flatnonzero(tag_band)[np.argsort(amp[tag_band])[::-1]]
    first = order[0]
    tol = 3.0 * 2 * np.pi / (_PAD * max(img.shape))
    # a second set is strong over the myocardium and over all tissue (not a sidelobe of the
    # myocardium's window shape): relative strengths under both weights
    tissue = _without_cavity(np.asarray(mask, bool)) if mask is not None else weight
    rel = np.minimum(amp / amp[first], _coherent_amplitude(img, tissue, k)
                     / _coherent_amplitude(img, tissue, k[first][None])[0])
    second = _second_set(k, rel, order, first, tol, name, img, weight)
    used = [first] + ([] if second is None else [second])
    sets = [k[c] for c in used]
    if pattern != "auto" and pattern != ("grid" if len(sets) == 2 else "stripe"):
        found = "two tag sets (a grid)" if len(sets) == 2 else "one tag set (stripes)"
        at = ", ".join(f"{_deg(s):.1f}" for s in sets)
        raise TrackingError(
            f"{name}: {found} found in the ED spectrum at {at} degrees (pixel axes), but "
            f"{pattern} tags were given; check the tag pattern of this plane"
        )
    explained = sum(_explained(k[c], sets, tol) for c in range(len(k)) if c not in used)
    if mask is not None:  # located on the whole image but the blood (its offset harmonics)
        sets = [_refine_on(img, tissue, q, 2 * np.pi / max(img.shape)) for q in sets]
    out = np.array(sets)
    idx = np.argsort(np.arctan2(out[:, 1], out[:, 0]))
    return TagLattice(out[idx], np.asarray(ratio[used])[idx], int(explained))


def _second_set(k, rel, order, first, tol, name, img, weight) -> int | None:
    """Index of the second tag set among the candidates, or None (stripes).

    Candidates are visited by decreasing myocardial amplitude; ``rel`` is their
    strength relative to the first set (the weaker of myocardium and tissue).
    A collinear one is a harmonic of the first set (or, when strong and not a
    harmonic, a second nearly parallel set: an error).  The first non-collinear
    candidate with the strength of a tag set is the second set, unless it is a
    sum, difference or half sum built on the first set and another, stronger
    candidate.
    """
    for c in order[1:]:
        angle = _angle_between(k[c], k[first])
        if rel[c] < SECOND_SET:
            continue
        if angle < PARALLEL_DEG:
            if angle > 3.0 and not _explained(k[c], [k[first]], tol) and _separate(
                k[first], k[c], img, weight
            ):
                raise TrackingError(
                    f"{name}: two nearly parallel tag sets ({_deg(k[first]):.1f} and "
                    f"{_deg(k[c]):.1f} degrees in pixel axes, {angle:.1f} apart); SDM needs a "
                    "grid of two sets at least 20 degrees apart, or one stripe set"
                )
            continue
        if not _built_on(k[c], k[first], k, rel, rel[c], tol):
            return int(c)
    return None


def _separate(a, b, img, weight) -> bool:
    """Whether two nearby wave vectors are two peaks of the amplitude under ``weight``.

    Each is moved to its local maximum first (a shoulder of one peak climbs onto
    it); two peaks stay more than 3 degrees apart and the amplitude dips between.
    """
    step = 2 * np.pi / max(img.shape)
    a, b = _refine_on(img, weight, a, step), _refine_on(img, weight, b, step)
    if _angle_between(a, b) <= 3.0:
        return False
    b = b if a @ b > 0 else -b
    peaks = _coherent_amplitude(img, weight, np.stack([a, b, (a + b) / 2]))
    return bool(peaks[2] < 0.7 * min(peaks[0], peaks[1]))


def _built_on(q, a, k, amp, amp_q, tol) -> bool:
    """Whether ``q`` is ``a +- b`` or ``(a +- b)/2`` for a candidate ``b`` stronger than ``q``."""
    for b in canonical(np.array([q - a, q + a, 2 * q - a, 2 * q + a])):
        if np.linalg.norm(b) <= tol or _angle_between(b, a) < PARALLEL_DEG:
            continue
        near = np.minimum(np.linalg.norm(k - b, axis=1), np.linalg.norm(k + b, axis=1)) <= tol
        if np.any(near & (amp > amp_q)):
            return True
    return False


def _deg(k: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(k[1], k[0])))


def _mask_weight(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """Weights of the coherent amplitude: the mask, or a Hann window over the image."""
    if mask is None or not np.any(mask):
        return np.outer(np.hanning(shape[0]), np.hanning(shape[1]))
    m = np.asarray(mask, bool)
    if m.shape != shape:
        raise InputError(f"tag detection: mask shape {m.shape} is not the image grid {shape}")
    return m.astype(float)


def _check_image(image: np.ndarray, name: str) -> np.ndarray:
    img = np.asarray(image, float)
    if img.ndim != 2 or min(img.shape) < 8:
        raise InputError(f"{name} must be a 2D image of at least 8x8 pixels, got {img.shape}")
    if not np.all(np.isfinite(img)):
        raise InputError(f"{name} contains NaN or inf values")
    return img
