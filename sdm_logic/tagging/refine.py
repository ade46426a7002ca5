"""Dense pixel tracks that keep the transmural gradient: local tag-model fits.

The Gabor phase at a pixel is the phase of a certainty-weighted average of the
demodulated tag signal (normalized convolution with a constant basis).  Where
the myocardium truncates the window, that average is centered off the pixel and
the phase is biased by about ``(k - k_filter) . (centroid - x)``, in opposite
directions at the endocardium and the epicardium: tracks on it under-report wall
thickening.  Here the image around a point ``x_0`` is instead fitted by weighted
least squares (weights: myocardium certainty times a Gaussian window) to the
local model of a deformed 1-1 SPAMM grid,

``I(x) = a + b . d + sum_n Re[c_n exp(i k_n . d)] + Re[c_+ exp(i (k_1 + k_2) . d)]
+ Re[c_- exp(i (k_1 - k_2) . d)]``, ``d = x - x_0``,

with the local wave vectors ``k_n`` given.  A least-squares fit of the right
model is unbiased for any window shape, so ``arg c_n`` is the tag phase at
``x_0`` even at the wall boundary (normalized convolution with a larger basis,
Knutsson & Westin 1993).  The wave vectors follow the motion: a tag phase is
carried by the material, so ``K(x) = K_0 F^-1`` with ``K_0`` the ED wave vectors
(the nominal grid: tags are planar when applied) and ``F`` the in-plane
deformation gradient, here from local affine fits of the tracks of neighboring
points; the spatial derivative of that ``K`` field adds the phase curvature of a
non-uniform deformation (the wall thickens more at the endocardium) to the model.

After a hand-off to the signed family of fading magnitude SPAMM (``hand_off``) that
loop (tracks, ``F``, wave vectors, fitted phases, tracks) drifts: the wave vectors
from the tracks' deformation are 13-19 % off within two frames.  There they are
fitted to each frame instead (:class:`WaveVectorFit`: Gauss-Newton on the model with
a linear phase term per direction, started from ``K_0 F^-1``), then taken as the
median over the point's neighbors.  The signed family's period (1.41 tag spacings) is
about the wall's thickness, and a linear-phase fit over a window that holds the wall
across averages the strongly non-uniform radial stretch (largest at the endocardium):
it comes out short, by an amount that grows about with the square of the window (the
window's second moment), also in a noise-free image.  A smaller window is too noisy,
so two windows are fitted and the result extrapolated to a zero window (Richardson).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .harp import limit_steps
from .lattice import mean_spacing, signed_targets, wrap

__all__ = ["MAX_JUMP_TAGS", "DenseRefiner", "LocalTagFit", "WaveVectorFit", "dense_grid",
           "local_gradients", "refine_points"]

_MIN_SUPPORT = 0.35  # fraction of the full window's weight a fit needs
MAX_JUMP_TAGS = 0.3
"""Default ``max_jump`` of :class:`DenseRefiner`: a point's largest correction, tag spacings."""
_RIDGE = 1e-6  # relative to the mean diagonal of the normal matrix
# windows of the wave-vector fits after a hand-off, their family's spacings (on the human
# phantom's signed family, windows of 0.5 and below give noise-dominated radial stretches)
_WAVE_SIGMAS_TAGS = (0.7, 1.2)
_WAVE_ITERATIONS = 2  # Gauss-Newton steps of the wave-vector fits (each from the last)
_WAVE_MAX_CHANGE = 0.4  # a fitted wave vector further from the deformation's (relative) is not used


def dense_grid(dense: np.ndarray, ctrl: np.ndarray, lo: np.ndarray, step_px: float) -> np.ndarray:
    """Indices into ``dense`` (N, 2) of the pixels on the image grid of ``step_px`` pixels.

    ``dense`` and ``ctrl`` (tag points) are crop coordinates, ``lo`` the crop
    origin; pixels within half a step of a tag point are left out.
    """
    step = max(1, int(round(step_px)))
    full = dense.astype(int) + lo
    on = np.flatnonzero((full[:, 0] % step == 0) & (full[:, 1] % step == 0))
    far = cKDTree(ctrl).query(dense[on])[0] >= 0.5 * step
    return on[far]


class LocalTagFit:
    """Weighted least-squares fits of the local grid-tag model around points.

    Parameters
    ----------
    sigma : float
        Gaussian window standard deviation, pixels (truncated at 2 sigma).
    """

    def __init__(self, sigma: float) -> None:
        self.sigma = float(sigma)
        self.radius = 2.0 * self.sigma
        r = int(np.ceil(self.radius))
        oj, oi = np.mgrid[-r : r + 1, -r : r + 1]
        off = np.stack([oi.ravel(), oj.ravel()], 1)
        # offsets from the rounded center that cover the window of any center in its pixel
        self.offsets = off[np.hypot(*off.T) <= self.radius + 0.75]
        inner = off[np.hypot(*off.T) <= self.radius]
        self.full_weight = float(np.sum(np.exp(-0.5 * np.sum(inner**2, 1) / self.sigma**2)))

    def __call__(
        self, image: np.ndarray, certainty: np.ndarray, x: np.ndarray, k: np.ndarray,
        dk: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fit the model around points ``x`` with wave vectors ``k``.

        Parameters
        ----------
        image : ndarray of shape (rows, cols)
            Tagged magnitude image.
        certainty : ndarray of shape (rows, cols)
            Pixel weights in [0, 1] (the myocardium).
        x : ndarray of shape (N, 2)
            Window centers ``(i, j)``, pixels.
        k : ndarray of shape (N, 2, 2)
            Local wave vectors (row n for tag direction n), rad/pixel.
        dk : ndarray of shape (N, 2, 2, 2), optional
            Their spatial derivatives ``d k[n, a] / d x_b`` (symmetrized: the
            phase Hessians), rad/pixel^2; the model phase is then
            ``k_n . d + d^T H_n d / 2``.

        Returns
        -------
        phase : ndarray of shape (N, 2)
            Tag phases at ``x``, rad, in the sign convention of the Gabor phase
            (the argument of the ``exp(+i k . x)`` component).
        amplitude : ndarray of shape (N, 2)
            Tag modulation amplitudes ``|c_n|``, image units.
        support : ndarray of shape (N,), bool
            Whether the window held enough myocardium for a well-posed fit
            (phases without support are not meaningful).
        """
        window = self._windows(image, certainty, x)
        coef = window.coefficients(k, dk, 11)
        c = coef[:, [3, 5]] - 1j * coef[:, [4, 6]]  # a cos + b sin = Re[(a - i b) exp(i theta)]
        return np.angle(c), np.abs(c), window.support

    def wavevectors(
        self, image: np.ndarray, certainty: np.ndarray, x: np.ndarray, k: np.ndarray,
        n_iter: int = _WAVE_ITERATIONS,
    ) -> np.ndarray:
        """Local wave vectors fitted to the image around points ``x``, starting from ``k``.

        Gauss-Newton on the model with a linear phase term per tag direction,
        ``Re[(c_n + g_n . d) exp(i k_n . d)]``: to first order
        ``c_n exp(i (k_n + dk_n) . d) (1 + e_n . d)``, so ``Im(g_n / c_n)`` is the
        correction ``dk_n`` of row ``n`` (and ``Re`` the amplitude's gradient).

        Parameters
        ----------
        image, certainty : ndarray of shape (rows, cols)
            The frame and its myocardium weights in [0, 1].
        x : ndarray of shape (N, 2)
            Window centers ``(i, j)``, pixels.
        k : ndarray of shape (N, 2, 2)
            Start wave vectors (row n for tag direction n), rad/pixel.
        n_iter : int
            Gauss-Newton iterations.

        Returns
        -------
        ndarray of shape (N, 2, 2)
            Fitted wave vectors, rad/pixel; NaN where a fit had no tag amplitude.
            A window with too little myocardium is fitted as well (the refiner
            takes the median over a point's neighbors and keeps its start where
            that changes a row by more than ``_WAVE_MAX_CHANGE``).
        """
        k = np.array(k, float)
        window = self._windows(image, certainty, x)  # the same windows in every iteration
        for _ in range(n_iter):
            coef = window.coefficients(k, None, 19)
            c = coef[:, [3, 5]] - 1j * coef[:, [4, 6]]
            g = (coef[:, 11:19:2] - 1j * coef[:, 12:19:2]).reshape(-1, 2, 2)  # [n, axis]
            with np.errstate(divide="ignore", invalid="ignore"):
                k += np.imag(g / c[..., None])
        return k

    def _windows(self, image: np.ndarray, certainty: np.ndarray, x: np.ndarray) -> _Windows:
        """The windows of the points ``x`` (N, 2) in ``image`` and ``certainty``.

        Outside the image the certainty is 0 and the image its nearest edge pixel's
        (edge padding by more than the offsets' reach; a center further out is moved
        in for the gather only, where every pixel of its window is outside anyway).
        """
        reach = int(np.abs(self.offsets).max())
        pad = 2 * reach + 1
        f32 = np.float32
        width = image.shape[1] + 2 * pad
        base = np.round(x).astype(int)
        frac = base - x  # exact (the fractional part), so ``offset + frac`` rounds once
        near = np.clip(base, -reach - 1, np.array(image.shape[::-1]) + reach) + pad
        flat = ((near[:, 1] * width + near[:, 0])[:, None]
                + (self.offsets[:, 1] * width + self.offsets[:, 0]))
        return _Windows(
            (self.offsets[:, 0] + frac[:, :1]).astype(f32),
            (self.offsets[:, 1] + frac[:, 1:]).astype(f32),
            self,
            np.pad(certainty.astype(f32), pad).ravel()[flat],
            np.pad(image.astype(f32), pad, mode="edge").ravel()[flat],
        )


class _Windows:
    """The windows of n points (P offsets each) of a :class:`LocalTagFit`, weights included.

    Parameters
    ----------
    di, dj : ndarray of shape (n, P), float32
        Offsets of the window pixels from the centers, pixels.
    fit : LocalTagFit
        The window's size.
    certainty, image : ndarray of shape (n, P), float32
        The myocardium weights and the image at the window pixels.
    """

    def __init__(self, di, dj, fit: LocalTagFit, certainty, image) -> None:
        f32 = np.float32
        self.di, self.dj = di, dj
        r2 = di * di + dj * dj
        window = np.exp(f32(-0.5 / fit.sigma**2) * r2) * (r2 <= f32(fit.radius**2))
        w = certainty * window
        self.support = w.sum(axis=1) >= _MIN_SUPPORT * fit.full_weight
        w[~self.support] = window[~self.support]  # keeps the algebra well-posed; flagged
        self.sw = np.sqrt(w)
        self.values = self.sw * image

    def coefficients(self, k: np.ndarray, dk: np.ndarray | None, n_col: int) -> np.ndarray:
        """Weighted least-squares coefficients (n, ``n_col``) of the model, wave vectors
        ``k`` (n, 2, 2) and their derivatives ``dk`` (n, 2, 2, 2) or None.

        ``n_col`` 11, or 19 with the slopes (columns ``11 + 4 m + 2 axis`` and ``+ 1``:
        the cos and sin terms of direction ``m`` times ``d[axis]``).
        """
        di, dj, f32 = self.di, self.dj, np.float32
        basis = np.empty((len(di), n_col, di.shape[1]), f32)
        basis[:, 0], basis[:, 1], basis[:, 2] = 1.0, di, dj
        kk = k.astype(f32)
        if dk is not None:
            hess = (0.25 * (dk + dk.transpose(0, 1, 3, 2))).astype(f32)  # H / 2
            dii, dij, djj = di * di, 2 * di * dj, dj * dj
        for n in range(2):
            theta = di * kk[:, n, :1] + dj * kk[:, n, 1:]
            if dk is not None:
                theta += hess[:, n, :1, 0] * dii + hess[:, n, :1, 1] * dij + hess[:, n, 1:, 1] * djj
            np.cos(theta, out=basis[:, 3 + 2 * n])
            np.sin(theta, out=basis[:, 4 + 2 * n])
        c1, s1, c2, s2 = basis[:, 3], basis[:, 4], basis[:, 5], basis[:, 6]
        cc, ss, sc, cs = c1 * c2, s1 * s2, s1 * c2, c1 * s2
        np.subtract(cc, ss, out=basis[:, 7])  # k_1 + k_2
        np.add(sc, cs, out=basis[:, 8])
        np.add(cc, ss, out=basis[:, 9])  # k_1 - k_2
        np.subtract(sc, cs, out=basis[:, 10])
        for n in range(2 if n_col > 11 else 0):
            for a, d in enumerate((di, dj)):
                np.multiply(d, basis[:, 3 + 2 * n], out=basis[:, 11 + 4 * n + 2 * a])
                np.multiply(d, basis[:, 4 + 2 * n], out=basis[:, 12 + 4 * n + 2 * a])
        basis *= self.sw[:, None, :]
        a = (basis @ basis.transpose(0, 2, 1)).astype(float)
        rhs = (basis @ self.values[..., None]).astype(float)
        a += (_RIDGE * np.trace(a, axis1=1, axis2=2) / n_col)[:, None, None] * np.eye(n_col)
        return np.linalg.solve(a, rhs)[..., 0]


class WaveVectorFit:
    """Local wave vectors of a tag family, fitted to an image and extrapolated to a zero window.

    A fit over a window of standard deviation ``sigma`` sees the wave vectors
    averaged over it (where they vary, e.g. across a thickening wall), to second
    order ``k(sigma) = k + c sigma^2``; the fits at two windows ``sigma_a <
    sigma_b`` (:data:`_WAVE_SIGMAS_TAGS`) give ``k = k_a + (k_a - k_b) sigma_a^2 /
    (sigma_b^2 - sigma_a^2)``.

    Parameters
    ----------
    spacing : float
        The family's tag spacing, pixels.
    """

    def __init__(self, spacing: float) -> None:
        self.fits = [LocalTagFit(w * float(spacing)) for w in _WAVE_SIGMAS_TAGS]

    def __call__(
        self, image: np.ndarray, certainty: np.ndarray, x: np.ndarray, k: np.ndarray
    ) -> np.ndarray:
        """Wave vectors (N, 2, 2), rad/pixel, around points ``x`` (N, 2), started from ``k``.

        Each window's fit is :meth:`LocalTagFit.wavevectors`; NaN where one had no
        tag amplitude.
        """
        (a, ka), (b, kb) = ((f.sigma, f.wavevectors(image, certainty, x, k)) for f in self.fits)
        return ka + (ka - kb) * (a * a / (b * b - a * a))


def refine_points(
    fit: LocalTagFit,
    image: np.ndarray,
    certainty: np.ndarray,
    seed: np.ndarray,
    k: np.ndarray,
    target: np.ndarray,
    nominal: np.ndarray,
    *,
    dk: np.ndarray | None = None,
    n_iter: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Newton search for the positions whose locally fitted phase pair is ``target``.

    Steps ``x += K^-1 wrap(target - phase(x))``, at most a quarter tag spacing.

    Parameters
    ----------
    fit : LocalTagFit
    image, certainty : ndarray of shape (rows, cols)
        The frame and its myocardium weights.
    seed : ndarray of shape (N, 2)
        Start positions ``(i, j)``, pixels.
    k : ndarray of shape (N, 2, 2)
        Local wave vectors (non-singular), rad/pixel.
    target : ndarray of shape (N, 2)
        Phase pairs sought, rad.
    nominal : ndarray of shape (2, 2)
        Nominal wave vectors (rows), rad/pixel: the step limit.
    dk : ndarray of shape (N, 2, 2, 2), optional
        Wave-vector derivatives (see :class:`LocalTagFit`).
    n_iter : int
        Newton iterations.

    Returns
    -------
    x : ndarray of shape (N, 2)
        Positions, pixels.
    residual : ndarray of shape (N,)
        Largest wrapped phase difference at ``x``, rad; inf without support.
    """
    x = np.array(seed, float)
    for it in range(n_iter + 1):
        phase, _, support = fit(image, certainty, x, k, dk)
        r = wrap(target - phase)
        if it == n_iter:
            break
        x += limit_steps(np.linalg.solve(k, r[..., None])[..., 0], nominal)
    return x, np.where(support, np.abs(r).max(axis=1), np.inf)


def local_gradients(
    ref: np.ndarray, cur: np.ndarray, nbr: np.ndarray, use: np.ndarray
) -> np.ndarray:
    """Gradients ``d cur / d ref`` by local affine least squares over neighbors.

    Parameters
    ----------
    ref : ndarray of shape (N, 2)
        Positions of the points.
    cur : ndarray of shape (N, ...)
        A quantity carried by them (their positions in another frame: the
        deformation gradient).
    nbr : ndarray of shape (N, K), int
        Each point's neighbors (itself included).
    use : ndarray of shape (N, K), bool
        Which entries of ``nbr`` count (at least 3, not collinear in ``ref``).

    Returns
    -------
    gradient : ndarray of shape (N, ..., 2)
        NaN for points whose used neighbors are fewer than 3 or collinear.
    """
    w = use.astype(float)[..., None]
    wn = w / w.sum(axis=1, keepdims=True)
    r = ref[nbr]
    dr = r - np.sum(wn * r, axis=1, keepdims=True)
    c = cur[nbr].reshape(*nbr.shape, -1)
    dc = c - np.sum(wn * c, axis=1, keepdims=True)
    wdr = w * dr
    moment = wdr.transpose(0, 2, 1) @ dr
    trace = np.trace(moment, axis1=1, axis2=2)
    # fewer than 3 neighbors or collinear ones: no gradient (NaN)
    flat = np.linalg.det(moment) <= 1e-9 * trace**2
    moment = np.where(flat[:, None, None], np.eye(2), moment)
    grad = (dc.transpose(0, 2, 1) @ wdr) @ np.linalg.inv(moment)
    grad[flat] = np.nan
    return grad.reshape(*cur.shape, 2)


class DenseRefiner:
    """Frame-by-frame placement of dense tracks on locally fitted phases.

    Each frame, a point starts from its position in the robust (Gabor) dense
    field plus its last accepted correction; the wave vectors and their
    derivatives come from the deformation gradients of these starts over the
    point's neighbors (after :meth:`hand_off`, the wave vectors are then fitted
    to the frame, see the module docstring); Newton steps then find the
    position of its ED phase pair.  A point whose result lies more than
    ``max_jump`` tag spacings from the robust position, whose window holds too
    little myocardium or whose phase pair is not matched is rejected (residual
    inf) and keeps the robust position.

    Parameters
    ----------
    sigma : float
        Window of the local fits, pixels.
    nominal : ndarray of shape (2, 2)
        Nominal wave vectors, rad/pixel: the ED tag grid.
    image : ndarray of shape (rows, cols)
        The ED frame.
    certainty : ndarray of shape (rows, cols)
        ED myocardium weights.
    points : ndarray of shape (N, 2)
        ED positions ``(i, j)`` of the points, pixels (N >= 3, not collinear).
    radius : float
        Neighborhood of the deformation-gradient fits, nominal tag spacings
        (at least 1.5 times the points' spacing).
    max_jump : float
        Largest accepted distance from the robust position, nominal tag spacings.
    tol : float
        Largest accepted phase residual, rad.
    """

    def __init__(self, sigma, nominal, image, certainty, points, *, radius=1.0,
                 max_jump=MAX_JUMP_TAGS, tol=0.35) -> None:
        self.tol = float(tol)
        self.fit = LocalTagFit(sigma)
        self.nominal = np.asarray(nominal, float)
        self.points = np.asarray(points, float)
        n = len(self.points)
        self.k0 = np.broadcast_to(self.nominal, (n, 2, 2))
        self.k = self.k0.copy()
        self.target, _, self.ok = self.fit(image, certainty, self.points, self.k0)
        spacing = mean_spacing(self.nominal)
        tree = cKDTree(self.points)
        step = float(np.median(tree.query(self.points, k=2)[0][:, 1]))
        reach = max(radius * spacing, 1.5 * step)
        count = max(len(c) for c in tree.query_ball_point(self.points, reach))
        dist, self.nbr = tree.query(self.points, k=count, distance_upper_bound=reach)
        self.nbr, dist = self.nbr.reshape(n, -1), dist.reshape(n, -1)
        self.use = np.isfinite(dist)
        self.nbr[~self.use] = 0
        self.max_jump = max_jump * spacing
        self.offset = np.zeros_like(self.points)
        # Newton steps of the next frame: two while no correction is carried (the first frame,
        # the first after a hand-off: the Gabor start lies up to ~0.8 px off at the wall and
        # one step leaves the point short of its phase pair), then one from the carried start
        self.steps = 2
        self.wave_fit: WaveVectorFit | None = None  # set by the hand-off

    def _inverse_gradients(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which points have a usable deformation gradient at ``positions`` (N, 2), and its
        inverse (N, 2, 2) (identity where not)."""
        grad = local_gradients(self.points, positions, self.nbr, self.use)
        sane = np.all(np.isfinite(grad), axis=(1, 2)) & (np.abs(np.linalg.det(grad)) > 0.1)
        return sane, np.linalg.inv(np.where(sane[:, None, None], grad, np.eye(2)))

    def hand_off(
        self, nominal: np.ndarray, a: np.ndarray, image: np.ndarray, certainty: np.ndarray,
        positions: np.ndarray,
    ) -> None:
        """Continue on another family of the tag lattice from the current frame on.

        The new family's ED wave vectors are ``nominal = a k / 2`` (2, 2) of the
        current ones (:func:`~sdm_logic.tagging.lattice.signed_family`); the
        points' targets follow from their ED targets unwrapped along the ED
        lattice, with the one global sign resolved by the new family's phases
        fitted at ``positions`` (N, 2) in ``image`` where the window holds
        enough myocardium (:func:`~sdm_logic.tagging.lattice.signed_targets`):
        an error of ``positions`` does not enter the targets.
        """
        old = self.nominal
        old_spacing = mean_spacing(old)
        self.nominal = np.asarray(nominal, float)
        new_spacing = mean_spacing(self.nominal)
        self.wave_fit = WaveVectorFit(new_spacing)
        sane, inv = self._inverse_gradients(positions)
        self.k0 = np.broadcast_to(self.nominal, (len(self.points), 2, 2))
        self.k = self.k0 @ inv
        measured, _, support = self.fit(image, certainty, positions, self.k)
        self.ok = self.ok & support & sane
        measured[~self.ok] = np.nan  # only points the fit sees resolve the offset
        self.target = signed_targets(self.target, a, measured, self.points, old)[0]
        self.max_jump *= new_spacing / old_spacing
        self.steps = 2  # the carried corrections are the old family's

    def _image_wavevectors(
        self, image: np.ndarray, certainty: np.ndarray, x: np.ndarray, k: np.ndarray
    ) -> np.ndarray:
        """Wave vectors (N, 2, 2) fitted to ``image`` around ``x`` (N, 2), started from ``k``.

        Each point's fit (:class:`WaveVectorFit`), then the median over its
        neighbors; ``k`` is kept where that is not finite or changes a row by more
        than ``_WAVE_MAX_CHANGE`` of its length.
        """
        fitted = self.wave_fit(image, certainty, x, k)
        fitted = np.nanmedian(np.where(self.use[..., None, None], fitted[self.nbr], np.nan),
                              axis=1)
        change = np.linalg.norm(fitted - k, axis=2) / np.linalg.norm(k, axis=2)
        ok = np.all(np.isfinite(fitted), axis=(1, 2)) & np.all(change < _WAVE_MAX_CHANGE, axis=1)
        return np.where(ok[:, None, None], fitted, k)

    def step(
        self, image: np.ndarray, certainty: np.ndarray, robust: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Refined positions (N, 2) and phase residuals (N,) (inf: rejected) in one frame.

        ``robust`` (N, 2) holds the points' positions in the robust dense field.
        """
        start = robust + self.offset
        sane, inv = self._inverse_gradients(start)
        k = np.where(sane[:, None, None], self.k0 @ inv, self.k)
        if self.wave_fit is not None:
            k = self._image_wavevectors(image, certainty, start, k)
        # d k / d x: the fit of k over the neighbors' ED positions, times dX/dx = F^-1
        dk = np.einsum("nabc,ncd->nabd", local_gradients(self.points, k, self.nbr, self.use), inv)
        dk = np.where(sane[:, None, None, None], dk, 0.0)
        x, res = refine_points(self.fit, image, certainty, start, k, self.target, self.nominal,
                               dk=dk, n_iter=self.steps)
        self.steps = 1
        good = self.ok & (res < self.tol) & (np.hypot(*(x - robust).T) <= self.max_jump)
        self.k = np.where(good[:, None, None], k, self.k)
        self.offset = np.where(good[:, None], x - robust, self.offset)
        return np.where(good[:, None], x, robust), np.where(good, res, np.inf)
