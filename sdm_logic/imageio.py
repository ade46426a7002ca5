"""Cine studies in memory and on disk.

A *cine study* is what a tagged-MRI exam gives SDM: a short-axis (SA) stack and
optional long-axis (LA) planes, each a 2D+t series of images with its plane
geometry, and an end-diastolic (ED) label map per plane.

Array conventions follow SimpleITK's ``GetArrayFromImage``: a plane's images are
``(F, rows, cols)``, indexed ``[frame, j, i]`` where ``i`` runs along the first
image axis (ITK index x) and ``j`` along the second (ITK index y).  Physical
coordinates are millimeters in the LPS space of the input files.

On disk a stack is a 4D image ``(x, y, slice, time)`` (NIfTI, NRRD, MHA) whose
first three axes carry the spatial origin, spacing and direction, or a scanner
DICOM study folder (:mod:`sdm_logic.dicom`); a LA plane is a stack with one
slice.  Label maps are 3D images on the same spatial grid, or 3D Slicer
``.seg.nrrd`` segmentations (:func:`segment_labels`).
"""

from __future__ import annotations

import gzip
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from .errors import GeometryError, InputError

__all__ = [
    "PlaneGeometry",
    "CinePlane",
    "CineStudy",
    "read_stack",
    "read_labels",
    "write_stack",
    "write_labels",
    "load_study",
    "check_whole",
    "planes_from_grid",
    "segment_labels",
]

MYOCARDIUM = 2
"""Default label of the LV myocardium (ACDC convention)."""
BLOOD_POOL = 3
"""Default label of the LV blood pool (ACDC convention)."""


@dataclass(frozen=True)
class PlaneGeometry:
    """Position of one 2D imaging plane in physical space.

    Attributes
    ----------
    origin : ndarray of shape (3,)
        Physical position (mm, LPS) of the center of pixel ``(i, j) = (0, 0)``.
    direction : ndarray of shape (3, 3)
        Columns are unit vectors: the image ``i`` axis, the image ``j`` axis and
        the plane normal (ITK direction matrix of the 3D stack).
    spacing : ndarray of shape (2,)
        Pixel size along ``i`` and ``j``, mm.
    thickness : float
        Slice thickness, mm.
    """

    origin: np.ndarray
    direction: np.ndarray
    spacing: np.ndarray
    thickness: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", np.asarray(self.origin, float).reshape(3))
        object.__setattr__(self, "direction", np.asarray(self.direction, float).reshape(3, 3))
        object.__setattr__(self, "spacing", np.asarray(self.spacing, float).reshape(2))
        d = self.direction
        if not np.allclose(d.T @ d, np.eye(3), atol=1e-4):
            raise GeometryError("PlaneGeometry.direction must be orthonormal (an ITK direction).")
        # files store directions in single precision: use the nearest orthonormal matrix
        u, _, vt = np.linalg.svd(d)
        object.__setattr__(self, "direction", u @ vt)
        if np.any(self.spacing <= 0) or self.thickness <= 0:
            raise GeometryError("PlaneGeometry spacing and thickness must be positive (mm).")

    @property
    def basis(self) -> np.ndarray:
        """In-plane unit vectors, ndarray of shape (3, 2): the observed directions."""
        return self.direction[:, :2]

    @property
    def normal(self) -> np.ndarray:
        """Plane normal, ndarray of shape (3,)."""
        return self.direction[:, 2]

    def index_to_physical(self, ij: np.ndarray) -> np.ndarray:
        """Map continuous pixel indices ``(..., 2)`` as ``(i, j)`` to points ``(..., 3)``, mm."""
        ij = np.asarray(ij, float)
        return self.origin + (ij * self.spacing) @ self.basis.T

    def physical_to_index(self, points: np.ndarray) -> np.ndarray:
        """Project points ``(..., 3)`` (mm) into the plane: continuous ``(i, j)``, ``(..., 2)``."""
        rel = np.asarray(points, float) - self.origin
        return (rel @ self.basis) / self.spacing

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance ``(...)`` of points ``(..., 3)`` from the plane along its normal, mm."""
        return (np.asarray(points, float) - self.origin) @ self.normal


@dataclass
class CinePlane:
    """One 2D+t imaging plane of a cine study.

    Attributes
    ----------
    images : ndarray of shape (F, rows, cols)
        Magnitude images over the cardiac cycle, float.
    geometry : PlaneGeometry
        Where the plane lies, mm LPS.
    labels : ndarray of shape (rows, cols) or None
        ED label map (``MYOCARDIUM``, ``BLOOD_POOL``, 0 elsewhere) or None.
    kind : {"SA", "LA"}
        Short- or long-axis plane.
    name : str
        Human-readable identifier, e.g. ``"SA3"`` or ``"LA1"``.
    """

    images: np.ndarray
    geometry: PlaneGeometry
    labels: np.ndarray | None = None
    kind: str = "SA"
    name: str = ""

    def __post_init__(self) -> None:
        self.images = np.asarray(self.images, dtype=np.float32)
        if self.images.ndim != 3:
            raise InputError(
                f"plane {self.name or self.kind}: images must be (frames, rows, cols), "
                f"got shape {self.images.shape}"
            )
        if not np.all(np.isfinite(self.images)):
            raise InputError(f"plane {self.name or self.kind}: images contain NaN or inf values")
        if self.labels is not None:
            self.labels = np.asarray(self.labels).astype(np.int16)
            if self.labels.shape != self.images.shape[1:]:
                raise GeometryError(
                    f"plane {self.name or self.kind}: label map shape {self.labels.shape} does "
                    f"not match the image grid {self.images.shape[1:]}"
                )
        if self.kind not in ("SA", "LA"):
            raise InputError(f"plane {self.name}: kind must be 'SA' or 'LA', got {self.kind!r}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return self.images.shape[0]


@dataclass
class CineStudy:
    """A tagged cine exam: SA and LA planes sharing one time axis.

    Attributes
    ----------
    planes : list of CinePlane
        All planes, SA first (base to apex), then LA.
    frame_times : ndarray of shape (F,)
        Time of each frame after the R wave, s. Frame 0 is end-diastole.
    rv_insertion : ndarray of shape (3,) or None
        Anterior RV insertion point (mm, LPS), the origin of AHA sectors.
    myocardium_label, blood_pool_label : int
        Label values of the ED label maps.
    name : str
        Study identifier.
    """

    planes: list[CinePlane]
    frame_times: np.ndarray
    rv_insertion: np.ndarray | None = None
    myocardium_label: int = MYOCARDIUM
    blood_pool_label: int = BLOOD_POOL
    name: str = "study"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frame_times = np.asarray(self.frame_times, float).reshape(-1)
        if not self.planes:
            raise InputError("CineStudy needs at least one plane")
        for p in self.planes:
            if p.n_frames != self.frame_times.size:
                raise InputError(
                    f"plane {p.name}: {p.n_frames} frames but the study has "
                    f"{self.frame_times.size} frame times; all planes must share the time axis"
                )

    @property
    def sa_planes(self) -> list[CinePlane]:
        """Short-axis planes."""
        return [p for p in self.planes if p.kind == "SA"]

    @property
    def la_planes(self) -> list[CinePlane]:
        """Long-axis planes."""
        return [p for p in self.planes if p.kind == "LA"]

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return self.frame_times.size


def _read_image(path: str | Path) -> sitk.Image:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file or folder does not exist")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give an image file (NIfTI, NRRD, MHA)")
    check_whole(path)
    try:
        img = sitk.ReadImage(str(path))
    except RuntimeError as exc:  # SimpleITK raises RuntimeError on unreadable files
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unreadable"
        raise InputError(f"{path}: cannot read image ({first})") from None
    if _nifti_nonfinite(path):
        raise InputError(f"{path}: the voxels contain NaN or inf values")
    return img


_NIFTI_FLOATS = {16: "f4", 64: "f8"}
"""NIfTI-1 ``datatype`` codes of real floating-point voxels and their numpy types."""


def _nifti_nonfinite(path: Path) -> bool:
    """Whether a NIfTI-1 file of float voxels holds NaN or inf.

    ITK's NIfTI reader replaces non-finite voxels by 0 without a word, so the
    voxel block is checked in the file itself (header fields of NIfTI-1:
    ``sizeof_hdr`` 348 gives the byte order, ``datatype`` at byte 70,
    ``vox_offset`` at byte 108).
    """
    name = path.name.lower()
    if not (name.endswith(".nii") or name.endswith(".nii.gz")):
        return False
    opener = gzip.open if name.endswith(".gz") else open
    with opener(path, "rb") as fh:
        raw = fh.read()
    for order in "<>":
        if len(raw) >= 348 and np.frombuffer(raw[:4], f"{order}i4")[0] == 348:
            dtype = _NIFTI_FLOATS.get(int(np.frombuffer(raw[70:72], f"{order}i2")[0]))
            offset = float(np.frombuffer(raw[108:112], f"{order}f4")[0])
            if dtype is None or not 0 <= offset <= len(raw):  # also False for NaN
                return False
            offset = int(offset)
            body = raw[offset: offset + (len(raw) - offset) // int(dtype[1]) * int(dtype[1])]
            return not np.all(np.isfinite(np.frombuffer(body, f"{order}{dtype}")))
    return False


def check_whole(path: str | Path, *, chunk: int = 1 << 22) -> None:
    """Raise if a gzip-compressed input (``.nii.gz`` ...) is truncated or corrupt.

    SimpleITK reads a truncated ``.nii.gz`` without an error, padding the
    missing voxels with zeros; decompressing the whole stream (CRC and length
    checked) finds it.  Other files pass unchanged.

    Raises
    ------
    InputError
        Naming the file and the problem.
    """
    path = Path(path)
    if not (path.is_file() and path.name.lower().endswith(".gz")):
        return
    try:
        with gzip.open(path, "rb") as fh:
            while fh.read(chunk):
                pass
    except (OSError, EOFError, zlib.error) as exc:
        raise InputError(
            f"{path}: corrupt or truncated gzip file ({exc}); copy or export it again"
        ) from None


def _spatial_geometry(
    img: sitk.Image, path: str | Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dim = img.GetDimension()
    direction = np.array(img.GetDirection()).reshape(dim, dim)[:3, :3]
    origin = np.array(img.GetOrigin())[:3]
    spacing = np.array(img.GetSpacing())[:3]
    if not (np.all(np.isfinite(direction)) and np.all(np.isfinite(origin))):
        raise GeometryError(f"{path}: the origin or direction holds NaN or inf; fix the header")
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
        raise GeometryError(f"{path}: the spatial direction matrix is not orthonormal")
    if not np.all(np.isfinite(spacing) & (spacing > 0)):
        raise GeometryError(f"{path}: voxel spacing {spacing.tolist()} must be positive (mm)")
    return origin, direction, spacing


def planes_from_grid(
    arr: np.ndarray,
    origin: np.ndarray,
    direction: np.ndarray,
    spacing: np.ndarray,
    *,
    kind: str = "SA",
    name: str | None = None,
    thickness: float | None = None,
) -> list[CinePlane]:
    """Split a regular 2D+t stack into planes.

    Parameters
    ----------
    arr : ndarray of shape (F, S, rows, cols)
        Images per frame and slice.
    origin : ndarray of shape (3,)
        Center of the first pixel of slice 0, mm LPS.
    direction : ndarray of shape (3, 3)
        Columns: the ``i`` axis, the ``j`` axis and the slice normal.
    spacing : ndarray of shape (3,)
        Pixel size along ``i`` and ``j`` and the slice spacing along the normal, mm.
    kind : {"SA", "LA"}
        Plane kind given to every slice.
    name : str, optional
        Prefix of plane names (``SA0, SA1, ...``; a single slice is named ``name``).
    thickness : float, optional
        Slice thickness, mm; defaults to the slice spacing.

    Returns
    -------
    planes : list of CinePlane
        One plane per slice, without labels.
    """
    prefix = name or kind
    planes = []
    for k in range(arr.shape[1]):
        geo = PlaneGeometry(
            origin=origin + k * spacing[2] * direction[:, 2],
            direction=direction,
            spacing=spacing[:2],
            thickness=float(thickness or spacing[2]),
        )
        label = f"{prefix}{k}" if arr.shape[1] > 1 else prefix
        planes.append(CinePlane(arr[:, k], geo, None, kind, label))
    return planes


def read_stack(
    path: str | Path,
    *,
    kind: str = "SA",
    thickness: float | None = None,
    name: str | None = None,
    sa_series: tuple[str, ...] | None = None,
) -> tuple[list[CinePlane], np.ndarray]:
    """Read a cine stack (4D image ``x, y, slice, time``) into planes.

    Parameters
    ----------
    path : str or Path
        NIfTI, NRRD or MHA 4D file, or a DICOM study folder (its SA stack,
        :mod:`sdm_logic.dicom`; for LA views of a folder see :func:`load_study`).
    kind : {"SA", "LA"}
        Plane kind given to every slice.
    thickness : float, optional
        Slice thickness in mm; defaults to the slice spacing (a DICOM stack:
        its ``SliceThickness``).
    name : str, optional
        Prefix of plane names; defaults to ``kind``.
    sa_series : tuple of str, optional
        A DICOM folder: UIDs or numbers of the series forming the SA stack.

    Returns
    -------
    planes : list of CinePlane
        One plane per slice, in file order (DICOM: along the normal), without labels.
    frame_times : ndarray of shape (F,)
        Frame times, s (from the 4th spacing, 1 s per frame when it is missing;
        DICOM: the trigger times).
    """
    if Path(path).is_dir():
        from .dicom import find_study, read_sa

        planes, times = read_sa(find_study(path, sa_series=sa_series))
        for p in planes:
            p.kind = kind
        return planes, times
    img = _read_image(path)
    if img.GetDimension() != 4 or img.GetNumberOfComponentsPerPixel() != 1:
        raise InputError(
            f"{path}: a cine stack must be a 4D scalar image (x, y, slice, time), got a "
            f"{img.GetDimension()}D image; write each frame as a volume of a 4D file"
        )
    origin, direction, spacing = _spatial_geometry(img, path)
    arr = sitk.GetArrayFromImage(img).astype(np.float32)  # (t, slice, y, x)
    if arr.shape[0] < 2:
        raise InputError(f"{path}: a cine needs at least 2 frames, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: the images contain NaN or inf values")
    dt = float(img.GetSpacing()[3])
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"{path}: frame interval (4th spacing) {dt} must be positive (s)")
    frame_times = np.arange(arr.shape[0]) * dt
    return planes_from_grid(arr, origin, direction, spacing, kind=kind, name=name,
                            thickness=thickness), frame_times


def read_labels(
    path: str | Path,
    planes: list[CinePlane],
    *,
    myocardium_label: int = MYOCARDIUM,
    blood_pool_label: int = BLOOD_POOL,
) -> None:
    """Read a 3D label map on the grid of ``planes`` and attach it to them in place.

    A NIfTI, NRRD or MHA label map is used as it is.  A 3D Slicer segmentation
    (``.seg.nrrd``) is converted to the study's labels: the myocardium segment
    (:func:`segment_labels`) becomes ``myocardium_label``, the blood-pool
    segment ``blood_pool_label``, everything else 0.

    Raises
    ------
    GeometryError
        If the label map's grid (size, origin, spacing, direction) differs from the planes'.
    InputError
        If the file is unreadable, not 3D, or holds non-integer or out-of-range labels.
    """
    img = _read_image(path)
    if str(path).lower().endswith(".seg.nrrd"):
        arr = segment_labels(img, path, myocardium_label, blood_pool_label)
    else:
        if img.GetDimension() == 4:
            img = img[:, :, :, 0]
        if img.GetDimension() != 3 or img.GetNumberOfComponentsPerPixel() != 1:
            raise InputError(f"{path}: a label map must be a 3D scalar image, got "
                             f"{img.GetDimension()}D")
        arr = sitk.GetArrayFromImage(img)
    origin, direction, spacing = _spatial_geometry(img, path)
    if not (np.all(np.isfinite(arr)) and np.allclose(arr, np.round(arr))):
        raise InputError(f"{path}: a label map must hold integer labels")
    if arr.size and (arr.min() < 0 or arr.max() > np.iinfo(np.int16).max):
        raise InputError(f"{path}: labels must lie in [0, 32767], found {arr.min()}..{arr.max()}")
    g = planes[0].geometry
    if (
        arr.shape[0] != len(planes)
        or arr.shape[1:] != planes[0].images.shape[1:]
        or not np.allclose(origin, g.origin, atol=1e-3)
        or not np.allclose(direction, g.direction, atol=1e-4)
        or not np.allclose(spacing[:2], g.spacing, rtol=1e-4)
    ):
        raise GeometryError(
            f"{path}: label map grid (size {arr.shape[::-1]}, origin {np.round(origin, 3)}) "
            f"does not match the image stack (size "
            f"{planes[0].images.shape[:0:-1] + (len(planes),)}, origin {np.round(g.origin, 3)}); "
            "resample the labels onto the cine grid"
        )
    for k, p in enumerate(planes):
        p.labels = arr[k].astype(np.int16)


def _segments(img: sitk.Image) -> list[dict[str, str]]:
    """Segment fields of a ``.seg.nrrd`` header: ``Name``, ``LabelValue``, ``Layer``."""
    keys = set(img.GetMetaDataKeys())
    out, k = [], 0
    while f"Segment{k}_Name" in keys or f"Segment{k}_LabelValue" in keys:
        out.append({f: img.GetMetaData(f"Segment{k}_{f}") for f in ("Name", "LabelValue", "Layer")
                    if f"Segment{k}_{f}" in keys})
        k += 1
    return out


def _find_segment(segs: list[dict], words: tuple[str, ...], value: int, path, what: str) -> dict:
    named = [s for s in segs if any(w in s.get("Name", "").lower() for w in words)]
    if len(named) > 1:
        named = [s for s in named if s.get("LabelValue", "").strip() == str(value)]
    if len(named) == 1:
        return named[0]
    by_value = [s for s in segs if s.get("LabelValue", "").strip() == str(value)]
    if len(by_value) == 1 and not named:
        return by_value[0]
    names = [s.get("Name", "?") for s in segs]
    raise InputError(f"{path}: cannot tell the {what} segment among {names}; name it "
                     f"'{what}' or give its label value (--myocardium-label)")


def segment_labels(
    img: sitk.Image, path: str | Path, myocardium_label: int, blood_pool_label: int
) -> np.ndarray:
    """Label array ``(slices, rows, cols)`` of a 3D Slicer ``.seg.nrrd`` segmentation.

    The myocardium segment is the one whose ``SegmentN_Name`` contains
    ``myo`` (any case: "Myocardium", "LV myocardium"), else the one whose
    ``SegmentN_LabelValue`` equals ``myocardium_label``; the blood pool the one
    named with ``blood``, ``cavity`` or ``pool``, else the one of value
    ``blood_pool_label`` (optional).  ``SegmentN_Layer`` selects the component
    of a multi-layer file.  The result holds ``myocardium_label`` and
    ``blood_pool_label``, 0 elsewhere.
    """
    segs = _segments(img)
    if not segs:
        raise InputError(f"{path}: no Segment0_Name / Segment0_LabelValue fields; "
                         "not a 3D Slicer segmentation")
    myo = _find_segment(segs, ("myo",), myocardium_label, path, "myocardium")
    try:
        blood = _find_segment([s for s in segs if s is not myo], ("blood", "cavity", "pool"),
                              blood_pool_label, path, "blood pool")
    except InputError:
        blood = None
    if img.GetDimension() != 3:
        raise InputError(f"{path}: a segmentation must be 3D, got {img.GetDimension()}D")
    data = sitk.GetArrayFromImage(img)
    data = data[..., None] if data.ndim == 3 else data  # (z, y, x, layers)
    out = np.zeros(data.shape[:3], np.int32)
    for seg, value in ((blood, blood_pool_label), (myo, myocardium_label)):
        if seg is None:
            continue
        try:
            layer, stored = int(seg.get("Layer", "0")), int(seg.get("LabelValue", "1"))
        except ValueError:
            raise InputError(f"{path}: segment {seg.get('Name')}: malformed Layer or "
                             "LabelValue") from None
        if not 0 <= layer < data.shape[3]:
            raise InputError(f"{path}: segment {seg.get('Name')} in layer {layer} of "
                             f"{data.shape[3]}")
        out[data[..., layer] == stored] = value
    return out


def _slice_spacing(planes: list[CinePlane]) -> float:
    """Spacing of parallel planes along their normal, mm (the thickness for one plane)."""
    g = planes[0].geometry
    if len(planes) == 1:
        return g.thickness
    dz = float(g.distance(planes[1].geometry.origin))
    if dz <= 0:
        raise GeometryError("planes of a stack must be ordered along their normal")
    return dz


def write_stack(path: str | Path, planes: list[CinePlane], frame_times: np.ndarray) -> None:
    """Write parallel, evenly spaced planes as one 4D image ``(x, y, slice, time)``.

    Parameters
    ----------
    path : str or Path
        Output file (``.nii.gz``, ``.nrrd``, ``.mha``).
    planes : list of CinePlane
        Planes sharing orientation, pixel grid and slice spacing.
    frame_times : ndarray of shape (F,)
        Frame times, s; their spacing is stored as the 4th spacing.
    """
    arr = np.stack([p.images for p in planes], axis=1)  # (t, slice, y, x)
    img = sitk.GetImageFromArray(arr, isVector=False)  # 4D arrays default to vector images
    g, dz = planes[0].geometry, _slice_spacing(planes)
    dt = float(np.median(np.diff(frame_times))) if len(frame_times) > 1 else 1.0
    direction = np.eye(4)
    direction[:3, :3] = g.direction
    img.SetOrigin(tuple(g.origin) + (float(frame_times[0]),))
    img.SetSpacing(tuple(g.spacing) + (dz, dt))
    img.SetDirection(tuple(direction.ravel()))
    sitk.WriteImage(img, str(path), useCompression=True)


def write_labels(path: str | Path, planes: list[CinePlane]) -> None:
    """Write the ED label maps of parallel planes as one 3D image on their grid."""
    arr = np.stack([p.labels for p in planes], axis=0).astype(np.uint8)
    img = sitk.GetImageFromArray(arr)
    g, dz = planes[0].geometry, _slice_spacing(planes)
    img.SetOrigin(tuple(g.origin))
    img.SetSpacing(tuple(g.spacing) + (dz,))
    img.SetDirection(tuple(g.direction.ravel()))
    sitk.WriteImage(img, str(path), useCompression=True)


def _la_inputs(
    path: str | Path, n_before: int, frame_times: np.ndarray, sa_series: tuple[str, ...] | None
) -> list[list[CinePlane]]:
    """LA planes of one ``--la`` entry: a 4D file, or every LA view of a DICOM folder.

    ``sa_series`` is the SA choice, used when ``path`` is the folder of the SA stack.
    """
    if Path(path).is_dir():
        from .dicom import find_study, read_la_views

        views = read_la_views(find_study(path, sa_series=sa_series), frame_times)
        if not views:
            raise InputError(f"{path}: no tagged long-axis cine series in this DICOM folder")
        for k, planes in enumerate(views, start=n_before + 1):
            planes[0].name = f"LA{k}"
        return views
    planes, times = read_stack(path, kind="LA", name=f"LA{n_before + 1}")
    if len(times) != len(frame_times):
        raise InputError(f"{path}: {len(times)} frames but the SA stack has {len(frame_times)}")
    return [planes]


def load_study(
    sa: str | Path,
    labels: str | Path,
    *,
    la: tuple[str | Path, ...] = (),
    la_labels: tuple[str | Path, ...] = (),
    rv_insertion: np.ndarray | None = None,
    name: str | None = None,
    sa_series: tuple[str, ...] | None = None,
    myocardium_label: int = MYOCARDIUM,
) -> CineStudy:
    """Read a cine study from files: an SA stack, optional LA planes, and ED label maps.

    Parameters
    ----------
    sa : path
        Short-axis stack, 4D (x, y, slice, time): NIfTI, NRRD, MHA or a DICOM study folder.
    labels : path
        ED label map on the SA grid (3D NIfTI, NRRD, MHA or a Slicer ``.seg.nrrd``).
    la, la_labels : sequences of paths
        Long-axis planes (4D, one slice each, or DICOM folders contributing every
        LA view they hold, :func:`sdm_logic.dicom.read_la_views`) and one ED label
        map per LA plane, same order.
    rv_insertion : ndarray of shape (3,), optional
        Anterior RV insertion point, mm LPS.
    name : str, optional
        Study name (default: the SA file name).
    sa_series : tuple of str, optional
        DICOM folder: UIDs or numbers of the series forming the SA stack.
    myocardium_label : int, default MYOCARDIUM
        Label value of the LV myocardium in the label maps.

    Raises
    ------
    InputError, GeometryError
        Naming the file and the problem.
    """
    planes, frame_times = read_stack(sa, kind="SA", sa_series=sa_series)
    read_labels(labels, planes, myocardium_label=myocardium_label)
    if not any(np.any(p.labels == myocardium_label) for p in planes):
        raise InputError(
            f"{labels}: no myocardium (label {myocardium_label}) in the ED label map; label the "
            f"LV myocardium {MYOCARDIUM} and the blood pool {BLOOD_POOL} (ACDC convention) or "
            "give the myocardium's label value (--myocardium-label)"
        )
    views: list[list[CinePlane]] = []
    for path in la:
        same = Path(path).is_dir() and Path(sa).is_dir() and Path(path).samefile(sa)
        views.extend(_la_inputs(path, len(views), frame_times, sa_series if same else None))
    if len(views) != len(la_labels):
        raise InputError(
            f"{len(views)} long-axis planes but {len(la_labels)} long-axis label maps; "
            "give one label map per long-axis plane, in the same order"
        )
    for la_planes, lab in zip(views, la_labels, strict=True):
        read_labels(lab, la_planes, myocardium_label=myocardium_label)
        planes.extend(la_planes)
    if rv_insertion is not None:
        rv_insertion = np.asarray(rv_insertion, float).reshape(3)
    return CineStudy(
        planes, frame_times, rv_insertion=rv_insertion, myocardium_label=myocardium_label,
        name=name or Path(sa).name.split(".")[0],
    )
