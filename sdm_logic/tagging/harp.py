"""Phase-invariance (HARP) point search on tag phase maps.

A material point keeps its pair of ED tag phases through the cycle, so its
position at frame ``t`` solves ``psi_t(x) = phi_0 (mod 2 pi)``.  Newton steps
``x <- x + J^-1 wrap(phi_0 - psi_t(x))`` with ``J`` the phase gradient converge
to the solution within half a tag spacing of the start (Osman et al., 2000).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .phase import PhaseMap, wrap

__all__ = ["PhaseField", "limit_steps", "newton_search", "find_phase_points"]


class PhaseField:
    """Bilinear sampling of a frame's phase pair, phase gradients and amplitudes (``.pm``).

    Parameters
    ----------
    pm : PhaseMap
        Arrays of shape (D, rows, cols): D = 2 tag sets of a grid, 1 of stripes.
    """

    def __init__(self, pm: PhaseMap) -> None:
        z = np.exp(1j * pm.phase)
        self.n_dir = len(z)
        grads = []
        for d in range(self.n_dir):
            gi = np.zeros(z[d].shape)
            gj = np.zeros(z[d].shape)
            gi[:, 1:-1] = np.angle(z[d][:, 2:] * np.conj(z[d][:, :-2])) / 2
            gj[1:-1, :] = np.angle(z[d][2:, :] * np.conj(z[d][:-2, :])) / 2
            gi[:, [0, -1]] = gi[:, [1, -2]]
            gj[[0, -1], :] = gj[[1, -2], :]
            grads += [gi, gj]
        # channels: Re/Im phasor per direction; gradients (d, i/j); amplitudes per direction
        phasors = [c for d in range(self.n_dir) for c in (z[d].real, z[d].imag)]
        self.shape = pm.phase.shape[1:]
        # one row of channels per pixel (row-major): a bilinear sample gathers 4 short rows
        channels = [*phasors, *grads, *pm.amplitude]
        self._table = np.stack(channels, axis=-1).reshape(-1, len(channels))
        self.pm = pm

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Whether points ``(N, 2)`` ``(i, j)`` lie within the grid, bool (N,)."""
        return (
            (x[:, 0] >= 0) & (x[:, 0] <= self.shape[1] - 1)
            & (x[:, 1] >= 0) & (x[:, 1] <= self.shape[0] - 1)
        )

    def sample(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phases (N, D), gradients (N, D, 2) (row d = grad of psi_d) and amplitudes (N, D)."""
        i = np.clip(x[:, 0], 0, self.shape[1] - 1.000001)
        j = np.clip(x[:, 1], 0, self.shape[0] - 1.000001)
        i0, j0 = np.floor(i).astype(int), np.floor(j).astype(int)
        fi, fj = (i - i0)[:, None], (j - j0)[:, None]
        at, cols = j0 * self.shape[1] + i0, self.shape[1]
        c = self._table
        v = (
            c[at] * (1 - fi) * (1 - fj)
            + c[at + 1] * fi * (1 - fj)
            + c[at + cols] * (1 - fi) * fj
            + c[at + cols + 1] * fi * fj
        )  # (N, channels)
        n = self.n_dir
        phase = np.arctan2(v[:, 1 : 2 * n : 2], v[:, 0 : 2 * n : 2])
        grad = v[:, 2 * n : 4 * n].reshape(-1, n, 2)
        return phase, grad, v[:, 4 * n : 5 * n]


def limit_steps(step: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Newton steps ``(N, 2)`` (pixels) shortened to at most a quarter nominal tag spacing."""
    max_step = 0.25 * 2 * np.pi / np.hypot(nominal[:, 0], nominal[:, 1]).min()
    norm = np.hypot(step[:, 0], step[:, 1])
    return step * np.minimum(1.0, max_step / np.maximum(norm, 1e-12))[:, None]


def newton_search(
    field: PhaseField,
    start: np.ndarray,
    target: np.ndarray,
    nominal: np.ndarray,
    *,
    n_iter: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Points near ``start`` whose phase pair equals ``target`` (mod 2 pi).

    Parameters
    ----------
    field : PhaseField
        Phase maps of the frame searched.
    start : ndarray of shape (N, 2)
        Initial positions ``(i, j)``, pixels.
    target : ndarray of shape (N, D)
        Phases sought (a pair for a grid, one for stripes), rad.
    nominal : ndarray of shape (D, 2)
        Nominal wave vectors (rows), the Jacobian where the measured one is singular.
    n_iter : int
        Newton iterations; steps are limited to a quarter tag spacing.

    Returns
    -------
    x : ndarray of shape (N, 2)
        Positions found, pixels.
    residual : ndarray of shape (N,)
        Largest remaining wrapped phase difference, rad.
    """
    x = np.array(start, float)
    for _ in range(n_iter):
        phase, jac, _ = field.sample(x)
        x += limit_steps(_newton_step(jac, wrap(target - phase), nominal), nominal)
    phase, _, _ = field.sample(x)
    return x, np.abs(wrap(target - phase)).max(axis=1)


def _newton_step(jac: np.ndarray, r: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Steps (N, 2) solving ``jac step = r`` (minimum norm for one direction).

    A grid (``jac`` of shape (N, 2, 2)) is solved exactly; a stripe set
    (N, 1, 2) moves along its phase gradient, the motion along the tags being
    unobservable.  Jacobians near singular are replaced by the nominal one.
    """
    if jac.shape[1] == 1:
        g = jac[:, 0]
        g2 = np.sum(g * g, axis=1)
        k2 = float(nominal[0] @ nominal[0])
        weak = g2 < 0.1 * k2
        g[weak] = nominal[0]
        g2[weak] = k2
        return g * (r[:, :1] / g2[:, None])
    det_min = 0.1 * abs(np.linalg.det(nominal))
    det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
    singular = np.abs(det) < det_min
    jac[singular] = nominal
    det[singular] = np.linalg.det(nominal)
    return np.stack([jac[:, 1, 1] * r[:, 0] - jac[:, 0, 1] * r[:, 1],
                     jac[:, 0, 0] * r[:, 1] - jac[:, 1, 0] * r[:, 0]], axis=1) / det[:, None]


def find_phase_points(
    field: PhaseField,
    mask: np.ndarray,
    target: tuple[float, ...],
    nominal: np.ndarray,
    *,
    tol: float = 0.05,
    min_distance: float = 0.5,
) -> np.ndarray:
    """All sub-pixel points inside ``mask`` with the phases ``target``.

    Newton searches start from every mask pixel; converged results are merged
    within ``min_distance`` pixels (greedily, in scan order) and kept when they
    fall inside the mask.  With one tag set the points found lie along tag
    lines: ``min_distance`` then sets their spacing along the line.

    Returns
    -------
    points : ndarray of shape (P, 2)
        ``(i, j)`` positions, pixels, sorted by ``j`` then ``i``.
    """
    jj, ii = np.nonzero(mask)
    seeds = np.stack([ii, jj], axis=1).astype(float)
    x, res = newton_search(field, seeds, np.broadcast_to(target, seeds.shape), nominal)
    x = x[(res < tol) & field.inside(x)]
    rounded = np.round(x).astype(int)
    x = x[mask[rounded[:, 1], rounded[:, 0]]]
    if len(x) == 0:
        return np.zeros((0, 2))
    # searches converge to one point per cluster: merge those first (0.05 px), then thin
    _, first = np.unique(np.round(x / 0.05).astype(np.int64), axis=0, return_index=True)
    x = x[np.sort(first)]
    x = x[np.lexsort((x[:, 0], x[:, 1]))]
    tree = cKDTree(x)
    keep = np.ones(len(x), bool)
    for a, b in sorted(map(tuple, tree.query_pairs(min_distance, output_type="ndarray"))):
        if keep[a]:
            keep[b] = False  # b lies within min_distance of a kept point
    return x[keep]


def dilate(mask: np.ndarray, radius: float) -> np.ndarray:
    """Binary dilation of a 2D mask by a disc of ``radius`` pixels."""
    if radius <= 0:
        return mask.copy()
    return ndimage.distance_transform_edt(~mask) <= radius
