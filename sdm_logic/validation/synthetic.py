"""Synthetic LV volume model, random global motions and corrupted control points."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["LVShape", "SyntheticLV", "Perturbation", "synthetic_lv", "random_motions"]


@dataclass(frozen=True)
class LVShape:
    """Geometry of the synthetic LV volume (mouse size), mm.

    Attributes
    ----------
    endo_radius, endo_length : float
        Short (equatorial) and long (equator-to-apex) semi-axes of the endocardium.
    epi_radius, epi_length : float
        The same for the epicardium; the base plane is the equator, z = 0.
    spacing : float
        Distance between SA slices, between rings and between points on a ring.
    control_fraction : float
        Fraction of SA slices whose points are all control points.
    """

    endo_radius: float = 1.8
    endo_length: float = 5.0
    epi_radius: float = 2.8
    epi_length: float = 6.0
    spacing: float = 0.4
    control_fraction: float = 0.2


@dataclass(frozen=True)
class SyntheticLV:
    """Points of the synthetic LV model.

    Attributes
    ----------
    points : ndarray of shape (n, 3)
        Reference positions, mm; long axis = z, apex at ``z = -epi_length``.
    slice_of : ndarray of shape (n,), int
        SA slice of every point (0 = base).
    slice_z : ndarray of shape (L,)
        Height of every SA slice, mm.
    control_slices : ndarray of shape (c,), int
        Slices whose points are the control points.
    control_idx : ndarray of shape (m,), int
        Indices of the control points.
    evaluation_idx : ndarray of shape (n - m,), int
        Indices of all other points (where errors are measured).
    """

    points: np.ndarray
    slice_of: np.ndarray
    slice_z: np.ndarray
    control_slices: np.ndarray
    control_idx: np.ndarray
    evaluation_idx: np.ndarray


def synthetic_lv(shape: LVShape | None = None) -> SyntheticLV:
    """Build the synthetic LV volume model (module docstring).

    Parameters
    ----------
    shape : LVShape, optional
        Geometry; default a mouse LV (``LVShape()``).

    Returns
    -------
    SyntheticLV
    """
    s = LVShape() if shape is None else shape
    if not (0 < s.endo_radius < s.epi_radius and 0 < s.endo_length < s.epi_length):
        raise ParameterError(
            "LVShape: need 0 < endo_radius < epi_radius, 0 < endo_length < epi_length"
        )
    if not 0 < s.spacing < s.epi_radius - s.endo_radius:
        raise ParameterError("LVShape.spacing must be positive and below the wall thickness (mm)")
    if not 0 < s.control_fraction < 1:
        raise ParameterError("LVShape.control_fraction must lie in (0, 1)")
    slice_z = -np.arange(0.0, s.epi_length - 0.5 * s.spacing, s.spacing)
    pts, slice_of = [], []
    for k, z in enumerate(slice_z):
        r_epi = s.epi_radius * math.sqrt(1 - (z / s.epi_length) ** 2)
        r_endo = s.endo_radius * math.sqrt(max(0.0, 1 - (z / s.endo_length) ** 2))
        n_rings = max(1, round((r_epi - r_endo) / s.spacing)) + 1
        for rho in np.linspace(r_endo, r_epi, n_rings):
            n_theta = max(1, round(2 * math.pi * rho / s.spacing))
            theta = 2 * math.pi * np.arange(n_theta) / n_theta
            ring = np.column_stack([rho * np.cos(theta), rho * np.sin(theta), np.full(n_theta, z)])
            pts.append(ring)
            slice_of.append(np.full(n_theta, k))
    points = np.concatenate(pts)
    slice_of = np.concatenate(slice_of)
    n_slices = len(slice_z)
    step = max(1, round(1 / s.control_fraction))
    control_slices = np.arange(n_slices)[step // 2 :: step]
    is_control = np.isin(slice_of, control_slices)
    return SyntheticLV(
        points=points,
        slice_of=slice_of,
        slice_z=slice_z,
        control_slices=control_slices,
        control_idx=np.flatnonzero(is_control),
        evaluation_idx=np.flatnonzero(~is_control),
    )


@dataclass(frozen=True)
class Perturbation:
    """Ranges of the random global transformations and gross errors.

    Attributes
    ----------
    radial_scale, long_scale : tuple of float
        Uniform ranges of the radial and longitudinal scale factors.
    twist_deg : float
        Total apex-to-base twist uniform in ``[-twist_deg, twist_deg]``, degrees.
    rotation_deg : float
        Rotation angle uniform in ``[0, rotation_deg]`` about a random axis, degrees.
    translation : float
        Each translation component uniform in ``[-translation, translation]``, mm.
    outlier_range : tuple of float
        Length of a gross error, uniform in this range times the median
        neighbor distance.
    """

    radial_scale: tuple[float, float] = (0.75, 1.0)
    long_scale: tuple[float, float] = (0.85, 1.0)
    twist_deg: float = 20.0
    rotation_deg: float = 15.0
    translation: float = 0.5
    outlier_range: tuple[float, float] = (5.0, 10.0)


def _rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (S, 3, 3) about unit axes (S, 3) by angles (S,) (Rodrigues)."""
    x, y, z = axis.T
    Kx = np.zeros((len(angle), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -z, y, -x
    Kx -= np.swapaxes(Kx, 1, 2)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * Kx + (1 - c) * Kx @ Kx


def _unit_vectors(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    v = rng.normal(size=(*shape, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_motions(
    points: np.ndarray,
    n_samples: int,
    *,
    length: float,
    perturbation: Perturbation | None = None,
    seed: int | np.random.SeedSequence = 0,
) -> np.ndarray:
    """Deformed positions under random global transformations (module docstring).

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        Reference positions, mm, long axis = z.
    n_samples : int
        Number of random transformations ``S``.
    length : float
        Long-axis length over which the total twist is reached, mm.
    perturbation : Perturbation, optional
        Ranges (default ``Perturbation()``).
    seed : int or SeedSequence
        Seed of the draws.

    Returns
    -------
    positions : ndarray of shape (S, n, 3)
        Deformed positions, mm.
    """
    p = Perturbation() if perturbation is None else perturbation
    rng = np.random.default_rng(seed)
    tau = np.deg2rad(rng.uniform(-p.twist_deg, p.twist_deg, n_samples)) / length
    scale_r = rng.uniform(*p.radial_scale, n_samples)
    scale_l = rng.uniform(*p.long_scale, n_samples)
    R = _rotations(
        _unit_vectors(rng, (n_samples,)), np.deg2rad(rng.uniform(0, p.rotation_deg, n_samples))
    )
    shift = rng.uniform(-p.translation, p.translation, (n_samples, 3))
    phi = tau[:, None] * points[None, :, 2]  # (S, n)
    c, s = np.cos(phi), np.sin(phi)
    x, y, z = points.T
    twisted = np.stack(
        [
            scale_r[:, None] * (c * x - s * y),
            scale_r[:, None] * (s * x + c * y),
            scale_l[:, None] * np.broadcast_to(z, phi.shape),
        ],
        axis=-1,
    )
    return np.einsum("sij,snj->sni", R, twisted) + shift[:, None, :]


@dataclass(frozen=True)
class _Draws:
    """Random quantities of one experiment, shared by all its settings."""

    truth: np.ndarray  # (S, n, 3) true deformed positions, mm
    noise: np.ndarray  # (S, m, 3) standard normal
    order: np.ndarray  # (S, k_max) control points receiving gross errors, in order
    jumps: np.ndarray  # (S, k_max, 3) gross-error displacements, mm

    def targets(self, control_idx: np.ndarray, sigma: float, n_outliers: int) -> np.ndarray:
        """Corrupted control targets (S, m, 3), mm."""
        tgt = self.truth[:, control_idx] + sigma * self.noise
        rows = np.arange(len(tgt))[:, None]
        tgt[rows, self.order[:, :n_outliers]] += self.jumps[:, :n_outliers]
        return tgt


def _draw(
    lv: SyntheticLV,
    n_samples: int,
    k_max: int,
    spacing: float,
    p: Perturbation,
    seed: np.random.SeedSequence,
) -> _Draws:
    motion_seed, error_seed = seed.spawn(2)
    length = float(lv.points[:, 2].max() - lv.points[:, 2].min())
    truth = random_motions(lv.points, n_samples, length=length, perturbation=p, seed=motion_seed)
    rng = np.random.default_rng(error_seed)
    m = len(lv.control_idx)
    noise = rng.normal(size=(n_samples, m, 3))
    order = np.argsort(rng.random((n_samples, m)), axis=1)[:, :k_max]
    size = spacing * rng.uniform(*p.outlier_range, (n_samples, k_max, 1))
    return _Draws(truth, noise, order, size * _unit_vectors(rng, (n_samples, k_max)))
