"""Control point tracks from grid-tagged cine planes.

Per plane: nominal tag wave vectors from the ED spectrum; Gabor-bank phase maps
restricted to the moving myocardium (normalized convolution); tag
intersections and tag-line points at ED; then phase-invariance (HARP) tracking
of every ED myocardial pixel, frame to frame toward its ED phase pair, with the
displacement of each pixel checked against the median of its reliable
neighbors (outliers are searched again from that median).  The tracked pixels
give the next frame's myocardium mask; the control points are searched from
the dense field's prediction and smoothed in time.  Optionally
(``dense_spacing``) a grid of ED myocardial pixels is returned as well, as
two-direction in-plane observations, seeded by the dense field and placed on
local tag-model fits that keep the wall thickening (:mod:`.refine`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .._checks import check_dense_spacing
from ..errors import CancelledError, GeometryError, InputError, ParameterError, TrackingError
from ..imageio import CinePlane, CineStudy, PlaneGeometry
from .cavity import complete_to_cavity
from .geometry import TagOptions, TagSpec, plane_lattice, small_plane, study_lattices
from .harp import PhaseField, dilate, find_phase_points, newton_search
from .lattice import (
    TagLattice,
    mean_spacing,
    noise_sigma,
    signed_family,
    signed_targets,
    straight_lattice,
)
from .options import MAX_MOTION_TAGS, TrackingOptions
from .phase import GaborFilter, PhaseMap, gabor_bank, wrap
from .refine import DenseRefiner, dense_grid
from .tracks import DENSE, INTERSECTION, TAG_LINE, ControlTracks

__all__ = ["ControlTracks", "track_plane", "track_study"]

_CONVERGED = 0.35  # rad: largest phase residual of a found point
_NEIGHBORS = 12
_REACH = 0.8  # pixels: tracked ED pixel to myocardium pixel, see _certainty
# a plane whose median tag SNR is below this shows no tags: pure noise gives ~1 (the largest
# of a filter bank's responses over its noise amplitude), faded tags at the contrast floor 4
_NO_TAGS_SNR = 2.0
_HANDOFF_CHECK = 0.9  # look for the signed SPAMM family every frame below this x ED tag SNR
_HANDOFF_RATIO = 1.0  # the signed family's tag SNR at the hand-off: the tag family's at least
# ... and it carries the ED lattice: the mean resultant length of its measured phases about
# the ones the ED tag phases predict, which is about the fraction of the points it locates
# (the rest random), is at least one half: most points follow the lattice
_HANDOFF_COHERENCE = 0.5
DENSE_STEP_TAGS = 3 / 7
"""``dense_spacing="auto"`` of :func:`track_plane`, tag spacings (0.3 mm at 0.7 mm mouse tags)."""


def _validate(images, mask, name) -> tuple[np.ndarray, np.ndarray]:
    imgs = np.asarray(images, float)
    if imgs.ndim != 3 or imgs.shape[0] < 1:
        raise InputError(f"{name}: images must be (frames, rows, cols), got shape {imgs.shape}")
    if not np.all(np.isfinite(imgs)):
        raise InputError(f"{name}: images contain NaN or inf values")
    m = np.asarray(mask)
    if m.shape != imgs.shape[1:]:
        raise GeometryError(
            f"{name}: mask shape {m.shape} is not the image grid {imgs.shape[1:]}; "
            "resample the ED myocardium mask onto the cine grid"
        )
    m = m.astype(bool)
    if not m.any():
        raise TrackingError(f"{name}: the ED myocardium mask is empty; give a non-empty mask")
    return imgs, m


def _certainty(points: np.ndarray, shape, reach: float, erode: float = 0.0) -> np.ndarray:
    """Myocardium weight (rows, cols) from tracked pixel positions (N, 2).

    A pixel is myocardium when a tracked ED pixel lies within ``reach`` (< 1)
    pixels of it, which fills the gaps of stretched tissue without reaching into
    the blood; the result is eroded by ``erode`` pixels.
    """
    occ = np.zeros(shape, bool)
    base = np.floor(points).astype(int)
    for corner in ((0, 0), (1, 0), (0, 1), (1, 1)):
        c = base + corner
        ok = (np.hypot(*(c - points).T) <= reach) & (c[:, 0] >= 0) & (c[:, 1] >= 0)
        ok &= (c[:, 0] < shape[1]) & (c[:, 1] < shape[0])
        occ[c[ok, 1], c[ok, 0]] = True
    if erode > 0:
        occ = ndimage.distance_transform_edt(occ) > erode
    return occ.astype(float)


def _spread_along(points: np.ndarray, moved: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Tracked stripe-plane pixels and copies of them shifted along the stripes.

    Stripes observe only the motion along their normal, so the pixels tracked
    on them keep their ED position along the stripes while the wall moves there
    too (wall thickening and inward motion in a long-axis view): a certainty of
    the tracked pixels alone drifts off the moving wall and shrinks.  The copies
    cover that unobserved motion, shifted by up to the median motion the pixels
    made across the stripes (the scale of the plane's motion, from the data) in
    steps of half a pixel (no gap under ``_REACH``).

    Parameters
    ----------
    points : ndarray of shape (N, 2)
        Tracked pixel positions ``(i, j)`` of a frame, pixels.
    moved : ndarray of shape (N, 2)
        Their displacements from ED, pixels.
    normal : ndarray of shape (2,)
        The stripes' wave vector (any length, rad/pixel).

    Returns
    -------
    ndarray of shape (M, 2)
        ``points`` and their shifted copies, pixels.
    """
    across = normal / np.linalg.norm(normal)
    along = np.array([-across[1], across[0]])
    reach = float(np.median(np.abs(moved @ across)))
    shifts = np.arange(0.5, reach + 0.25, 0.5)
    offsets = np.concatenate([[0.0], shifts, -shifts])
    return (points[None] + offsets[:, None, None] * along).reshape(-1, 2)


def _masked_median(values: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Median over axis 1 of ``values`` (N, K, 2) where ``ok`` (N, K); NaN where none."""
    v = np.where(ok[..., None], values, np.inf)
    v.sort(axis=1)
    count = ok.sum(axis=1)
    lo = np.clip((count - 1) // 2, 0, None)
    hi = np.clip(count // 2, 0, None)
    rows = np.arange(len(v))
    med = 0.5 * (v[rows, lo] + v[rows, hi])
    med[count == 0] = np.nan
    return med


def _dense_step(field, pred, ref, target, nbr, nominal, spacing):
    """Track the ED myocardial pixels into one frame, regularized by their neighbors.

    Newton from the prediction; a result is reliable when it converged without
    wandering more than 0.3 tag spacings.  Each pixel's displacement is compared
    with the median over its reliable neighbors; outliers are searched again from
    that median and, failing that, take it.  Returns positions (N, 2).
    """
    x, res = newton_search(field, pred, target, nominal)
    reliable = (res < _CONVERGED) & (np.hypot(*(x - pred).T) < 0.3 * spacing)
    disp = x - ref
    med = _masked_median(disp[nbr], reliable[nbr])
    med = np.where(np.isnan(med), pred - ref, med)  # no reliable neighbor: the prediction
    bad = np.flatnonzero(~reliable | (np.hypot(*(disp - med).T) > 0.25 * spacing))
    if bad.size:
        start = ref[bad] + med[bad]
        xb, rb = newton_search(field, start, target[bad], nominal)
        ok = (rb < _CONVERGED) & (np.hypot(*(xb - start).T) < 0.25 * spacing)
        x[bad] = np.where(ok[:, None], xb, start)
    return x


def _control_step(field, target, prior, prev, nominal, spacing):
    """Search control points from the dense-field prior, the previous position as fallback.

    A point that converges nowhere within 0.3 tag spacings of its prior keeps the
    prior and an infinite residual (flagged invalid).  Returns positions (N, 2),
    residuals (N,), amplitudes (N, 2) and the deviation from the prior (N,), pixels.
    """
    x, res = newton_search(field, prior, target, nominal)
    dev = np.hypot(*(x - prior).T)
    xb, rb = newton_search(field, prev, target, nominal)
    devb = np.hypot(*(xb - prior).T)
    take = (rb < _CONVERGED) & ((devb < dev) | (res >= _CONVERGED))
    x[take], res[take], dev[take] = xb[take], rb[take], devb[take]
    lost = (dev > 0.3 * spacing) | (res >= _CONVERGED)
    x[lost], res[lost] = prior[lost], np.inf
    return x, res, field.sample(x)[2], np.where(lost, 0.0, dev)


def _ed_points(field, mask, nominal, tag_lines):
    """Control points at ED: positions, kind, tag set observed (-1 = both).

    A grid gives its tag intersections (phases (pi, pi)) and, with
    ``tag_lines``, the tag-line points midway between them.  Stripes give points
    along the tag lines (phase pi), half a tag spacing apart along each line.
    """
    if len(nominal) == 1:
        spacing = 2 * np.pi / np.hypot(*nominal[0])
        p = find_phase_points(field, mask, (np.pi,), nominal, min_distance=0.5 * spacing)
        return p, np.full(len(p), TAG_LINE), np.zeros(len(p), int)
    targets = [(np.pi, np.pi)] + ([(np.pi, 0.0), (0.0, np.pi)] if tag_lines else [])
    pts, kind, direc = [], [], []
    for n, tgt in enumerate(targets):
        p = find_phase_points(field, mask, tgt, nominal)
        pts.append(p)
        kind.append(np.full(len(p), INTERSECTION if n == 0 else TAG_LINE))
        direc.append(np.full(len(p), -1 if n == 0 else (0 if tgt[1] == 0 else 1)))
    return np.concatenate(pts), np.concatenate(kind), np.concatenate(direc)


class _PlaneTracker:
    """Per-plane tracking state: ED setup, then :meth:`step` per frame, then :meth:`tracks`.

    All positions are crop pixel coordinates ``(i, j)``.
    """

    def __init__(self, imgs, m, geometry, lattice: TagLattice, opt: TrackingOptions,
                 dense_spacing: float | str | None, name: str):
        k = lattice.wavevectors
        self.k, self.opt, self.name, self.geometry, self.m = k, opt, name, geometry, m
        self.dense_spacing = dense_spacing
        self.spacing = mean_spacing(k)
        self.motion_px = MAX_MOTION_TAGS * self.spacing if opt.max_motion is None \
            else opt.max_motion / float(geometry.spacing.min())
        jj, ii = np.nonzero(dilate(m, self.motion_px + 2))
        self.lo = np.array([ii.min(), jj.min()])
        crop = (slice(self.lo[1], jj.max() + 1), slice(self.lo[0], ii.max() + 1))
        self.crop, self.shape = crop, imgs.shape
        cm = m[crop]
        self.cm = cm
        self.filt = self._filter(k)
        self.frames = imgs[:, crop[0], crop[1]]
        self.sigma = [noise_sigma(frame) for frame in self.frames]  # image noise per frame
        self.dense = np.argwhere(cm)[:, ::-1].astype(float)
        self.handoff: int | None = None  # frame whose image resolved the signed family
        self.erosion = opt.mask_erosion  # of the filters' certainty, pixels; 0 after the hand-off
        self.held = False  # the last frame showed no tags (see _hold)
        self._setup_ed()

    def _filter(self, k: np.ndarray) -> GaborFilter:
        """The Gabor bank of tag sets ``k`` (D, 2) on the crop."""
        opt = self.opt
        spacing = mean_spacing(k)
        banks = [gabor_bank(kd, **opt.bank) for kd in k]
        # the certainty keeps motion_px + 2 pixels from the crop edges: no wrap-around padding
        exact = opt.masked and 2 * (self.motion_px + 2) >= 3 * opt.sigma * spacing
        return GaborFilter(self.cm.shape, banks, opt.sigma * spacing, pad=0 if exact else None)

    # ------------------------------------------------------------------ ED
    def _setup_ed(self) -> None:
        """ED tag points, dense grid, targets, neighbors, refiner and frame-0 state."""
        opt, dense, cm, k = self.opt, self.dense, self.cm, self.k
        ed_cert = self._moving_certainty(dense) if opt.masked else None
        field = PhaseField(self.filt(self.frames[0], ed_cert))
        self.maps = [field.pm]
        ctrl, kind, direc = _ed_points(field, cm, k, opt.tag_lines)
        if len(ctrl) == 0:
            what = "tag intersection" if len(k) == 2 else "tag line"
            raise TrackingError(f"{self.name}: no {what} inside the ED myocardium mask")
        self.ctrl, self.n_tag = ctrl, len(ctrl)
        step = _dense_step_px(self.dense_spacing, self.spacing, self.geometry)
        sel = dense_grid(dense, ctrl, self.lo, step) if step is not None else np.zeros(0, int)
        self.sel = sel
        self.kind = np.concatenate([kind, np.full(len(sel), DENSE)])
        self.direc = np.concatenate([direc, np.full(len(sel), -1 if len(k) == 2 else 0)])
        self.tgt_c, self.tgt_d = _ed_targets(kind, direc, len(k)), field.sample(dense)[0]
        grad_c, amp_c = field.sample(ctrl)[1:]
        self.grad = np.concatenate([grad_c, field.sample(dense[sel])[1]])
        self.amp_ref = np.median(amp_c, axis=0)
        amp_c = np.concatenate([amp_c, field.sample(dense[sel])[2]])
        self._neighbors()
        # local tag-model fits (of every control point: the Gabor phase of the tag points is
        # biased at the wall boundary too) need a grid and >= 3 grid points
        self.refiner = DenseRefiner(opt.dense_sigma * self.spacing, k, self.frames[0],
                                    cm.astype(float), np.concatenate([ctrl, dense[sel]]),
                                    tol=_CONVERGED) \
            if len(sel) >= 3 and len(k) == 2 else None
        self._start(field, ed_cert, amp_c)

    def _neighbors(self) -> None:
        """Nearest ED myocardial pixels of every dense pixel, tag point and dense track."""
        dense, ctrl, sel = self.dense, self.ctrl, self.sel
        n_nbr = max(1, min(_NEIGHBORS, len(dense) - 1))
        tree = cKDTree(dense)
        self.nbr_d = tree.query(dense, k=n_nbr + 1)[1][:, 1:] if len(dense) > 1 \
            else np.zeros((1, 1), int)
        self.nbr_c = tree.query(ctrl, k=n_nbr)[1].reshape(self.n_tag, -1)
        self.nbr_s = np.concatenate(
            [self.nbr_c, tree.query(dense[sel], k=n_nbr)[1].reshape(len(sel), n_nbr)]
        )

    def _start(self, field: PhaseField, ed_cert: np.ndarray | None, amp_c: np.ndarray) -> None:
        """Trajectory arrays with frame 0 filled; refuses an ED plane without tag contrast."""
        opt, dense, sel, ctrl = self.opt, self.dense, self.sel, self.ctrl
        n_frames, n_ctrl = self.frames.shape[0], self.n_tag + len(sel)
        self.xd = np.empty((n_frames, len(dense), 2))
        self.xc = np.empty((n_frames, n_ctrl, 2))
        self.conf = np.empty((n_frames, n_ctrl))
        self.snr = np.empty((n_frames, n_ctrl))
        self.resid = np.zeros((n_frames, n_ctrl))
        self.xd[0], self.xc[0] = dense, np.concatenate([ctrl, dense[sel]])
        noise = self._noise(0, ed_cert)
        # no response at all (an ED myocardium the eroded certainty leaves empty) is no contrast
        with np.errstate(divide="ignore", invalid="ignore"):
            self.conf[0] = np.nan_to_num(np.clip(np.min(amp_c / self.amp_ref, axis=1), 0, 1))
        self.snr[0] = _snr(amp_c, noise, self.xc[0])
        self.snr_dense = [float(np.median(_snr(field.sample(dense)[2], noise, dense)))]
        if np.median(self.snr[0]) < opt.min_tag_snr:
            raise TrackingError(
                f"{self.name}: the ED myocardium shows no tag contrast (median tag amplitude "
                f"{np.median(self.snr[0]):.1f}x the noise amplitude, need {opt.min_tag_snr:g}x);"
                " the images look untagged or the tag spacing/angles do not match the tags"
            )

    # -------------------------------------------------------------- frames
    def step(self, t: int) -> None:
        """Track every point into frame ``t`` (frames before it are done)."""
        if self.held and self.opt.handoff and self.handoff is None:
            # back from a hold: the tags may have faded past the tag family meanwhile
            self.xd[t], self.xc[t] = self.xd[t - 1], self.xc[t - 1]
            self._try_hand_off(t)
        opt, k, sp, xd = self.opt, self.k, self.spacing, self.xd
        pred = xd[t - 1] + 0.5 * (xd[t - 1] - xd[t - 2]) if t >= 2 else xd[0].copy()
        for _ in range(opt.passes):
            cert = self._moving_certainty(pred) if opt.masked else None
            field = PhaseField(self.filt(self.frames[t], cert))
            xd[t] = pred = _dense_step(field, pred, self.dense, self.tgt_d, self.nbr_d, k, sp)
        self.maps.append(field.pm)
        # tag contrast over the point and its dense neighborhood, in noise units
        noise = self._noise(t, cert)
        snr_d = _snr(field.sample(xd[t])[2], noise, xd[t])
        self.snr_dense.append(float(np.median(snr_d)))
        # a held plane resumes only once its tags are back above the contrast floor: below
        # it a search follows faded tags off the material and the few points over the
        # floor are then valid at the wrong place
        self.held = self.snr_dense[-1] < (opt.min_tag_snr if self.held else _NO_TAGS_SNR)
        if self.held:
            self._hold(t)
            return
        n_tag, sel = self.n_tag, self.sel
        prior = self.ctrl + np.median((xd[t] - self.dense)[self.nbr_c], axis=1)
        x, res, amp, dev = _control_step(field, self.tgt_c, prior, self.xc[t - 1, :n_tag], k, sp)
        x_s, res_s = xd[t, sel], np.full(len(sel), np.inf)
        if self.refiner is not None:
            xr, rr = self.refiner.step(self.frames[t], self._fit_certainty(t),
                                       np.concatenate([x, x_s]))
            placed = np.isfinite(rr[:n_tag])  # else the tag point keeps its Gabor position
            x[placed], res[placed] = xr[:n_tag][placed], rr[:n_tag][placed]
            x_s, res_s = xr[n_tag:], rr[n_tag:]
        elif len(k) == 1 and len(sel):  # stripes: the dense field's own phase match
            res_s = np.abs(wrap(self.tgt_d[sel] - field.sample(x_s)[0])).max(axis=1)
        amp_s = field.sample(x_s)[2]
        self.xc[t] = np.concatenate([x, x_s])
        self.resid[t] = np.concatenate([res, res_s])
        amp, dev = np.concatenate([amp, amp_s]), np.concatenate([dev, np.zeros(len(sel))])
        conf = np.clip(np.min(amp / self.amp_ref, axis=1), 0, 1) / (1 + (dev / (0.35 * sp)) ** 4)
        conf[~np.isfinite(self.resid[t])] = 0.0
        self.conf[t] = conf
        snr_c = _snr(amp, noise, self.xc[t])
        self.snr[t] = np.minimum(snr_c, np.median(snr_d[self.nbr_s], axis=1))
        faded = self.snr_dense[-1] < _HANDOFF_CHECK * self.snr_dense[0]
        if self.opt.handoff and self.handoff is None and (faded or t % 3 == 0) \
                and t + 1 < len(self.frames):
            self._try_hand_off(t)

    def _hold(self, t: int) -> None:
        """Frame ``t`` shows the plane no tags (its material left the slab, as a basal slice's
        does in systole): searches would follow the noise, so every point keeps its last
        position, unobserved, until the tags return: until the plane's median tag SNR is
        back at the contrast floor ``min_tag_snr`` (it enters the hold below
        ``_NO_TAGS_SNR``), or the signed SPAMM family takes over (:meth:`_try_hand_off`)."""
        self.xd[t], self.xc[t] = self.xd[t - 1], self.xc[t - 1]
        self.resid[t], self.conf[t], self.snr[t] = np.inf, 0.0, 0.0

    def _try_hand_off(self, t: int) -> None:
        """Track the signed SPAMM family from frame ``t + 1`` on once it carries the tags
        (from frame ``t`` itself on the return from a hold, see :meth:`_hold`).

        Magnitude 1-1 SPAMM ``|f cos a cos b + (1 - f)|`` has energy at the tag
        wave vectors only while ``f > 1/2``, and its tag phase is biased by the
        offset ``1 - f`` before that (the dark lines move off the tag
        centers); the signed pattern's own family
        (:func:`~sdm_logic.tagging.lattice.signed_family`) is unbiased and grows
        as the tags fade.  Once its tag SNR over the tracked myocardium reaches
        the contrast floor ``min_tag_snr`` (its tracks would be observed) and the
        tag family's, and its phases follow the ED lattice (coherence
        ``_HANDOFF_COHERENCE``: an image without the signed pattern, e.g.
        saturation tags, shows the new family's filters only anatomy), every
        point's target in it is derived from its phases in the straight ED
        lattice (:func:`~sdm_logic.tagging.lattice.straight_lattice`: not its own ED
        measurement's boundary bias, which the new family's filter does not share)
        and :func:`~sdm_logic.tagging.lattice.signed_targets` (the measurement in
        frame ``t`` only resolves the one global sign a magnitude image hides),
        so no tracking error is carried over.
        """
        opt, xd = self.opt, self.xd
        k, a = signed_family(self.k)
        filt = self._filter(k)
        cert = self._moving_certainty(xd[t], erode=0.0) if opt.masked else None
        field = PhaseField(filt(self.frames[t], cert))
        noise = filt.noise_amplitude(self.sigma[t], cert)
        phase_d, _, amp_d = field.sample(xd[t])
        snr = np.median(_snr(amp_d, noise, xd[t]))
        if not (snr >= opt.min_tag_snr and snr >= _HANDOFF_RATIO * self.snr_dense[-1]):
            return
        ed_d = straight_lattice(self.tgt_d, self.dense, self.k)
        tgt_d, coherence = signed_targets(ed_d, a, phase_d, self.dense, self.k)
        if coherence.min() < _HANDOFF_COHERENCE:
            return
        phase_c, _, amp_c = field.sample(self.xc[t, :self.n_tag])
        ed_c = straight_lattice(self.tgt_c, self.ctrl, self.k)
        self.tgt_c = signed_targets(ed_c, a, phase_c, self.ctrl, self.k)[0]
        self.tgt_d, self.handoff, self.k, self.filt, self.erosion = tgt_d, t, k, filt, 0.0
        self.spacing = mean_spacing(k)
        self.amp_ref = np.median(amp_c, axis=0)
        if self.refiner is not None:
            self.refiner.hand_off(k, a, self.frames[t], self._fit_certainty(t), self.xc[t])

    def _moving_certainty(self, points: np.ndarray, erode: float | None = None) -> np.ndarray:
        """Myocardium weights (rows, cols) of the Gabor filters from the tracked dense pixels
        ``points`` (N, 2) of a frame, eroded by ``erode`` pixels (None: ``mask_erosion`` for
        the tag family, none for the signed family after the hand-off); stripe planes spread
        them along the stripes (:func:`_spread_along`), grid planes track both directions."""
        if len(self.k) == 1:
            points = _spread_along(points, points - self.dense, self.k[0])
        return _certainty(points, self.cm.shape, _REACH, self.erosion if erode is None else erode)

    def _fit_certainty(self, t: int) -> np.ndarray:
        """Myocardium weights (rows, cols) of the local tag fits in frame ``t``: the tracked
        pixels, completed up to the blood pool's edge (:mod:`.cavity`)."""
        return complete_to_cavity(self.frames[t], _certainty(self.xd[t], self.cm.shape, _REACH),
                                  self.spacing, self.sigma[t])

    def _noise(self, t: int, certainty: np.ndarray | None) -> float | np.ndarray:
        """Noise amplitude of the Gabor responses of frame ``t``: a map under a certainty."""
        return self.filt.noise_amplitude(self.sigma[t], certainty)

    # ------------------------------------------------------------ assembly
    def tracks(self, plane_index: int) -> ControlTracks:
        """The tracks of all frames, in full-image pixels and mm."""
        xc = self.xc
        if self.opt.smooth_frames:
            xc = _smooth_time(xc, self.resid < _CONVERGED, self.opt.smooth_frames)
        return _assemble(xc + self.lo, self.kind, self.direc, self.grad, self.conf, self.resid,
                         self.m, self.geometry, self.motion_px,
                         self.snr >= self.opt.min_tag_snr, plane_index)

    def phase(self) -> PhaseMap:
        """Gabor phase maps of the last pass of every frame, on the full image grid."""
        return _uncrop(self.maps, self.shape, self.crop)


def track_plane(
    images: np.ndarray,
    mask: np.ndarray,
    geometry: PlaneGeometry,
    *,
    options: TrackingOptions | None = None,
    tags: TagOptions | None = None,
    lattice: TagLattice | None = None,
    dense_spacing: float | Literal["auto"] | None = None,
    plane_index: int = 0,
    name: str = "plane",
    progress: Callable[[int, int], object] | None = None,
    return_phase: bool = False,
) -> ControlTracks | tuple[ControlTracks, PhaseMap]:
    """Find tag points at ED and track them (grid or stripe tags).

    Parameters
    ----------
    images : ndarray of shape (F, rows, cols)
        Tagged cine of one plane, indexed ``[frame, j, i]``; frame 0 is ED.
    mask : ndarray of shape (rows, cols), bool
        ED myocardium.
    geometry : PlaneGeometry
        The plane's position, mm LPS.
    options : TrackingOptions, optional
        How the tags are tracked (Gabor bank, mask, passes, smoothing, contrast
        floor, hand-off); None = ``TrackingOptions()``.
    tags : TagOptions, optional
        What is known of this plane's tags (spacing mm, angles deg, pattern);
        the rest is detected from the ED spectrum.  Not used with ``lattice``.
    lattice : TagLattice, optional
        The plane's tag sets, already found (e.g. by
        :func:`~sdm_logic.tagging.geometry.plane_lattice`).
    dense_spacing : float or "auto", optional
        Also return the dense pixel tracks of the ED myocardial pixels on a grid
        of this step, mm (rounded to whole pixels, at least 1; ``"auto"``:
        :data:`DENSE_STEP_TAGS` = 3/7 of the plane's mean tag spacing), as observations
        of both in-plane directions (one, the tag normal, for stripes;
        ``kind == DENSE``); grid pixels closer than half a step to a tag point
        are left out.  None: tag points only.
    plane_index : int
        Value stored in :attr:`ControlTracks.plane`.
    name : str
        Plane name for error messages.
    progress : callable, optional
        ``progress(frames_done, n_frames)`` after every frame; returning False
        cancels (:class:`~sdm_logic.errors.CancelledError`).
    return_phase : bool
        Also return the Gabor phase maps of the last pass (shape (F, D, rows,
        cols), amplitude 0 outside the analyzed region).  Phases follow the
        sign convention of :class:`~sdm_logic.tagging.lattice.TagLattice` and
        tag lines (dark) lie at phase ``pi``.

    Returns
    -------
    tracks : ControlTracks
    phase : PhaseMap, only if ``return_phase``

    Raises
    ------
    GeometryError
        Mask not on the image grid.
    ParameterError
        ``options`` not a TrackingOptions, ``dense_spacing`` not mm > 0, "auto" or None.
    TrackingError
        Empty mask, untagged images, tag spacing below 3 pixels, tags not the
        pattern given.

    Notes
    -----
    Every ED myocardial pixel is tracked on the Gabor phase (frame to frame,
    Newton steps toward its ED phases; along the phase gradient for stripes,
    whose motion along the tags is not observed); the tracked pixels give the
    moving myocardium certainty of the next frame (for stripes spread along the
    tags by the plane's motion across them, as the pixels do not follow the wall
    there) and the neighborhood median that re-seeds gross errors.  Control
    points are searched from the dense field's prediction (their previous
    position as fallback), always toward their ED phases, so errors do not
    accumulate from frame to frame; a point found nowhere near its prediction
    keeps the prediction and is flagged invalid.

    The dense tracks of a grid returned with ``dense_spacing`` start from the
    dense field and are then placed by Newton steps on phases of local
    least-squares fits of the grid-tag model (:mod:`~sdm_logic.tagging.refine`),
    which, unlike the Gabor phase, are not biased where the myocardium
    truncates the window: they keep the transmural gradient of the motion (wall
    thickening).  Their myocardium weights are the tracked pixels completed up
    to the blood pool's edge (:mod:`~sdm_logic.tagging.cavity`).  A refined
    point more than :data:`~sdm_logic.tagging.refine.MAX_JUMP_TAGS` tag spacings
    from the dense field, without enough myocardium in its window or without a
    phase match is flagged invalid.  Stripe planes use the dense field itself.

    Magnitude 1-1 SPAMM loses its energy at the tag frequency as the tags fade
    (``|f cos a cos b + 1 - f|`` stops crossing zero at ``f = 1/2``); the tracker
    then hands off to the signed pattern's family (see ``_PlaneTracker``), and
    the phase maps returned from that frame on are those of that family.

    References
    ----------
    Chen et al., IEEE TMI 29(1), 2010 (Gabor bank, ref. [4] of Yu et al. 2013);
    Osman et al., IEEE TMI 19(3), 2000 (HARP phase invariance).
    """
    imgs, m = _validate(images, mask, name)
    opt = _options(options)
    dense_spacing = check_dense_spacing(dense_spacing)
    if lattice is None:
        if not isinstance(tags, TagOptions | None):
            raise ParameterError(f"{name}: tags must be a TagOptions, got {type(tags).__name__}")
        lattice = plane_lattice(imgs[0], m, geometry, tags or TagOptions(), name=name)
    tracker = _PlaneTracker(imgs, m, geometry, lattice, opt, dense_spacing, name)
    n_frames = imgs.shape[0]
    for t in range(1, n_frames):
        tracker.step(t)
        if progress is not None and progress(t, n_frames - 1) is False:
            raise CancelledError(f"{name}: tracking cancelled at frame {t}")
    tracks = tracker.tracks(plane_index)
    return (tracks, tracker.phase()) if return_phase else tracks


def _options(options: TrackingOptions | None) -> TrackingOptions:
    """``options``, or the defaults; anything else is refused."""
    if options is None:
        return TrackingOptions()
    if not isinstance(options, TrackingOptions):
        raise ParameterError(
            f"options must be a TrackingOptions (TrackingOptions.from_dict for a dict), "
            f"got {type(options).__name__}"
        )
    return options


def _dense_step_px(dense_spacing, tag_px: float, geometry: PlaneGeometry) -> float | None:
    """Grid step of the dense tracks, pixels: mm converted, ``"auto"`` from the tag spacing."""
    if dense_spacing is None:
        return None
    if dense_spacing == "auto":
        return DENSE_STEP_TAGS * tag_px
    return dense_spacing / float(geometry.spacing.min())


def _snr(amp: np.ndarray, noise: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    """Tag SNR (N,) at points (N, 2): the least of the amplitudes (N, D) over the noise
    amplitude there; 0 where the filters gave no response (a point off the certainty)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num(np.min(amp, axis=1) / _sample(noise, x), nan=0.0, posinf=np.inf)


def _sample(values: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    """A constant, or a map (rows, cols) sampled bilinearly at points (N, 2) ``(i, j)``."""
    if np.isscalar(values) or np.ndim(values) == 0:
        return np.full(len(x), float(values))
    finite = np.where(np.isfinite(values), values, 1e300)
    return ndimage.map_coordinates(finite, [x[:, 1], x[:, 0]], order=1, mode="nearest")


def _smooth_time(x, ok, half):
    """Binomial smoothing over +-``half`` frames of trajectories (F, N, 2); ED stays fixed."""
    n_frames = x.shape[0]
    kernel = np.array([math.comb(2 * half, i) for i in range(2 * half + 1)], float)
    out = x.copy()
    weight = ok.astype(float)
    weight[0] = 1.0
    for t in range(1, n_frames):
        idx = np.clip(np.arange(t - half, t + half + 1), 0, n_frames - 1)
        wt = kernel[:, None] * weight[idx]
        total = wt.sum(axis=0)
        good = (total > 0) & ok[t]
        mean = np.einsum("fn,fnc->nc", wt, x[idx]) / np.maximum(total, 1e-12)[:, None]
        out[t, good] = mean[good]
    return out


def _ed_targets(kind, direc, n_dir):
    """ED phases of the control points, (N, D): (pi, pi) intersections, (pi, 0)/(0, pi)
    grid tag lines, pi on stripe tag lines."""
    tgt = np.full((len(kind), n_dir), np.pi)
    if n_dir == 2:
        line = kind == TAG_LINE
        tgt[line & (direc == 0), 1] = 0.0
        tgt[line & (direc == 1), 0] = 0.0
    return tgt


def _assemble(full, kind, direc, grad, conf, resid, mask, geometry, motion_px,
              contrast, plane_index) -> ControlTracks:
    rows, cols = mask.shape
    inside = (
        (full[..., 0] >= 0) & (full[..., 0] <= cols - 1)
        & (full[..., 1] >= 0) & (full[..., 1] <= rows - 1)
    )
    plausible = ndimage.distance_transform_edt(~mask) <= motion_px
    near = np.round(np.clip(full, 0, np.array([cols, rows]) - 1)).astype(int)
    valid = (
        inside
        & plausible[near[..., 1], near[..., 0]]
        & contrast
        & (resid < _CONVERGED)
    )
    n_ctrl = len(kind)
    basis = np.zeros((n_ctrl, 3, 2))
    one = direc >= 0  # one observed direction: the ED normal of tag set ``direc``
    basis[~one] = geometry.basis
    g = grad[np.flatnonzero(one), direc[one]] / geometry.spacing
    normal = g @ geometry.basis.T
    basis[one, :, 0] = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    positions = geometry.index_to_physical(full)
    return ControlTracks(
        ed_positions=positions[0].copy(),
        positions=positions,
        basis=basis,
        valid=valid,
        confidence=conf,
        plane=np.full(n_ctrl, plane_index),
        kind=kind,
        pixels=full,
        residual=resid,
    )


def _uncrop(maps: list[PhaseMap], shape, crop) -> PhaseMap:
    n_frames, rows, cols = shape
    n_dir = maps[0].phase.shape[0]
    phase = np.zeros((n_frames, n_dir, rows, cols))
    amp = np.zeros((n_frames, n_dir, rows, cols))
    kv = np.zeros((n_frames, n_dir, rows, cols, 2))
    for f, pm in enumerate(maps):
        phase[f][:, crop[0], crop[1]] = pm.phase
        amp[f][:, crop[0], crop[1]] = pm.amplitude
        kv[f][:, crop[0], crop[1]] = pm.wavevector
    return PhaseMap(phase, amp, kv)


def _plane_jobs(study: CineStudy) -> list[tuple[int, CinePlane, np.ndarray]]:
    """``(plane index, plane, ED myocardium mask)`` of every plane with myocardium."""
    jobs = []
    for n, p in enumerate(study.planes):
        if p.labels is None:
            raise TrackingError(f"plane {p.name}: no ED label map; read_labels() first")
        mask = p.labels == study.myocardium_label
        if mask.any():
            jobs.append((n, p, mask))
    if not jobs:
        raise TrackingError(
            f"study {study.name}: no plane has myocardium (label {study.myocardium_label}) "
            "in its ED label map; check myocardium_label"
        )
    return jobs


def track_study(
    study: CineStudy,
    *,
    options: TrackingOptions | None = None,
    tags: TagSpec = None,
    lattices: dict[str, TagLattice] | None = None,
    dense_spacing: float | Literal["auto"] | None = None,
    workers: int = 2,
    progress: Callable[[float, str], object] | None = None,
) -> ControlTracks:
    """Track the control points of every labeled plane of a study.

    Parameters
    ----------
    study : CineStudy
        Planes with ED label maps; the myocardium is ``study.myocardium_label``.
        Planes whose label map holds no myocardium contribute no points.
    options : TrackingOptions, optional
        How the tags of every plane are tracked; None = ``TrackingOptions()``.
    tags : TagOptions or mapping, optional
        What is known of the tags, for all planes or per plane name or kind
        (:data:`~sdm_logic.tagging.geometry.TagSpec`); the rest is detected.
    lattices : dict of str to TagLattice, optional
        Tag lattices by plane name, already found (e.g. by
        :func:`~sdm_logic.tagging.geometry.study_lattices`); ``tags`` is then
        not used and planes without one are not tracked.
    dense_spacing : float or "auto", optional
        Grid step of the dense pixel tracks, mm (:func:`track_plane`); None: tag
        points only.
    workers : int
        Planes tracked in parallel threads.
    progress : callable, optional
        ``progress(fraction, message)`` after every tracked frame of every
        plane; returning False cancels (:class:`~sdm_logic.errors.CancelledError`).

    Returns
    -------
    ControlTracks
        All planes' points, ``plane`` indexing ``study.planes``.  A plane whose
        myocardium, as the filters see it (eroded by ``options.mask_erosion``),
        is small (:func:`~sdm_logic.tagging.geometry.small_plane`: an apical cap,
        or the scattered partial-volume pixels of a slice grazing the base) and
        shows no tags contributes none.
    """
    options, dense_spacing = _options(options), check_dense_spacing(dense_spacing)
    jobs = _plane_jobs(study)
    if lattices is None:
        lattices = study_lattices(study, tags)
    jobs = [job for job in jobs if job[1].name in lattices]
    done, total, lock = [0], sum(p.images.shape[0] - 1 for _, p, _ in jobs), threading.Lock()
    cancelled = threading.Event()

    def report(name):
        def frame_done(t, n_frames):
            if cancelled.is_set():
                return False
            with lock:
                done[0] += 1
                answer = None if progress is None else progress(
                    done[0] / max(total, 1), f"tracking {name}: frame {t}/{n_frames}"
                )
            if answer is False:
                cancelled.set()
            return answer
        return frame_done

    def run(job):
        n, p, mask = job
        lattice = lattices[p.name]
        try:
            return track_plane(p.images, mask, p.geometry, options=options, lattice=lattice,
                               dense_spacing=dense_spacing, plane_index=n, name=p.name,
                               progress=report(p.name))
        except TrackingError:
            seen = mask if not options.masked else _certainty(
                np.argwhere(mask)[:, ::-1].astype(float), mask.shape, _REACH,
                options.mask_erosion) > 0
            if small_plane(seen, float(lattice.spacing_px().mean())):
                return None  # an apical cap or a grazing sliver: too little to show tags
            raise

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        tracks = [t for t in pool.map(run, jobs) if t is not None]
    if not tracks:
        raise TrackingError(f"study {study.name}: no plane has tag points in its myocardium")
    return ControlTracks.concatenate(tracks)
