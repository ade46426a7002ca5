"""A scanned DICOM study: series classes, the SA stack and LA views, assembly, report.

See :mod:`sdm_logic.dicom` for the rules.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import GeometryError, InputError, TrackingError
from ..imageio import CinePlane, planes_from_grid, write_stack
from .files import PARALLEL_DEG, DicomImage, DicomSeries, read_pixels, scan_folder

__all__ = ["DicomStudy", "find_study", "read_sa", "read_la_views", "series_table",
           "write_inputs", "LA_MIN_DEG"]

LA_MIN_DEG = 60.0
"""Smallest angle (degrees) between a LA plane's normal and the SA normal."""


@dataclass
class DicomStudy:
    """A scanned study folder with its SA stack and LA views chosen.

    Attributes
    ----------
    folder : Path
        The study folder.
    series : list of DicomSeries
        Every image series, by series number.
    sa_normal : ndarray of shape (3,) or None
        Normal of the SA stack.
    sa : list of DicomSeries
        Series forming the SA stack (empty if none was found).
    la : list of DicomSeries
        Tagged LA series, by series number.
    """

    folder: Path
    series: list[DicomSeries]
    sa_normal: np.ndarray | None
    sa: list[DicomSeries]
    la: list[DicomSeries]


def _ed_is_tagged(s: DicomSeries) -> bool:
    from ..tagging.phase import estimate_tag_wavevectors

    mid = s.slices[len(s.slices) // 2]
    if min(mid[0].shape) < 8:
        return False
    try:
        estimate_tag_wavevectors(read_pixels([mid[0]])[0], name=s.label)
    except TrackingError:
        return False
    return True


# ----------------------------------------------------------------------------- the study
def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    return abs(float(a @ b)) >= np.cos(np.deg2rad(PARALLEL_DEG))


def _sa_normal(cines: list[DicomSeries]) -> np.ndarray | None:
    """Normal of the parallel group of series covering the most slice positions."""
    best, best_count = None, 0
    for s in cines:
        group = [t for t in cines if _parallel(t.normal, s.normal)]
        pos = np.concatenate([t.positions(s.normal) for t in group])
        tol = 0.05 * min(float(t.slices[0][0].spacing.min()) for t in group)
        count = int(np.sum(np.diff(np.sort(pos)) > tol)) + 1
        if count > best_count:
            best, best_count = s.normal, count
    return best


def _classify(series: list[DicomSeries], normal: np.ndarray | None) -> None:
    """Set every series' ``kind`` relative to the SA ``normal`` (module docstring)."""
    for s in series:
        s.kind = "other"
        if normal is None or not s.is_cine:
            continue
        if _parallel(s.normal, normal):
            s.kind = "SA"
        elif abs(float(s.normal @ normal)) <= np.cos(np.deg2rad(LA_MIN_DEG)):
            s.kind = "LA"


def _choose(series: list[DicomSeries], keys: Sequence[str], folder: Path) -> list[DicomSeries]:
    chosen = []
    for key in keys:
        hit = [s for s in series if s.matches(str(key))]
        if not hit:
            known = ", ".join(str(s.number if s.number is not None else s.uid) for s in series)
            raise InputError(f"{folder}: --sa-series {key}: no such series (series: {known})")
        chosen.extend(h for h in hit if h not in chosen)
    return chosen


def _default_sa(series: list[DicomSeries], folder: Path) -> list[DicomSeries]:
    tagged = [s for s in series if s.kind == "SA" and s.tagged]
    if not tagged:
        raise InputError(f"{folder}: no tagged short-axis cine series found; choose the SA "
                         "series with --sa-series UID|number (see `sdm dicom`)")
    stacks = [s for s in tagged if len(s.slices) > 1]
    singles = [s for s in tagged if len(s.slices) == 1]
    candidates = [[s] for s in stacks] + ([singles] if singles else [])
    if len(candidates) > 1:
        names = "; ".join(", ".join(str(s.number) for s in c) for c in candidates)
        raise InputError(f"{folder}: {len(candidates)} candidate SA stacks (series {names}); "
                         "choose one with --sa-series, e.g. --sa-series "
                         f"{','.join(str(s.number) for s in candidates[0])}")
    return candidates[0]


def find_study(folder: str | Path, *, sa_series: Sequence[str] | None = None) -> DicomStudy:
    """Scan a study folder, classify its series and choose the SA stack and LA views.

    Parameters
    ----------
    folder : str or Path
        Study folder (searched at any depth).
    sa_series : sequence of str, optional
        Series UIDs or numbers forming the SA stack (default: module docstring).

    Returns
    -------
    DicomStudy

    Raises
    ------
    InputError, GeometryError
        No images, damaged files, no or several candidate SA stacks, unknown series.
    """
    folder = Path(folder)
    series = scan_folder(folder)
    cines = [s for s in series if s.is_cine]
    for s in cines:
        s.tagged = _ed_is_tagged(s)
    normal = _sa_normal([s for s in cines if s.tagged] or cines)
    _classify(series, normal)
    sa = _choose(series, sa_series, folder) if sa_series else _default_sa(series, folder)
    _slices(sa, folder)
    if sa_series:  # classes relative to the chosen stack
        normal = sa[0].normal
        _classify(series, normal)
    la = [s for s in series if s.kind == "LA" and s.tagged and s not in sa]
    return DicomStudy(folder, series, normal, sa, la)


# ----------------------------------------------------------------------------- assembly
def _frame_times(slices: list[tuple[DicomSeries, list[DicomImage]]], where: Path) -> np.ndarray:
    """Common frame times (s, shape (F,)) of slices; InputError if they cannot be matched."""
    counts = {len(sl) for _, sl in slices}
    if len(counts) > 1:
        detail = ", ".join(f"{s.label}: {len(sl)}" for s, sl in slices)
        raise InputError(f"{where}: the slices have different numbers of frames ({detail}); "
                         "choose series of one acquisition with --sa-series")
    for s, sl in slices:
        if any(im.trigger_ms is None for im in sl):
            raise InputError(f"{where}: {s.label} has no TriggerTime; cannot order its frames")
    t = np.array([[im.trigger_ms for im in sl] for _, sl in slices]) / 1000.0
    ref = np.median(t, axis=0)
    dt = float(np.median(np.diff(ref)))
    if np.any(np.diff(ref) <= 0):
        raise InputError(f"{where}: repeated trigger times {np.round(1000 * ref, 1).tolist()} ms "
                         "in one slice (repeated acquisition?); choose series with --sa-series")
    off = np.abs(t - ref).max(axis=1)
    if off.max() > dt / 2:
        s, _ = slices[int(np.argmax(off))]
        raise InputError(f"{where}: trigger times of {s.label} differ by {1000 * off.max():.1f} "
                         f"ms from the other slices (more than half a frame, {500 * dt:.1f} ms); "
                         "choose series of one acquisition with --sa-series")
    return ref


def _grid(slices: list[tuple[DicomSeries, list[DicomImage]]], where: Path):
    """Origin, direction (3, 3), spacing (3,) of slices forming one regular stack."""
    first = slices[0][1][0]
    n = first.normal
    for s, im in ((s, im) for s, sl in slices for im in sl):
        if not _parallel(im.normal, n) or not np.allclose(im.orientation, first.orientation,
                                                          atol=1e-4):
            raise GeometryError(f"{where}: {s.label} is not parallel to {slices[0][0].label} "
                                "(or rotated in plane); choose parallel series with --sa-series")
        if im.shape != first.shape or not np.allclose(im.spacing, first.spacing, rtol=1e-4):
            raise GeometryError(f"{where}: {im.where} has another pixel grid ({im.shape}, "
                                f"{im.spacing.round(4).tolist()} mm) than {first.where}; "
                                "choose series of one grid with --sa-series")
    pos = np.array([sl[0].position for _, sl in slices])
    dist = (pos - pos[0]) @ n
    gaps = np.diff(dist)
    tol = 0.05 * float(first.spacing.min())
    if np.any(gaps <= tol):
        k = int(np.argmin(gaps))
        a, b = slices[k][0], slices[k + 1][0]
        raise GeometryError(f"{where}: {a.label} and {b.label} image the same slice position "
                            f"({dist[k]:.3f} mm); choose one with --sa-series")
    if gaps.size and np.ptp(gaps) > tol:
        raise GeometryError(f"{where}: uneven slice gaps {np.round(gaps, 3).tolist()} mm (a "
                            "missing slice?); choose evenly spaced series with --sa-series")
    inplane = (pos - pos[0]) - np.outer(dist, n)
    if np.abs(inplane).max() > tol:
        raise GeometryError(f"{where}: the SA slices are shifted in plane by up to "
                            f"{np.abs(inplane).max():.3f} mm; they must share one pixel grid")
    dz = float(np.mean(gaps)) if gaps.size else (first.thickness or 1.0)
    direction = np.column_stack([first.orientation[0], first.orientation[1], n])
    return first.position, direction, np.array([*first.spacing, dz])


def _slices(series: list[DicomSeries], where: Path) -> list[tuple[DicomSeries, list[DicomImage]]]:
    """Every slice of ``series`` along the normal, checked to form one regular cine stack."""
    for s in series:
        if not s.is_cine:
            raise GeometryError(f"{where}: {s.label} is not a cine of parallel slices "
                                "(localiser, single frames or mixed orientations)")
    normal = series[0].normal
    slices = [(s, sl) for s in series for sl in s.slices]
    slices.sort(key=lambda x: x[1][0].position @ normal)
    _grid(slices, where)
    _frame_times(slices, where)
    return slices


def _stack(series: list[DicomSeries], kind: str, name: str, where: Path,
           times: np.ndarray | None = None) -> tuple[list[CinePlane], np.ndarray]:
    """Planes and frame times of the slices of ``series`` (one regular stack)."""
    slices = _slices(series, where)
    origin, direction, spacing = _grid(slices, where)
    ref = _frame_times(slices, where)
    if times is not None:
        _match_times(ref, times, series[0], where)
        ref = times
    arr = np.stack([read_pixels(sl) for _, sl in slices], axis=1)  # (F, S, rows, cols)
    thick = slices[0][1][0].thickness
    return planes_from_grid(arr, origin, direction, spacing, kind=kind, name=name,
                            thickness=thick), ref


def _match_times(t: np.ndarray, ref: np.ndarray, s: DicomSeries, where: Path) -> None:
    if t.size != ref.size:
        raise InputError(f"{where}: {s.label} has {t.size} frames but the SA stack has {ref.size}")
    dt = float(np.median(np.diff(ref))) if ref.size > 1 else np.inf
    if np.abs(t - ref).max() > dt / 2:
        raise InputError(f"{where}: trigger times of {s.label} differ from the SA stack's by more "
                         "than half a frame")


def read_sa(study: DicomStudy) -> tuple[list[CinePlane], np.ndarray]:
    """The SA stack of a study: planes ordered along the normal and frame times (s)."""
    if not study.sa:
        raise InputError(f"{study.folder}: no SA stack chosen")
    return _stack(study.sa, "SA", "SA", study.folder)


def read_la_views(
    study: DicomStudy, frame_times: np.ndarray | None = None
) -> list[list[CinePlane]]:
    """One single-plane list per LA view (per slice of each LA series), named ``LA1..``.

    ``frame_times`` (s), when given, must match every view's trigger times within
    half a frame.
    """
    views = []
    for s in study.la:
        for sl in s.slices:
            one = DicomSeries(s.uid, s.number, s.description, sl, [sl], s.normal, "LA", s.tagged)
            planes, _ = _stack([one], "LA", f"LA{len(views) + 1}", study.folder, frame_times)
            views.append(planes)
    return views


# ----------------------------------------------------------------------------- report, files
def _row(s: DicomSeries, role: str) -> dict:
    im = s.images[0]
    trig = [t for t in (i.trigger_ms for i in s.images) if t is not None]
    frames = sorted({len(sl) for sl in s.slices})
    return {
        "number": s.number, "uid": s.uid, "description": s.description, "class": s.kind,
        "tagged": s.tagged, "slices": len(s.slices), "frames": frames,
        "trigger_ms": [min(trig), max(trig)] if trig else None,
        "pixel_spacing_mm": im.spacing.round(5).tolist(),
        "slice_thickness_mm": im.thickness, "role": role,
    }


def _roles(study: DicomStudy) -> dict[str, str]:
    roles = {s.uid: "sa" for s in study.sa}
    k = 0
    for s in study.la:
        names = [f"la{k + j + 1}" for j in range(len(s.slices))]
        k += len(names)
        roles[s.uid] = ",".join(names)
    return roles


def series_table(study: DicomStudy) -> str:
    """A plain-text table of the series found: one line per series."""
    roles = _roles(study)
    head = f"{'#':>5}  {'description':24} {'class':5} {'tags':4} {'sl':>3} {'fr':>5} " \
           f"{'trigger ms':>15} {'pixel mm':>13} {'thick':>5}  role"
    lines = [head]
    for s in study.series:
        r = _row(s, roles.get(s.uid, "-"))
        trig = "-" if r["trigger_ms"] is None else "{:.1f}-{:.1f}".format(*r["trigger_ms"])
        px = "x".join(f"{v:.4g}" for v in r["pixel_spacing_mm"])
        th = "-" if r["slice_thickness_mm"] is None else f"{r['slice_thickness_mm']:.3g}"
        fr = "/".join(map(str, r["frames"])) or "-"
        lines.append(f"{str(r['number']):>5}  {r['description'][:24]:24} {r['class']:5} "
                     f"{'yes' if r['tagged'] else 'no':4} {r['slices']:>3} {fr:>5} {trig:>15} "
                     f"{px:>13} {th:>5}  {r['role']}")
    return "\n".join(lines)


def write_inputs(study: DicomStudy, out: str | Path) -> dict[str, Path]:
    """Write ``sa.nii.gz``, ``la1.nii.gz``, ... and ``series.json`` into ``out`` (a folder).

    Returns
    -------
    paths : dict of str to Path
        Keys ``sa``, ``la1``, ..., ``series``.
    """
    out = Path(out)
    planes, times = read_sa(study)
    paths = {"sa": out / "sa.nii.gz"}
    write_stack(paths["sa"], planes, times)
    for k, view in enumerate(read_la_views(study, times), start=1):
        paths[f"la{k}"] = out / f"la{k}.nii.gz"
        write_stack(paths[f"la{k}"], view, times)
    roles = _roles(study)
    info = {
        "folder": str(study.folder),
        "frame_times_s": times.tolist(),
        "files": {k: v.name for k, v in paths.items()},
        "series": [_row(s, roles.get(s.uid, "-")) for s in study.series],
    }
    paths["series"] = out / "series.json"
    paths["series"].write_text(json.dumps(info, indent=2))
    return paths
