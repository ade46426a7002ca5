"""Indexing DICOM files: images (classic or multi-frame frames) grouped by series.

See :mod:`sdm_logic.dicom` for the conventions.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import GeometryError, InputError, SDMError

__all__ = ["DicomImage", "DicomSeries", "scan_folder", "read_pixels", "PARALLEL_DEG"]

PARALLEL_DEG = 1.0
"""Largest angle (degrees) between normals of planes of one stack."""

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
    seen: set[str] = set()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        ds = _read(path, pixels=False)
        if ds is None or "Rows" not in ds or "Columns" not in ds:
            continue  # not DICOM, or DICOM without an image (DICOMDIR, reports)
        instance = str(ds.get("SOPInstanceUID", "") or "")
        if instance and instance in seen:
            continue  # the same instance copied twice into the folder
        seen.add(instance)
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
def read_pixels(images: Sequence[DicomImage]) -> np.ndarray:
    """Pixel values of images of one grid, through their modality rescale.

    Parameters
    ----------
    images : sequence of DicomImage
        Images of ``rows x cols`` pixels (files are decoded once each).

    Returns
    -------
    ndarray of shape (len(images), rows, cols)
        ``stored * slope + intercept`` in float64, returned as float32.

    Raises
    ------
    InputError
        Undecodable pixel data, a frame count or size that does not match the
        header, or non-finite rescaled values.
    """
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


