"""Transformations and the result of a CPD registration."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

__all__ = ["RigidTransform", "AffineTransform", "NonrigidTransform", "CPDResult"]


@dataclass(frozen=True)
class RigidTransform:
    """Similarity transform ``x = s R y + t``.

    Attributes
    ----------
    R : ndarray of shape (D, D)
        Rotation matrix (``det R = +1``).
    s : float
        Isotropic scale (1 for a rigid transform without scaling).
    t : ndarray of shape (D,)
        Translation, in the units of the points.
    """

    R: np.ndarray
    s: float
    t: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Transform points ``(..., D)``."""
        return self.s * np.asarray(points, float) @ self.R.T + self.t


@dataclass(frozen=True)
class AffineTransform:
    """Affine transform ``x = B y + t``.

    Attributes
    ----------
    B : ndarray of shape (D, D)
        Linear part.
    t : ndarray of shape (D,)
        Translation, in the units of the points.
    """

    B: np.ndarray
    t: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Transform points ``(..., D)``."""
        return np.asarray(points, float) @ self.B.T + self.t


@dataclass(frozen=True)
class NonrigidTransform:
    """Smooth displacement field ``x = y + sum_m G(y, c_m) W_m`` with a Gaussian kernel.

    Attributes
    ----------
    centers : ndarray of shape (M, D)
        Kernel centers: the moving points before registration.
    weights : ndarray of shape (M, D)
        Kernel weights ``W``, in the units of the points.
    beta : float
        Kernel width, ``G(a, b) = exp(-|a - b|^2 / (2 beta^2))``, units of the points.
    """

    centers: np.ndarray
    weights: np.ndarray
    beta: float

    def displacement(self, points: np.ndarray) -> np.ndarray:
        """Displacement ``(..., D)`` of points ``(..., D)``."""
        pts = np.asarray(points, float)
        flat = pts.reshape(-1, pts.shape[-1])
        g = np.exp(-cdist(flat, self.centers, "sqeuclidean") / (2 * self.beta**2))
        return (g @ self.weights).reshape(pts.shape)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Transform points ``(..., D)``."""
        return np.asarray(points, float) + self.displacement(points)


@dataclass
class CPDResult:
    """Outcome of a CPD registration.

    Attributes
    ----------
    transform : RigidTransform, AffineTransform or NonrigidTransform
        The fitted transformation; callable on any points of the moving space.
    moved : ndarray of shape (M, D)
        ``transform(Y)``: the registered moving points.
    sigma2 : float
        Final mixture variance, squared units of the points.
    n_iter : int
        EM iterations run.
    converged : bool
        Whether the convergence test was met before ``max_iter``.
    objective : ndarray of shape (n_iter,)
        The EM objective (negative log-likelihood bound, up to a constant) per iteration.
    """

    transform: RigidTransform | AffineTransform | NonrigidTransform
    moved: np.ndarray
    sigma2: float
    n_iter: int
    converged: bool
    objective: np.ndarray = field(repr=False)
