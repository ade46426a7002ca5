"""DICOM cine studies as they leave the scanner: discovery, checks and assembly.

A study folder (any depth, any file names, with or without ``.dcm``) is read
with pydicom.  Every file that starts with the DICOM preamble (``DICM``) and
holds an image is indexed: classic MR Image Storage files contribute one 2D
image each, multi-frame (Enhanced MR) files one image per frame, with the
per-frame attributes taken from ``PerFrameFunctionalGroupsSequence`` and,
where absent there, from ``SharedFunctionalGroupsSequence``.

Images are grouped by ``SeriesInstanceUID``; within a series by position
along the plane normal (``row x column`` of ``ImageOrientationPatient``), and
within a position by trigger time.  A series is a *cine* if all its images are
parallel and every position has more than one frame.  The SA normal is the
normal of the tagged cine series that, together, cover the most slice
positions; a cine series parallel to it (within 1 degree) is ``SA``, one
whose normal is more than 60 degrees from it is ``LA``, everything else is
``other``.  A series is *tagged* when the spectrum of its first frame (the
smallest trigger time, end-diastole) shows a tag grid
(:func:`~sdm_logic.tagging.phase.estimate_tag_wavevectors`).

The SA stack is one multi-slice tagged SA series or the set of single-slice
tagged SA series (one series per slice, the usual export); ``sa_series``
chooses any other set.  The LA views are the tagged LA series, one view per
slice.  Pixel values are the stored values through the modality rescale
(``RescaleSlope``/``RescaleIntercept``, per frame for multi-frame objects).

Coordinates: ``ImagePositionPatient`` is the LPS centre of the first pixel,
``ImageOrientationPatient`` the row direction (along increasing column index
``i``) then the column direction (along ``j``), ``PixelSpacing`` the spacing
between rows then between columns, i.e. ``(spacing_j, spacing_i)``.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import GeometryError, InputError, SDMError, TrackingError
from .imageio import CinePlane, planes_from_grid, write_stack

__all__ = [
    "DicomImage",
    "DicomSeries",
    "DicomStudy",
    "scan_folder",
    "find_study",
    "read_sa",
    "read_la_views",
    "series_table",
    "write_inputs",
]

PARALLEL_DEG = 1.0
"""Largest angle (degrees) between normals of planes of one stack."""
LA_MIN_DEG = 60.0
"""Smallest angle (degrees) between a LA plane's normal and the SA normal."""

# what pydicom raises on a damaged file (it has no common base class for these)
_PYDICOM_FAILURES = (
    OSError, EOFError, ValueError, TypeError, KeyError, AttributeError, IndexError,
    struct.error, NotImplementedError, RuntimeError, OverflowError, UnicodeError,
)


@dataclass(frozen=True)
class DicomImage:
    """One 2D image of a study: a classic file or one frame of a multi-frame file.

    Attributes
    ----------
    path : Path
        File holding the image.
    frame : int or None
        Frame index in a multi-frame file, None for a single-frame file.
    position : ndarray of shape (3,)
        ``ImagePositionPatient``, mm LPS.
    orientation : ndarray of shape (2, 3)
        Unit row direction (along ``i``) and column direction (along ``j``).
    spacing : ndarray of shape (2,)
        Pixel size along ``i`` and ``j``, mm.
    thickness : float or None
        ``SliceThickness``, mm.
    trigger_ms : float or None
        Trigger time after the R wave, ms.
    shape : tuple of int
        ``(rows, cols)``.
    rescale : tuple of float
        ``(slope, intercept)`` of the modality rescale.
    """

    path: Path
    frame: int | None
    position: np.ndarray
    orientation: np.ndarray
    spacing: np.ndarray
    thickness: float | None
    trigger_ms: float | None
    shape: tuple[int, int]
    rescale: tuple[float, float]

    @property
    def normal(self) -> np.ndarray:
        """Unit plane normal ``row x column``, shape (3,)."""
        return np.cross(self.orientation[0], self.orientation[1])

    @property
    def where(self) -> str:
        """File (and frame) for messages."""
        return f"{self.path}" + ("" if self.frame is None else f" frame {self.frame + 1}")


@dataclass
class DicomSeries:
    """The images of one ``SeriesInstanceUID``, sorted into slices and frames.

    Attributes
    ----------
    uid, number, description : str, int or None, str
        ``SeriesInstanceUID``, ``SeriesNumber``, ``SeriesDescription``.
    slices : list of list of DicomImage
        Per position along the normal (increasing), the frames by trigger time;
        empty if the images are not parallel.
    normal : ndarray of shape (3,) or None
        Common plane normal, None if the images are not parallel.
    kind : {"SA", "LA", "other"}
        Orientation class (module docstring).
    tagged : bool
        Whether the first frame shows a tag grid.
    """

    uid: str
    number: int | None
    description: str
    images: list[DicomImage]
    slices: list[list[DicomImage]] = field(default_factory=list)
    normal: np.ndarray | None = None
    kind: str = "other"
    tagged: bool = False

    @property
    def label(self) -> str:
        """``series N (description)`` for messages."""
        num = self.number if self.number is not None else self.uid
        return f"series {num}" + (f" ({self.description})" if self.description else "")

    @property
    def is_cine(self) -> bool:
        """Parallel images with more than one frame at every position."""
        return bool(self.slices) and all(len(s) > 1 for s in self.slices)

    def positions(self, normal: np.ndarray) -> np.ndarray:
        """Slice positions along ``normal``, mm, shape (S,)."""
        return np.array([s[0].position @ normal for s in self.slices])

    def matches(self, key: str) -> bool:
        """Whether ``key`` is this series' UID or number."""
        return key == self.uid or (self.number is not None and key.strip() == str(self.number))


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


# ----------------------------------------------------------------------------- reading headers
def _read(path: Path, *, pixels: bool):
    """A pydicom dataset, None for a file that is not DICOM; InputError if damaged."""
    import pydicom
    from pydicom.errors import InvalidDicomError

    try:
        with open(path, "rb") as fh:
            fh.seek(128)
            if fh.read(4) != b"DICM":
                return None
            fh.seek(0)
            return pydicom.dcmread(fh, stop_before_pixels=not pixels)
    except (InvalidDicomError, *_PYDICOM_FAILURES) as exc:
        raise InputError(f"{path}: damaged DICOM file ({_short(exc)}); export it again") from None


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:160]


def _item(ds, frame: int | None, sequence: str):
    """First item of a functional-group ``sequence``: per frame, else shared, else None."""
    if frame is not None:
        per = ds.get("PerFrameFunctionalGroupsSequence")
        if per is not None and frame < len(per) and per[frame].get(sequence):
            return per[frame].get(sequence)[0]
    shared = ds.get("SharedFunctionalGroupsSequence")
    if shared and shared[0].get(sequence):
        return shared[0].get(sequence)[0]
    return None


def _attr(ds, frame: int | None, sequence: str, name: str):
    """Attribute ``name`` from a functional group, or from the top level of ``ds``."""
    item = _item(ds, frame, sequence) if frame is not None else None
    if item is not None and name in item:
        return item.get(name)
    return ds.get(name)


def _floats(value, n: int, what: str, path: Path) -> np.ndarray:
    try:
        arr = np.array([float(v) for v in value], float) if value is not None else None
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: missing or malformed {what}; the image cannot be placed")
    return arr


def _optional_float(value) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def _image(ds, path: Path, frame: int | None) -> DicomImage:
    """The geometry and timing of one frame (``frame`` None: a single-frame file)."""
    ipp = _floats(_attr(ds, frame, "PlanePositionSequence", "ImagePositionPatient"), 3,
                  "ImagePositionPatient", path)
    iop = _floats(_attr(ds, frame, "PlaneOrientationSequence", "ImageOrientationPatient"), 6,
                  "ImageOrientationPatient", path).reshape(2, 3)
    norms = np.linalg.norm(iop, axis=1)
    if np.any(np.abs(norms - 1) > 1e-3) or abs(iop[0] @ iop[1]) > 1e-3:
        raise GeometryError(f"{path}: ImageOrientationPatient {iop.ravel().round(4).tolist()} is "
                            "not two orthogonal unit vectors")
    ps = _attr(ds, frame, "PixelMeasuresSequence", "PixelSpacing")
    if ps is None:
        raise InputError(f"{path}: no PixelSpacing; the pixel size in mm is needed (export the "
                         "series with its geometry)")
    ps = _floats(ps, 2, "PixelSpacing", path)
    if np.any(ps <= 0):
        raise GeometryError(f"{path}: PixelSpacing {ps.tolist()} must be positive (mm)")
    thick = _optional_float(_attr(ds, frame, "PixelMeasuresSequence", "SliceThickness"))
    trig = _attr(ds, frame, "CardiacSynchronizationSequence", "NominalCardiacTriggerDelayTime")
    trig = _optional_float(trig if trig is not None else ds.get("TriggerTime"))
    item = _item(ds, frame, "PixelValueTransformationSequence") if frame is not None else None
    src = item if item is not None else ds
    slope = _optional_float(src.get("RescaleSlope"))
    icpt = _optional_float(src.get("RescaleIntercept"))
    return DicomImage(
        path, frame, ipp, iop / norms[:, None], ps[::-1].copy(),
        thick if thick is not None and thick > 0 else None, trig,
        (int(ds.Rows), int(ds.Columns)), (1.0 if slope is None else slope, icpt or 0.0),
    )


def _images_of(ds, path: Path) -> list[DicomImage]:
    try:
        n = int(ds.get("NumberOfFrames") or 1)
        rows, cols = int(ds.Rows), int(ds.Columns)
    except _PYDICOM_FAILURES:
        raise InputError(f"{path}: malformed Rows, Columns or NumberOfFrames") from None
    if n < 1 or rows < 1 or cols < 1:
        raise InputError(f"{path}: image of {rows}x{cols} pixels and {n} frames")
    multi = "PerFrameFunctionalGroupsSequence" in ds or "SharedFunctionalGroupsSequence" in ds
    if not multi and n > 1:
        raise InputError(f"{path}: {n} frames without functional groups (per-frame geometry)")
    try:
        return [_image(ds, path, f if multi else None) for f in range(n)]
    except SDMError:
        raise
    except _PYDICOM_FAILURES as exc:
        raise InputError(f"{path}: malformed image attributes ({_short(exc)})") from None


def _series_key(ds, path: Path) -> tuple[str, int | None, str]:
    uid = str(ds.get("SeriesInstanceUID", "") or "")
    if not uid:
        raise InputError(f"{path}: no SeriesInstanceUID; cannot tell which series it belongs to")
    number = ds.get("SeriesNumber")
    try:
        number = int(number) if number not in (None, "") else None
    except (TypeError, ValueError):
        number = None
    return uid, number, str(ds.get("SeriesDescription", "") or "")


def scan_folder(folder: str | Path) -> list[DicomSeries]:
    """Index every DICOM image under ``folder`` (any depth) and group it by series.

    Returns
    -------
    series : list of DicomSeries
        By series number, with slices sorted (:func:`_sort_series`); kinds
        and tags are not yet set (:func:`find_study` does).

    Raises
    ------
    InputError
        If ``folder`` is not a folder, holds no DICOM image, or a DICOM file is damaged.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder; give the DICOM study folder")
    groups: dict[str, DicomSeries] = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        ds = _read(path, pixels=False)
        if ds is None or "Rows" not in ds or "Columns" not in ds:
            continue  # not DICOM, or DICOM without an image (DICOMDIR, reports)
        uid, number, desc = _series_key(ds, path)
        s = groups.setdefault(uid, DicomSeries(uid, number, desc, []))
        s.images.extend(_images_of(ds, path))
    if not groups:
        raise InputError(f"{folder}: no DICOM images in this folder or below")
    series = sorted(groups.values(), key=lambda s: (s.number is None, s.number or 0, s.uid))
    for s in series:
        _sort_series(s)
    return series


def _sort_series(s: DicomSeries) -> None:
    """Fill ``slices`` and ``normal`` of a series whose images are parallel."""
    n = s.images[0].normal
    if any(abs(im.normal @ n) < np.cos(np.deg2rad(PARALLEL_DEG)) for im in s.images):
        return
    tol = 0.05 * min(float(im.spacing.min()) for im in s.images)
    order = sorted(s.images, key=lambda im: im.position @ n)
    slices: list[list[DicomImage]] = []
    for im in order:
        if slices and im.position @ n - slices[-1][0].position @ n <= tol:
            slices[-1].append(im)
        else:
            slices.append([im])
    for sl in slices:
        sl.sort(key=lambda im: -np.inf if im.trigger_ms is None else im.trigger_ms)
    s.slices, s.normal = slices, n


# ----------------------------------------------------------------------------- pixels
def _pixels(images: Sequence[DicomImage]) -> np.ndarray:
    """Rescaled pixel values ``(len(images), rows, cols)`` float32 of images of one grid."""
    cache: dict[Path, np.ndarray] = {}
    out = []
    for im in images:
        if im.path not in cache:
            ds = _read(im.path, pixels=True)
            try:
                arr = np.asarray(ds.pixel_array)
            except _PYDICOM_FAILURES as exc:
                raise InputError(f"{im.path}: cannot decode the pixel data ({_short(exc)}); "
                                 "export uncompressed or install pydicom's decoders") from None
            cache[im.path] = arr.reshape((-1, *arr.shape[-2:])) if arr.ndim >= 2 else arr
        arr = cache[im.path]
        k = 0 if im.frame is None else im.frame
        if arr.ndim != 3 or k >= arr.shape[0] or arr.shape[1:] != im.shape:
            raise InputError(f"{im.where}: pixel data of shape {arr.shape} do not match "
                             f"{im.shape[0]}x{im.shape[1]} pixels")
        out.append(arr[k].astype(np.float64) * im.rescale[0] + im.rescale[1])
    data = np.stack(out).astype(np.float32)
    if not np.all(np.isfinite(data)):
        raise InputError(f"{images[0].where}: rescaled pixel values are not finite")
    return data


def _ed_is_tagged(s: DicomSeries) -> bool:
    from .tagging.phase import estimate_tag_wavevectors

    mid = s.slices[len(s.slices) // 2]
    if min(mid[0].shape) < 8:
        return False
    try:
        estimate_tag_wavevectors(_pixels([mid[0]])[0], name=s.label)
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


def _classify(series: list[DicomSeries]) -> np.ndarray | None:
    cines = [s for s in series if s.is_cine]
    for s in cines:
        s.tagged = _ed_is_tagged(s)
    normal = _sa_normal([s for s in cines if s.tagged] or cines)
    for s in series:
        s.kind = "other"
        if normal is None or not s.is_cine:
            continue
        if _parallel(s.normal, normal):
            s.kind = "SA"
        elif abs(float(s.normal @ normal)) <= np.cos(np.deg2rad(LA_MIN_DEG)):
            s.kind = "LA"
    return normal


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
    normal = _classify(series)
    sa = _choose(series, sa_series, folder) if sa_series else _default_sa(series, folder)
    _slices(sa, folder)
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
        raise InputError(f"{where}: trigger times of {s.label} differ by {1000 * off.max():.1f} ms "
                         f"from the other slices (more than half a frame, {500 * dt:.1f} ms); choose "
                         "series of one acquisition with --sa-series")
    return ref


def _grid(slices: list[tuple[DicomSeries, list[DicomImage]]], where: Path):
    """Origin, direction (3, 3), spacing (3,) of slices forming one regular stack."""
    first = slices[0][1][0]
    n = first.normal
    for s, sl in slices:
        im = sl[0]
        if not _parallel(im.normal, n) or not np.allclose(im.orientation, first.orientation,
                                                          atol=1e-4):
            raise GeometryError(f"{where}: {s.label} is not parallel to {slices[0][0].label} "
                                "(or rotated in plane); choose parallel series with --sa-series")
        if im.shape != first.shape or not np.allclose(im.spacing, first.spacing, rtol=1e-4):
            raise GeometryError(f"{where}: {s.label} has another pixel grid ({im.shape}, "
                                f"{im.spacing.round(4).tolist()} mm) than {slices[0][0].label}")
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
    arr = np.stack([_pixels(sl) for _, sl in slices], axis=1)  # (F, S, rows, cols)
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
