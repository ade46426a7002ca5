"""Imaging planes, SPAMM tag patterns and tagged-MRI image formation.

Signal model per material sample (normalized so untagged myocardium = 1).
Each plane carries one (stripes) or two orthogonal (grid) tag sets applied at
ED, with unit in-plane normals ``n_k`` and the tag phase
``phi_k = 2 pi n_k . (X - origin) / tag_spacing`` (dark tag lines at
``phi_k = 0 mod 2 pi``, ``tag_spacing`` apart; the second grid set may have
its own ``second_tag_spacing``).  The tagged longitudinal
magnetisation ``g`` of an ED point depends on ``tag_model``:

- ``"raised_cosine"`` (default): ``g = prod_k (1 - cos phi_k) / 2`` in [0, 1].
- ``"spamm"``: the signed 1-1 SPAMM magnetisation
  ``g = prod_k cos psi_k`` in [-1, 1] with ``psi_k = pi d_k / tag_spacing - pi / 2``
  (``d_k = n_k . (X - origin)``; i.e. ``cos psi_k = sin(phi_k / 2)``), so
  that ``|g|`` has its dark lines ``tag_spacing`` apart at the same places.
  Note ``g_raised_cosine = g_spamm ** 2``.

Both recover as ``m = 1 - (1 - g) f = f g + (1 - f)`` with
``f = exp(-t / tag_fading)`` (effective T1 including readout saturation;
``t`` = frame time + ``tag_delay``, the time from the tagging pulses to the
first frame): for ``"spamm"`` with a grid ``f cos psi_1 cos psi_2 + (1 - f)``,
with stripes ``f cos psi_1 + (1 - f)``.  Myocardium carries ``g`` of its ED material point
(``X = phi_t^{-1}(x)``); the blood pool is tagged at ED at the pixel and
relaxes faster, ``f_blood = f exp(-t / blood_washout)`` (inflow of untagged
blood: the blood tag offset ``1 - f_blood`` grows quickly); static chest-wall
tissue beyond ``chest_gap`` outside the ED epicardium and the dark
lung/pericardial gap are Eulerian and keep their tags.  Each pixel averages
the signed ``m`` times the tissue signal over ``supersampling^2`` in-plane
samples times ``slice_samples`` samples through a rectangular slice profile
(partial volume of the complex voxel signal), then a Gaussian point-spread
blur of ``psf_sigma`` pixels is applied, complex Gaussian noise
(``sigma = myocardium_signal / snr`` per channel) is added and the image is
its magnitude (Rician).  For ``"spamm"`` the noise-free image is therefore
``|f g + (1 - f)|`` times the tissue signal (magnitude SPAMM, whose spectrum
has peaks at the tag frequency and at ``k_1 +- k_2`` once ``f < 1``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter

from ..imageio import BLOOD_POOL, MYOCARDIUM, CinePlane, PlaneGeometry
from .motion import LVMotion
from .parameters import PhantomParameters

__all__ = ["TagPattern", "plane_geometries", "tag_pattern", "render_planes", "ed_labels"]

DYNAMIC_MARGIN_PX = 0.2
"""Band (pixels) beyond the largest outward wall motion that is recomputed every frame."""


@dataclass(frozen=True)
class TagPattern:
    """SPAMM tag sets of one imaging plane: one (stripes) or two orthogonal (grid).

    Attributes
    ----------
    directions : ndarray of shape (K, 3)
        Unit tag-plane normals (in-plane at ED), ``K = 2`` for a grid and 1
        for stripes.
    origin : ndarray of shape (3,)
        A point on a dark tag line of every set (phase 0), mm LPS.
    spacing : float or ndarray of shape (K,)
        Tag period (distance between dark lines), mm; one per set when the
        sets differ.
    model : {"raised_cosine", "spamm"}, default "raised_cosine"
        Magnetisation model (module docstring).
    """

    directions: np.ndarray
    origin: np.ndarray
    spacing: float | np.ndarray
    model: str = "raised_cosine"

    @property
    def n_sets(self) -> int:
        """Number of tag sets: 2 for a grid, 1 for stripes."""
        return len(self.directions)

    @property
    def spacings(self) -> np.ndarray:
        """Tag period of every set, mm, shape (K,)."""
        return np.broadcast_to(np.asarray(self.spacing, float), (self.n_sets,))

    def phase(self, X: np.ndarray) -> np.ndarray:
        """Unwrapped tag phases ``(..., K)`` (rad) carried by ED material points ``X (..., 3)``."""
        return (2 * np.pi / self.spacing) * (
            (np.asarray(X, float) - self.origin) @ self.directions.T
        )

    def magnetisation(self, X: np.ndarray) -> np.ndarray:
        """Tagged longitudinal magnetisation ``g`` at ED points, shape (...).

        In [0, 1] for ``"raised_cosine"``, signed in [-1, 1] for ``"spamm"``.
        """
        ph = self.phase(X)
        if self.model == "spamm":
            return np.prod(np.sin(0.5 * ph), axis=-1)
        if self.n_sets == 2:
            return 0.25 * (1 - np.cos(ph[..., 0])) * (1 - np.cos(ph[..., 1]))
        return 0.5 * (1 - np.cos(ph[..., 0]))

    def to_local(self, motion: LVMotion) -> TagPattern:
        """The same pattern in the local frame of ``motion``."""
        return TagPattern(
            self.directions @ motion.rotation, motion.to_local(self.origin), self.spacing,
            self.model,
        )


def plane_geometries(
    params: PhantomParameters, motion: LVMotion
) -> list[tuple[PlaneGeometry, str, str]]:
    """SA planes (base to apex, normal toward the apex) then the LA planes.

    Returns
    -------
    planes : list of (PlaneGeometry, kind, name)
        ``SA0..SA{n-1}``, then ``LA1..LA{m}`` at ``params.la_view_angles``
        about the long axis from the septal 4-chamber view (angle 0: long
        axis and septum); image ``j`` runs base -> apex in every LA plane.
    """
    p, m = params, motion
    rows, cols = p.image_size
    sp = p.pixel_spacing
    ex, ey, ez = m.rotation.T
    out = []
    n = -ez
    post = np.array([0.0, 1.0, 0.0])
    j = post - (post @ n) * n
    j /= np.linalg.norm(j)
    i = np.cross(j, n)
    direction = np.column_stack([i, j, n])
    for k in range(p.n_sa):
        z = m.z_base - p.sa_base_offset - k * p.sa_spacing
        center = m.origin + z * ez
        origin = center - 0.5 * sp * ((cols - 1) * i + (rows - 1) * j)
        geo = PlaneGeometry(origin, direction, (sp, sp), p.sa_thickness)
        out.append((geo, "SA", f"SA{k}"))
    septum = np.deg2rad(-60.0)  # septal center: 60 deg from the insertion, away from the free wall
    for k, view in enumerate(p.la_view_angles, start=1):
        ang = septum + np.deg2rad(view)
        i = np.cos(ang) * ex + np.sin(ang) * ey
        j = -ez
        direction = np.column_stack([i, j, np.cross(i, j)])
        origin = np.asarray(p.heart_center, float) - 0.5 * sp * ((cols - 1) * i + (rows - 1) * j)
        out.append((PlaneGeometry(origin, direction, (sp, sp), p.la_thickness), "LA", f"LA{k}"))
    return out


def tag_pattern(
    params: PhantomParameters,
    geometry: PlaneGeometry,
    kind: Literal["SA", "LA"],
    long_axis: np.ndarray,
) -> TagPattern:
    """Tag sets of a plane of ``kind`` (``"SA"`` or ``"LA"``).

    Grid: the image axes rotated by ``params.tag_angle(kind)``, periods
    ``tag_spacing`` and ``second_tag_spacing`` (if set).  Stripes: the
    first of these directions in SA planes; in LA planes the in-plane
    projection of the long axis (tag planes normal to the long axis).
    """
    a = np.deg2rad(params.tag_angle(kind))
    i, j = geometry.basis.T
    dirs = np.stack([np.cos(a) * i + np.sin(a) * j, -np.sin(a) * i + np.cos(a) * j])
    if params.tag_layout(kind) == "stripe" and kind == "LA":
        k = geometry.basis @ (geometry.basis.T @ long_axis)
        dirs = (k / np.linalg.norm(k))[None]
    elif params.tag_layout(kind) == "stripe":
        dirs = dirs[:1]
    spacing = params.tag_spacing
    if len(dirs) == 2 and params.second_tag_spacing is not None:
        spacing = np.array([params.tag_spacing, params.second_tag_spacing])
    return TagPattern(dirs, np.asarray(params.heart_center, float), spacing, params.tag_model)


def _pixel_centers(geometry: PlaneGeometry, shape: tuple[int, int]) -> np.ndarray:
    rows, cols = shape
    jj, ii = np.mgrid[0:rows, 0:cols]
    return geometry.index_to_physical(np.stack([ii, jj], axis=-1).astype(float))


def ed_labels(motion: LVMotion, geometry: PlaneGeometry, shape: tuple[int, int]) -> np.ndarray:
    """ED label map ``(rows, cols)``: a pixel is labeled by its center on the slice center."""
    c = _pixel_centers(geometry, shape)
    lab = np.zeros(shape, np.int16)
    lab[motion.inside_cavity(c)] = BLOOD_POOL
    lab[motion.inside_myocardium(c)] = MYOCARDIUM
    return lab


def _samples(params: PhantomParameters, geometry: PlaneGeometry) -> np.ndarray:
    """Sample points ``(rows*cols, S, 3)`` of every pixel (in-plane x through-slice)."""
    ss, ns = params.supersampling, params.slice_samples
    off = (np.arange(ss) + 0.5) / ss - 0.5
    oi, oj = np.meshgrid(off, off, indexing="ij")
    inplane = (np.stack([oi.ravel(), oj.ravel()], -1) * geometry.spacing) @ geometry.basis.T
    through = ((np.arange(ns) + 0.5) / ns - 0.5) * geometry.thickness
    offsets = (inplane[:, None, :] + through[None, :, None] * geometry.normal).reshape(-1, 3)
    centers = _pixel_centers(geometry, params.image_size).reshape(-1, 1, 3)
    return centers + offsets


def _envelope_distance(motion: LVMotion, X: np.ndarray) -> np.ndarray:
    """Approximate signed distance (mm) outside the ED heart (epicardium and base plane)."""
    q = motion.to_local(X)
    u, cm = motion._prolate(q[..., 0], q[..., 1], q[..., 2])
    lam, lam_epi = np.arccosh(u), np.arccosh(motion.u_epi)
    h = motion.d * np.sqrt(u * u - cm * cm)  # metric factor of lam
    return np.maximum((lam - lam_epi) * h, q[..., 2] - motion.z_base)


def _dynamic_signal(
    params: PhantomParameters,
    motion: LVMotion,
    tags_local: TagPattern,
    q: np.ndarray,
    g_x: np.ndarray,
    chest: np.ndarray,
    frame: int,
) -> np.ndarray:
    """Noise-free signal of dynamic samples (local coordinates ``q (N, 3)``) at ``frame``."""
    p, m = params, motion
    t = m.frame_times[frame] + p.tag_delay  # time since the tagging pulses
    st = m._states[frame]
    fade = np.exp(-t / p.tag_fading)
    q_ref, U, ue = m._inverse_local(q, st)
    u_ref, _ = m._prolate(q_ref[:, 0], q_ref[:, 1], q_ref[:, 2])
    myo = (U >= ue) & (u_ref <= m.u_epi) & (q_ref[:, 2] <= m.z_base)
    cmb = -m.z_base / (m.d * m.u_endo)
    z_top = m.z_apex + st.c * (-m.d * ue * cmb - st.z_pole)
    cavity = (U < ue) & (q[:, 2] <= z_top)
    g_myo = tags_local.magnetisation(q_ref[myo])
    rho = np.where(chest, p.chest_signal, p.lung_signal)
    sig = rho * (1 - (1 - g_x) * fade)
    sig[cavity] = p.blood_signal * (1 - (1 - g_x[cavity]) * fade * np.exp(-t / p.blood_washout))
    sig[myo] = p.myocardium_signal * (1 - (1 - g_myo) * fade)
    return sig


def _bulge(motion: LVMotion) -> float:
    """Largest distance (mm) the wall moves outside the ED heart over the cycle."""
    X = motion.epi_surface.points
    out = [_envelope_distance(motion, motion.forward(X, f)) for f in range(len(motion.frame_times))]
    return max(0.0, float(np.max(out)))


def render_planes(
    params: PhantomParameters,
    motion: LVMotion,
    planes: list[tuple[PlaneGeometry, str, str]],
    tags: list[TagPattern],
    rng: np.random.Generator,
    progress: Callable[[int, int], None] | None = None,
) -> list[CinePlane]:
    """Simulate the tagged cine images of every plane (module docstring).

    Returns
    -------
    planes : list of CinePlane
        Images ``(F, rows, cols)`` float32 with ED labels.
    """
    p = params
    rows, cols = p.image_size
    n_frames = len(motion.frame_times)
    fades = np.exp(-(motion.frame_times + p.tag_delay) / p.tag_fading)
    total, done = len(planes) * n_frames, 0
    reach = _bulge(motion) + DYNAMIC_MARGIN_PX * p.pixel_spacing
    out = []
    for (geo, kind, name), tag in zip(planes, tags, strict=True):
        X = _samples(p, geo)
        S = X.shape[1]
        dist = _envelope_distance(motion, X)
        dynamic = dist <= reach
        rho = np.where(dist > p.chest_gap, p.chest_signal, p.lung_signal)
        static_w = np.where(dynamic, 0.0, rho / S)
        g_all = tag.magnetisation(X)
        A = static_w.sum(1)
        B = (static_w * (1 - g_all)).sum(1)
        pix = np.nonzero(dynamic)[0]
        qd, gd, chest = motion.to_local(X[dynamic]), g_all[dynamic], dist[dynamic] > p.chest_gap
        local_tag = tag.to_local(motion)
        images = np.empty((n_frames, rows, cols), np.float32)
        sigma = p.myocardium_signal / p.snr
        for f in range(n_frames):
            dyn = _dynamic_signal(p, motion, local_tag, qd, gd, chest, f)
            img = A - fades[f] * B + np.bincount(pix, weights=dyn, minlength=rows * cols) / S
            img = img.reshape(rows, cols)
            if p.psf_sigma > 0:
                img = gaussian_filter(img, p.psf_sigma, mode="nearest")
            noise = rng.normal(0.0, sigma, (2, rows, cols))
            images[f] = np.hypot(img + noise[0], noise[1])
            done += 1
            if progress is not None:
                progress(done, total)
        out.append(CinePlane(images, geo, ed_labels(motion, geo, (rows, cols)), kind, name))
    return out
