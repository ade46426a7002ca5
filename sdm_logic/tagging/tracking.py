"""Control point tracks from grid-tagged cine planes.

Per plane: nominal tag wave vectors from the ED spectrum; Gabor-bank phase maps
restricted to the moving myocardium (normalised convolution); tag
intersections and tag-line points at ED; then phase-invariance (HARP) tracking
of every ED myocardial pixel, frame to frame toward its ED phase pair, with the
displacement of each pixel checked against the median of its reliable
neighbours (outliers are searched again from that median).  The tracked pixels
give the next frame's myocardium mask; the control points are searched from
the dense field's prediction and smoothed in time.  Optionally
(``dense_spacing``) a grid of ED myocardial pixels is returned as well, as
two-direction in-plane observations, seeded by the dense field and placed on
local tag-model fits that keep the wall thickening (:mod:`.refine`).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import GeometryError, InputError, ParameterError, TrackingError
from ..imageio import CineStudy, PlaneGeometry
from .harp import PhaseField, dilate, find_phase_points, newton_search
from .phase import (
    MIN_SPACING_PX,
    GaborFilter,
    PhaseMap,
    estimate_tag_wavevectors,
    gabor_bank,
)
from .refine import DenseRefiner, dense_grid
from .tracks import DENSE, INTERSECTION, TAG_LINE, ControlTracks

__all__ = ["ControlTracks", "track_plane", "track_study"]

_CONVERGED = 0.35  # rad: largest phase residual of a found point
_NEIGHBOURS = 12
_REACH = 0.8  # pixels: tracked ED pixel to myocardium pixel, see _certainty


def _wavevectors(image, geometry, tag_spacing, tag_angles, name) -> np.ndarray:
    """Nominal wave vectors (2, 2) in rad/pixel from the user's mm/deg or the spectrum."""
    px = geometry.spacing
    if tag_spacing is not None and tag_angles is not None:
        theta = np.deg2rad(np.asarray(tag_angles, float).reshape(2))
        kphys = 2 * np.pi / float(tag_spacing) * np.stack([np.cos(theta), np.sin(theta)], 1)
        k = kphys * px
    else:
        k = estimate_tag_wavevectors(image, name=name)
        if tag_spacing is not None:
            kphys = k / px
            k = k * (2 * np.pi / float(tag_spacing)) / np.hypot(*kphys.T)[:, None]
        elif tag_angles is not None:
            theta = np.deg2rad(np.asarray(tag_angles, float).reshape(2))
            mag = np.hypot(*(k / px).T)
            k = mag[:, None] * np.stack([np.cos(theta), np.sin(theta)], 1) * px
    spacing_px = 2 * np.pi / np.hypot(*k.T)
    if np.any(spacing_px < MIN_SPACING_PX):
        raise TrackingError(
            f"{name}: tag spacing {spacing_px.min():.2f} px ({spacing_px.min() * px.min():.3f} mm) "
            f"is below the {MIN_SPACING_PX:.0f}-pixel minimum these images can support; "
            "check tag_spacing (mm) or use images with finer pixels"
        )
    if abs(np.linalg.det(k)) < 0.2 * np.prod(np.hypot(*k.T)):
        raise TrackingError(f"{name}: the two tag directions are (nearly) parallel; need a grid")
    return k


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
    """Track the ED myocardial pixels into one frame, regularised by their neighbours.

    Newton from the prediction; a result is reliable when it converged without
    wandering more than 0.3 tag spacings.  Each pixel's displacement is compared
    with the median over its reliable neighbours; outliers are searched again from
    that median and, failing that, take it.  Returns positions (N, 2).
    """
    x, res = newton_search(field, pred, target, nominal)
    reliable = (res < _CONVERGED) & (np.hypot(*(x - pred).T) < 0.3 * spacing)
    disp = x - ref
    med = _masked_median(disp[nbr], reliable[nbr])
    med = np.where(np.isnan(med), pred - ref, med)  # no reliable neighbour: the prediction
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
    """Tag intersections and tag-line points at ED: positions, kind, tag direction."""
    targets = [(np.pi, np.pi)] + ([(np.pi, 0.0), (0.0, np.pi)] if tag_lines else [])
    pts, kind, direc = [], [], []
    for n, tgt in enumerate(targets):
        p = find_phase_points(field, mask, tgt, nominal)
        pts.append(p)
        kind.append(np.full(len(p), INTERSECTION if n == 0 else TAG_LINE))
        direc.append(np.full(len(p), 0 if tgt[1] == 0 else 1))
    return np.concatenate(pts), np.concatenate(kind), np.concatenate(direc)


def track_plane(
    images: np.ndarray,
    mask: np.ndarray,
    geometry: PlaneGeometry,
    *,
    tag_spacing: float | None = None,
    tag_angles: tuple[float, float] | None = None,
    sigma: float = 0.5,
    n_orientations: int = 3,
    orientation_range: float = 20.0,
    n_spacings: int = 3,
    spacing_range: tuple[float, float] = (0.8, 1.35),
    masked: bool = True,
    mask_erosion: float = 1.0,
    passes: int = 2,
    smooth_frames: int = 1,
    tag_lines: bool = True,
    dense_spacing: float | None = None,
    dense_sigma: float = 0.5,
    max_motion: float = 1.0,
    min_tag_snr: float = 4.0,
    plane_index: int = 0,
    name: str = "plane",
    return_phase: bool = False,
) -> ControlTracks | tuple[ControlTracks, PhaseMap]:
    """Find tag intersections (and tag-line points) at ED and track them.

    Parameters
    ----------
    images : ndarray of shape (F, rows, cols)
        Grid-tagged cine of one plane, indexed ``[frame, j, i]``; frame 0 is ED.
    mask : ndarray of shape (rows, cols), bool
        ED myocardium.
    geometry : PlaneGeometry
        The plane's position, mm LPS.
    tag_spacing : float, optional
        Tag spacing, mm; estimated from the ED spectrum when None.
    tag_angles : (float, float), optional
        Directions of the two tag normals (wave vectors), degrees from the image
        ``i`` axis toward ``j``; estimated when None.
    sigma : float
        Gabor envelope standard deviation, nominal tag spacings.
    n_orientations, orientation_range, n_spacings, spacing_range
        Gabor bank layout (see :func:`~sdm_logic.tagging.gabor_bank`).
    masked : bool
        Restrict filters and fits to the tracked myocardium; False uses the
        whole image.
    mask_erosion : float
        The filters see the tracked myocardium eroded by this many pixels
        (partial-volume boundary pixels and a lagging mask let blood and lung in).
    passes : int
        Filtering passes per frame; each later pass uses the mask of the
        positions just tracked instead of the temporal prediction.
    smooth_frames : int
        Half-width of the binomial temporal filter applied to the control
        trajectories (frames with a converged phase match only); 0 disables.
    tag_lines : bool
        Add tag-line points midway between intersections (one observed direction).
    dense_spacing : float, optional
        Also return the dense pixel tracks of the ED myocardial pixels on a grid
        of this step, mm (rounded to whole pixels, at least 1), as observations
        of both in-plane directions (``kind == DENSE``); grid pixels closer than
        half a step to a tag point are left out.  None: tag points only.
    dense_sigma : float
        Window (Gaussian standard deviation, nominal tag spacings) of the local
        tag-model fits that place the dense tracks (see Notes).
    max_motion : float
        Largest plausible distance of myocardium from its ED mask, mm: the
        analysed region is the ED mask dilated by it (plus 2 pixels) and points
        beyond it are flagged invalid.
    min_tag_snr : float
        Points whose tag amplitude is below this many times the amplitude of
        pure image noise (noise estimated per frame) have lost tag contrast and
        are invalid.
    plane_index : int
        Value stored in :attr:`ControlTracks.plane`.
    name : str
        Plane name for error messages.
    return_phase : bool
        Also return the Gabor phase maps of the last pass (shape (F, 2, rows,
        cols), amplitude 0 outside the analysed region).  Phases follow the
        sign convention of :func:`~sdm_logic.tagging.estimate_tag_wavevectors`
        and tag lines (dark, ``1 - cos`` modulation) lie at phase ``pi``.

    Returns
    -------
    tracks : ControlTracks
    phase : PhaseMap, only if ``return_phase``

    Raises
    ------
    GeometryError
        Mask not on the image grid.
    TrackingError
        Empty mask, untagged images, tag spacing below 3 pixels.

    Notes
    -----
    Every ED myocardial pixel is tracked on the Gabor phase (frame to frame,
    Newton steps toward its ED phase pair); the tracked pixels give the moving
    myocardium certainty of the next frame and the neighbourhood median that
    re-seeds gross errors.  Control points are searched from the dense field's
    prediction (their previous position as fallback), always toward their ED
    phase pair, so errors do not accumulate from frame to frame; a point found
    nowhere near its prediction keeps the prediction and is flagged invalid.

    The dense tracks returned with ``dense_spacing`` start from the dense field
    and are then placed by Newton steps on phases of local least-squares fits of
    the grid-tag model (:mod:`~sdm_logic.tagging.refine`), which, unlike the
    Gabor phase, are not biased where the myocardium truncates the window: they
    keep the transmural gradient of the motion (wall thickening).  A refined
    point more than 0.3 tag spacings from the dense field, without enough
    myocardium in its window or without a phase match is flagged invalid.

    References
    ----------
    Chen et al., IEEE TMI 29(1), 2010 (Gabor bank, ref. [4] of Yu et al. 2013);
    Osman et al., IEEE TMI 19(3), 2000 (HARP phase invariance).
    """
    imgs, m = _validate(images, mask, name)
    if not 0.1 <= sigma <= 2.0 or max_motion <= 0 or min_tag_snr < 0 or passes < 1:
        raise ParameterError(
            "track_plane: need 0.1 <= sigma <= 2, max_motion > 0, min_tag_snr >= 0, passes >= 1"
        )
    if dense_spacing is not None and not (np.isfinite(dense_spacing) and dense_spacing > 0):
        raise ParameterError(
            f"track_plane: dense_spacing must be > 0 mm or None, got {dense_spacing}"
        )
    if not 0.2 <= dense_sigma <= 2.0:
        raise ParameterError(f"track_plane: need 0.2 <= dense_sigma <= 2, got {dense_sigma}")
    k = _wavevectors(imgs[0], geometry, tag_spacing, tag_angles, name)
    spacing = float(np.mean(2 * np.pi / np.hypot(*k.T)))
    motion_px = max_motion / float(geometry.spacing.min())
    jj, ii = np.nonzero(dilate(m, motion_px + 2))
    lo = np.array([ii.min(), jj.min()])
    crop = (slice(lo[1], jj.max() + 1), slice(lo[0], ii.max() + 1))
    cm = m[crop]
    banks = [
        gabor_bank(kd, n_orientations=n_orientations, orientation_range=orientation_range,
                   n_spacings=n_spacings, spacing_range=spacing_range)
        for kd in k
    ]
    # the certainty keeps motion_px + 2 pixels from the crop edges: no wrap-around padding needed
    exact = masked and 2 * (motion_px + 2) >= 3 * sigma * spacing
    filt = GaborFilter(cm.shape, banks, sigma * spacing, pad=0 if exact else None)
    frames = imgs[:, crop[0], crop[1]]
    dense = np.argwhere(cm)[:, ::-1].astype(float)
    ed_cert = _certainty(dense, cm.shape, _REACH, mask_erosion) if masked else None
    field = PhaseField(filt(frames[0], ed_cert))
    maps = [field.pm]
    ctrl, kind, direc = _ed_points(field, cm, k, tag_lines)
    if len(ctrl) == 0:
        raise TrackingError(f"{name}: no tag intersection inside the ED myocardium mask")
    n_tag = len(ctrl)
    sel = dense_grid(dense, ctrl, lo, dense_spacing / float(geometry.spacing.min())) \
        if dense_spacing is not None else np.zeros(0, int)
    n_ctrl = n_tag + len(sel)
    tgt_c, tgt_d = _ed_targets(kind, direc), field.sample(dense)[0]
    grad_c, amp_c = field.sample(ctrl)[1:]
    amp_ref = np.median(amp_c, axis=0)
    amp_c = np.concatenate([amp_c, field.sample(dense[sel])[2]])
    n_nbr = max(1, min(_NEIGHBOURS, len(dense) - 1))
    tree = cKDTree(dense)
    nbr_d = tree.query(dense, k=n_nbr + 1)[1][:, 1:] if len(dense) > 1 else np.zeros((1, 1), int)
    nbr_c = tree.query(ctrl, k=n_nbr)[1].reshape(n_tag, -1)
    nbr_s = np.concatenate([nbr_c, tree.query(dense[sel], k=n_nbr)[1].reshape(len(sel), n_nbr)])

    # fewer than 3 grid points give no deformation gradient: they stay invalid
    refiner = DenseRefiner(dense_sigma * spacing, k, frames[0], cm.astype(float), dense[sel],
                           tol=_CONVERGED) if len(sel) >= 3 else None

    n_frames = imgs.shape[0]
    xd = np.empty((n_frames, len(dense), 2))
    xc = np.empty((n_frames, n_ctrl, 2))
    conf = np.empty((n_frames, n_ctrl))
    snr = np.empty((n_frames, n_ctrl))
    resid = np.zeros((n_frames, n_ctrl))
    xd[0], xc[0] = dense, np.concatenate([ctrl, dense[sel]])
    conf[0] = np.clip(np.min(amp_c / amp_ref, axis=1), 0, 1)
    snr[0] = np.min(amp_c, axis=1) / filt.noise_amplitude(_noise_sigma(frames[0]))
    if np.median(snr[0]) < min_tag_snr:
        raise TrackingError(
            f"{name}: the ED myocardium shows no tag contrast (median tag amplitude "
            f"{np.median(snr[0]):.1f}x the noise amplitude, need {min_tag_snr:g}x); "
            "the images look untagged or tag_spacing/tag_angles do not match the tags"
        )
    for t in range(1, n_frames):
        pred = xd[t - 1] + 0.5 * (xd[t - 1] - xd[t - 2]) if t >= 2 else xd[0].copy()
        for _ in range(passes):
            cert = _certainty(pred, cm.shape, _REACH, mask_erosion) if masked else None
            field = PhaseField(filt(frames[t], cert))
            xd[t] = pred = _dense_step(field, pred, dense, tgt_d, nbr_d, k, spacing)
        maps.append(field.pm)
        prior = ctrl + np.median((xd[t] - dense)[nbr_c], axis=1)
        x, res, amp, dev = _control_step(field, tgt_c, prior, xc[t - 1, :n_tag], k, spacing)
        x_s, res_s = xd[t, sel], np.full(len(sel), np.inf)
        if refiner is not None:
            x_s, res_s = refiner.step(frames[t], _certainty(xd[t], cm.shape, _REACH), x_s)
        amp_s = field.sample(x_s)[2]
        xc[t] = np.concatenate([x, x_s])
        resid[t] = np.concatenate([res, res_s])
        amp, dev = np.concatenate([amp, amp_s]), np.concatenate([dev, np.zeros(len(sel))])
        conf[t] = np.clip(np.min(amp / amp_ref, axis=1), 0, 1) / (1 + (dev / (0.35 * spacing)) ** 4)
        conf[t][~np.isfinite(resid[t])] = 0.0
        # tag contrast over the point and its dense neighbourhood, in noise units
        amp_d = np.min(field.sample(xd[t])[2], axis=1)
        local = np.minimum(np.min(amp, axis=1), np.median(amp_d[nbr_s], axis=1))
        snr[t] = local / filt.noise_amplitude(_noise_sigma(frames[t]))
    if smooth_frames:
        xc = _smooth_time(xc, (resid < _CONVERGED), smooth_frames)

    kind = np.concatenate([kind, np.full(len(sel), DENSE)])
    direc = np.concatenate([direc, np.zeros(len(sel), int)])
    grad_c = np.concatenate([grad_c, np.zeros((len(sel), 2, 2))])
    tracks = _assemble(xc + lo, kind, direc, grad_c, conf, resid, m, geometry, motion_px,
                       snr >= min_tag_snr, plane_index)
    if not return_phase:
        return tracks
    return tracks, _uncrop(maps, imgs.shape, crop)


def _noise_sigma(image: np.ndarray) -> float:
    """Robust image noise standard deviation: MAD of the 2x2 checkerboard difference."""
    c = (image[:-1, :-1] - image[:-1, 1:] - image[1:, :-1] + image[1:, 1:]) / 2
    return float(1.4826 * np.median(np.abs(c - np.median(c))))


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


def _ed_targets(kind, direc):
    """Phase pairs of the control points: (pi, pi) intersections, (pi, 0)/(0, pi) lines."""
    tgt = np.full((len(kind), 2), np.pi)
    line = kind == TAG_LINE
    tgt[line & (direc == 0), 1] = 0.0
    tgt[line & (direc == 1), 0] = 0.0
    return tgt


def _assemble(full, kind, direc, grad_c, conf, resid, mask, geometry, motion_px,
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
    basis[kind != TAG_LINE] = geometry.basis
    line = kind == TAG_LINE
    g = grad_c[np.arange(n_ctrl), direc][line] / geometry.spacing
    normal = g @ geometry.basis.T
    basis[line, :, 0] = normal / np.linalg.norm(normal, axis=1, keepdims=True)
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
    phase = np.zeros((n_frames, 2, rows, cols))
    amp = np.zeros((n_frames, 2, rows, cols))
    kv = np.zeros((n_frames, 2, rows, cols, 2))
    for f, pm in enumerate(maps):
        phase[f][:, crop[0], crop[1]] = pm.phase
        amp[f][:, crop[0], crop[1]] = pm.amplitude
        kv[f][:, crop[0], crop[1]] = pm.wavevector
    return PhaseMap(phase, amp, kv)


def track_study(study: CineStudy, *, workers: int = 2, **options) -> ControlTracks:
    """Track the control points of every labelled plane of a study.

    Parameters
    ----------
    study : CineStudy
        Planes with ED label maps; the myocardium is ``study.myocardium_label``.
        Planes whose label map holds no myocardium contribute no points.
    workers : int
        Planes tracked in parallel threads.
    **options
        Keyword options of :func:`track_plane`.

    Returns
    -------
    ControlTracks
        All planes' points, ``plane`` indexing ``study.planes``.
    """
    if options.pop("return_phase", False):
        raise ParameterError("track_study: return_phase is only available from track_plane")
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

    def run(job):
        n, p, mask = job
        return track_plane(p.images, mask, p.geometry, plane_index=n, name=p.name, **options)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        tracks = list(pool.map(run, jobs))
    return ControlTracks.concatenate(tracks)
