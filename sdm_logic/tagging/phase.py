"""Tag phase maps of grid-tagged images from a bank of complex Gabor filters.

A 1-1 SPAMM grid modulates the magnetization with ``cos(phi_d)``, ``d = 1, 2``,
where the tag phase ``phi_d = k_d . X`` is carried by the material point ``X``.
A complex Gabor filter tuned near ``k_d`` keeps the analytic part
``exp(i phi_d)`` of that modulation; its argument is the tag phase, its modulus
the local tag amplitude.  Tags rotate and change spacing as the heart deforms, so
each direction gets a bank of filters over orientations and spacings around the
nominal one and every pixel takes the strongest (Chen et al., IEEE TMI 2010).

Pixel coordinates are ``(i, j)`` (column, row) of arrays indexed ``[j, i]``;
wave vectors are ``(k_i, k_j)`` in rad per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft

from ..errors import InputError, ParameterError, TrackingError
from .lattice import MIN_SPACING_PX, detect_lattice, wrap

__all__ = ["PhaseMap", "estimate_tag_wavevectors", "gabor_bank", "phase_maps", "wrap"]

@dataclass
class PhaseMap:
    """Wrapped tag phases and amplitudes of one or more frames.

    Attributes
    ----------
    phase : ndarray of shape (..., D, rows, cols)
        Tag phase per direction, rad in ``[-pi, pi)``; tag lines are its wraps.
    amplitude : ndarray of shape (..., D, rows, cols)
        Local tag modulation amplitude (image units); 0 where ``certainty`` is 0.
    wavevector : ndarray of shape (..., D, rows, cols, 2)
        Wave vector of the strongest filter, rad/pixel ``(k_i, k_j)``.
    """

    phase: np.ndarray
    amplitude: np.ndarray
    wavevector: np.ndarray


def _frequency_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Angular frequencies ``(w_i, w_j)`` of an FFT grid, each (rows, cols), rad/pixel."""
    wj = 2 * np.pi * np.fft.fftfreq(shape[0])
    wi = 2 * np.pi * np.fft.fftfreq(shape[1])
    return np.meshgrid(wi, wj)


def estimate_tag_wavevectors(
    image: np.ndarray,
    *,
    min_spacing: float = MIN_SPACING_PX,
    max_spacing: float | None = None,
    name: str = "image",
) -> np.ndarray:
    """Nominal tag wave vectors of a grid-tagged image from its power spectrum.

    The grid of :func:`~sdm_logic.tagging.lattice.detect_lattice` without a
    myocardium mask (the whole image's spectral power ranks the peaks).

    Parameters
    ----------
    image : ndarray of shape (rows, cols)
        An end-diastolic tagged image (tags freshly applied, highest contrast).
    min_spacing, max_spacing : float
        Range of tag spacings searched, pixels (``max_spacing`` defaults to a
        quarter of the smaller image side).
    name : str
        Name of the image in error messages.

    Returns
    -------
    k : ndarray of shape (2, 2)
        Two wave vectors ``(k_i, k_j)`` in rad/pixel, ordered by angle, each in
        the half plane ``k_i + k_j > 0`` (angles in [-45, 135) degrees): the
        sign convention of the returned phases.

    Raises
    ------
    TrackingError
        If the spectrum shows no grid (untagged image, tags finer than
        ``min_spacing`` pixels, or stripes).
    """
    lattice = detect_lattice(image, None, min_spacing=min_spacing, max_spacing=max_spacing,
                             pattern="grid", name=name)
    return lattice.wavevectors


def gabor_bank(
    wavevector: np.ndarray,
    *,
    n_orientations: int = 3,
    orientation_range: float = 20.0,
    n_spacings: int = 3,
    spacing_range: tuple[float, float] = (0.8, 1.35),
) -> np.ndarray:
    """Wave vectors of a Gabor bank around one nominal tag wave vector.

    Parameters
    ----------
    wavevector : ndarray of shape (2,)
        Nominal ``(k_i, k_j)``, rad/pixel.
    n_orientations, orientation_range : int, float
        Orientations evenly spread over ``+-orientation_range`` degrees.
    n_spacings, spacing_range : int, (float, float)
        Spacings geometrically spread over this range of the nominal spacing.

    Returns
    -------
    bank : ndarray of shape (n_orientations * n_spacings, 2)
        Wave vectors, rad/pixel.
    """
    if n_orientations < 1 or n_spacings < 1 or not 0 < spacing_range[0] <= spacing_range[1]:
        raise ParameterError("gabor_bank: need n_orientations, n_spacings >= 1 and 0 < range")
    k0 = np.asarray(wavevector, float)
    theta0, mag0 = np.arctan2(k0[1], k0[0]), np.hypot(*k0)
    half = np.deg2rad(orientation_range) if n_orientations > 1 else 0.0
    thetas = theta0 + np.linspace(-half, half, n_orientations)
    scales = np.geomspace(spacing_range[0], spacing_range[1], n_spacings)
    mags = mag0 / scales
    t, m = np.meshgrid(thetas, mags, indexing="ij")
    return np.stack([m * np.cos(t), m * np.sin(t)], axis=-1).reshape(-1, 2)


class GaborFilter:
    """Masked, normalized Gabor bank filtering of images of one shape.

    The certainty-weighted local mean is removed and the image multiplied by the
    certainty before filtering, and responses are divided by the filtered
    certainty (normalized convolution): pixels outside the certainty (blood pool,
    chest wall) neither bleed into the myocardial phase nor bias its amplitude.
    Filters are DC-free (Morlet correction).

    Parameters
    ----------
    shape : (int, int)
        Image shape (rows, cols).
    banks : sequence of ndarray of shape (K, 2)
        Wave vectors per tag direction, rad/pixel.
    sigma : float
        Gaussian envelope standard deviation, pixels.
    pad : int, optional
        Zero padding against circular wrap-around, pixels; default ``3 sigma``.
        Zero is exact when the certainty stays ``1.5 sigma`` inside the image.
    """

    def __init__(
        self, shape: tuple[int, int], banks: list[np.ndarray], sigma: float, pad: int | None = None
    ) -> None:
        if sigma <= 0.5:
            raise ParameterError(f"Gabor sigma must exceed 0.5 pixel, got {sigma:.3g}")
        self.shape = tuple(shape)
        self.sigma = float(sigma)
        self.pad = int(np.ceil(3 * sigma)) if pad is None else int(pad)
        padded = [fft.next_fast_len(n + 2 * self.pad) for n in self.shape]
        wi, wj = _frequency_grid(tuple(padded))
        self.envelope = np.exp(-0.5 * sigma**2 * (wi**2 + wj**2))
        self.banks = [np.asarray(b, float) for b in banks]
        self.responses = []
        for bank in self.banks:
            h = np.empty((len(bank), *padded))
            for n, (ki, kj) in enumerate(bank):
                shifted = np.exp(-0.5 * sigma**2 * ((wi - ki) ** 2 + (wj - kj) ** 2))
                h[n] = shifted - self.envelope * np.exp(-0.5 * sigma**2 * (ki**2 + kj**2))
            self.responses.append(h)

    def noise_amplitude(
        self, noise_sigma: float, certainty: np.ndarray | None = None
    ) -> float | np.ndarray:
        """Amplitude ``2 sigma_n sqrt(g^2 * w^2) / (g * w)`` of white noise of std ``noise_sigma``.

        ``g`` is the Gaussian envelope and ``w`` the certainty; without one
        (``w = 1``) this is the constant ``sigma_n / (sqrt(pi) sigma)``.  Where
        the certainty covers little of the window, the normalized response
        averages fewer pixels and its noise amplitude grows: the map (rows,
        cols) says by how much (infinite where the certainty is empty).
        """
        full = noise_sigma / (np.sqrt(np.pi) * self.sigma)
        if certainty is None:
            return full
        w = np.clip(certainty, 0.0, 1.0)
        den = self._crop(fft.ifft2(fft.fft2(self._pad(w)) * self.envelope).real)
        # FT of g^2 is exp(-sigma^2 |w|^2 / 4) / (4 pi sigma^2): the envelope at sigma / sqrt 2
        sq = self._crop(fft.ifft2(fft.fft2(self._pad(w * w)) * np.sqrt(self.envelope)).real)
        sq = np.maximum(sq, 0.0) / (4 * np.pi * self.sigma**2)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(den > 1e-9, 2 * noise_sigma * np.sqrt(sq) / den, np.inf)

    def _pad(self, a: np.ndarray) -> np.ndarray:
        rows, cols = self.envelope.shape
        out = np.zeros((rows, cols))
        out[self.pad : self.pad + self.shape[0], self.pad : self.pad + self.shape[1]] = a
        return out

    def _crop(self, a: np.ndarray) -> np.ndarray:
        return a[self.pad : self.pad + self.shape[0], self.pad : self.pad + self.shape[1]]

    def __call__(self, image: np.ndarray, certainty: np.ndarray | None = None) -> PhaseMap:
        """Phase map of one image, arrays of shape (D, rows, cols)."""
        w = np.ones(self.shape) if certainty is None else np.clip(certainty, 0.0, 1.0)
        wpad = self._pad(w)
        den = self._crop(fft.ifft2(fft.fft2(wpad) * self.envelope).real)
        num = self._crop(fft.ifft2(fft.fft2(self._pad(w * image)) * self.envelope).real)
        inside = den > 0.2
        mean = np.where(inside, num / np.where(inside, den, 1.0), 0.0)
        spec = fft.fft2(self._pad(w * (image - mean)))
        n_dir = len(self.banks)
        phase = np.zeros((n_dir, *self.shape))
        amp = np.zeros((n_dir, *self.shape))
        kvec = np.zeros((n_dir, *self.shape, 2))
        for d, (bank, h) in enumerate(zip(self.banks, self.responses, strict=True)):
            best = np.zeros(self.shape, complex)
            for n in range(len(bank)):
                r = self._crop(fft.ifft2(spec * h[n]))
                sel = np.abs(r) > np.abs(best)
                best[sel] = r[sel]
                kvec[d][sel] = bank[n]
            phase[d] = np.angle(best)
            amp[d] = np.where(inside, 2 * np.abs(best) / np.where(inside, den, 1.0), 0.0)
        return PhaseMap(phase=phase, amplitude=amp, wavevector=kvec)


def phase_maps(
    images: np.ndarray,
    wavevectors: np.ndarray,
    *,
    certainty: np.ndarray | None = None,
    sigma: float | None = None,
    n_orientations: int = 3,
    orientation_range: float = 20.0,
    n_spacings: int = 3,
    spacing_range: tuple[float, float] = (0.8, 1.35),
) -> PhaseMap:
    """Tag phase maps of a cine by Gabor-bank filtering.

    Parameters
    ----------
    images : ndarray of shape (F, rows, cols) or (rows, cols)
        Tagged magnitude images.
    wavevectors : ndarray of shape (D, 2)
        Nominal tag wave vectors, rad/pixel (see :func:`estimate_tag_wavevectors`).
    certainty : ndarray of shape (rows, cols) or like ``images``, optional
        Weights in [0, 1] of the pixels allowed into the filters (e.g. the
        myocardium); everything by default.
    sigma : float, optional
        Gaussian envelope, pixels; default 0.5 nominal tag spacings.
    n_orientations, orientation_range, n_spacings, spacing_range
        Bank layout, see :func:`gabor_bank`.

    Returns
    -------
    PhaseMap
        Arrays of shape (F, D, rows, cols) (or (D, rows, cols) for one image).
    """
    imgs = np.asarray(images, float)
    single = imgs.ndim == 2
    imgs = imgs[None] if single else imgs
    if imgs.ndim != 3:
        raise InputError(f"images must be (frames, rows, cols), got shape {imgs.shape}")
    kv = np.asarray(wavevectors, float).reshape(-1, 2)
    spacing = 2 * np.pi / np.hypot(kv[:, 0], kv[:, 1])
    if np.any(spacing < MIN_SPACING_PX):
        raise TrackingError(
            f"tag spacing {spacing.min():.2f} px is below the {MIN_SPACING_PX:.0f}-pixel "
            "minimum these images can support; give the spacing in mm of the acquisition"
        )
    sigma = float(sigma if sigma is not None else 0.5 * spacing.mean())
    banks = [
        gabor_bank(
            k,
            n_orientations=n_orientations,
            orientation_range=orientation_range,
            n_spacings=n_spacings,
            spacing_range=spacing_range,
        )
        for k in kv
    ]
    filt = GaborFilter(imgs.shape[1:], banks, sigma)
    cert = None if certainty is None else np.broadcast_to(certainty, imgs.shape)
    maps = [filt(im, None if cert is None else cert[f]) for f, im in enumerate(imgs)]
    out = PhaseMap(*(np.stack([getattr(m, a) for m in maps]) for a in PhaseMap.__annotations__))
    if single:
        out = PhaseMap(out.phase[0], out.amplitude[0], out.wavevector[0])
    return out
