"""The phantom's study as a scanner exports it: DICOM series (classic and Enhanced MR).

:func:`write_dicom` writes one MR Image Storage series per SA slice, one per
LA view, and an untagged decoy (an SSFP-like cine of the whole SA stack in one
series, rendered with the tags switched off), one file per image in nested
folders without a ``.dcm`` suffix.  With ``multiframe=True`` every series is
one Enhanced MR Image Storage file instead, its frames placed by
``PerFrameFunctionalGroupsSequence``.

Pixel values are stored as unsigned 16-bit integers with one modality rescale
per series: ``value = stored * slope + intercept``, ``intercept`` the series
minimum less one level and ``slope = (max - min) / 65533`` (:func:`quantize`),
so a read-back value differs from the simulated one by at most ``slope / 2``
(plus float32 rounding).  :func:`dicom_values` gives the phantom whose images
are exactly these values (``sdm phantom --dicom`` writes its NIfTI files from
it, so the NIfTI and DICOM studies hold the same pixel data).  Geometry is
written as 16-character decimal strings (about 12 significant digits).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import DependencyError, OutputError
from ..imageio import CinePlane
from .imaging import TagPattern, render_planes
from .simulate import Phantom

__all__ = ["write_dicom", "dicom_values", "quantize", "DECOY_DESCRIPTION"]

DECOY_DESCRIPTION = "cine SSFP SA (untagged)"
"""``SeriesDescription`` of the untagged decoy series."""
_LEVELS = 65535


@dataclass
class _Series:
    number: int
    description: str
    planes: list[CinePlane]


def quantize(images: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Unsigned 16-bit stored values and the rescale ``(slope, intercept)`` of images.

    ``slope`` and ``intercept`` are decimal strings' values (what a reader
    parses back), one level of slack at each end keeps every value in range.

    Returns
    -------
    stored : ndarray of uint16, same shape as ``images``
        ``round((images - intercept) / slope)``.
    slope, intercept : float
        ``|stored * slope + intercept - images| <= slope / 2`` (float64).
    """
    lo, hi = float(np.min(images)), float(np.max(images))
    slope = float(_ds((hi - lo) / (_LEVELS - 2))[0]) if hi > lo else 1.0
    intercept = float(_ds(lo - slope)[0])
    stored = np.clip(np.round((images.astype(np.float64) - intercept) / slope), 0, _LEVELS)
    return stored.astype(np.uint16), slope, intercept


def dicom_values(phantom: Phantom) -> Phantom:
    """A copy of ``phantom`` whose images are the values its DICOM series hold.

    Each image becomes ``float32(stored * slope + intercept)`` with the
    rescale of its series (:func:`quantize`), exactly what a DICOM reader
    computes from :func:`write_dicom`'s files; write this copy's NIfTI files
    next to the DICOM folders to give both the same pixel data.
    """
    planes = []
    for plane in phantom.study.planes:
        stored, slope, intercept = quantize(plane.images)
        values = (stored.astype(np.float64) * slope + intercept).astype(np.float32)
        planes.append(CinePlane(values, plane.geometry, plane.labels, plane.kind, plane.name))
    return replace(phantom, study=replace(phantom.study, planes=planes))


def _decoy(phantom: Phantom) -> list[CinePlane]:
    """The SA planes rendered without tags (phase pi everywhere: magnetisation 1)."""
    p, study = phantom.params, phantom.study
    sa = study.sa_planes
    period = 1e12  # mm: phases pi + O(1e-11) over the heart, cos = -1 to double precision
    tags = []
    for plane in sa:
        dirs = plane.geometry.basis.T
        origin = np.asarray(p.heart_center, float) - 0.5 * period * dirs.sum(axis=0)
        tags.append(TagPattern(dirs, origin, period))
    geos = [(pl.geometry, "SA", pl.name) for pl in sa]
    rng = np.random.default_rng([phantom.seed, 1])
    return render_planes(p, phantom.motion, geos, tags, rng)


def _series_list(phantom: Phantom) -> list[_Series]:
    study = phantom.study
    out = [_Series(1 + k, f"tagged cine LA{k + 1}", [pl]) for k, pl in enumerate(study.la_planes)]
    first = len(out) + 1
    out += [_Series(first + k, f"tagged cine SA slice {k + 1}", [pl])
            for k, pl in enumerate(study.sa_planes)]
    out.append(_Series(first + len(study.sa_planes), DECOY_DESCRIPTION, _decoy(phantom)))
    return out


def _ds(values) -> list[str]:
    from pydicom.valuerep import format_number_as_ds

    return [format_number_as_ds(float(v)) for v in np.atleast_1d(values)]


def _base(phantom: Phantom, s: _Series, sop_class: str, uid):
    """Dataset with the patient, study, series, frame-of-reference and pixel modules."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian

    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.SOPClassUID = sop_class
    ds.Modality = "MR"
    ds.PatientName, ds.PatientID = "SDM^Phantom", f"phantom-{phantom.seed}"
    ds.StudyInstanceUID = uid("study")
    ds.FrameOfReferenceUID = uid("frame-of-reference")
    ds.SeriesInstanceUID = uid(f"series {s.number}")
    ds.SeriesNumber, ds.SeriesDescription = s.number, s.description
    ds.StudyDate, ds.StudyTime, ds.StudyID = "20130628", "120000", "1"
    ds.Manufacturer = "SDM digital phantom"
    ds.MRAcquisitionType, ds.ScanningSequence, ds.SequenceVariant = "2D", "GR", "SP"
    ds.Rows, ds.Columns = s.planes[0].images.shape[1:]
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.CardiacNumberOfImages = phantom.study.n_frames
    return ds


def _geometry(plane: CinePlane) -> dict[str, list[str]]:
    g = plane.geometry
    return {
        "ImagePositionPatient": _ds(g.origin),
        "ImageOrientationPatient": _ds(np.concatenate([g.basis[:, 0], g.basis[:, 1]])),
        "PixelSpacing": _ds(g.spacing[::-1]),  # [between rows (j), between columns (i)]
        "SliceThickness": _ds(g.thickness)[0],
    }


def _classic(phantom: Phantom, s: _Series, folder: Path, uid) -> None:
    from pydicom.uid import MRImageStorage

    stored, slope, icpt = quantize(np.stack([p.images for p in s.planes]))
    times = phantom.study.frame_times
    folder.mkdir(parents=True)
    n = 0
    for k, plane in enumerate(s.planes):
        for f, t in enumerate(times):
            n += 1
            ds = _base(phantom, s, MRImageStorage, uid)
            ds.SOPInstanceUID = uid(f"series {s.number} image {n}")
            ds.InstanceNumber = n
            for key, value in _geometry(plane).items():
                setattr(ds, key, value)
            ds.TriggerTime = _ds(1000.0 * t)[0]
            ds.RescaleSlope, ds.RescaleIntercept = _ds(slope)[0], _ds(icpt)[0]
            ds.RescaleType = "US"
            ds.PixelData = stored[k, f].astype("<u2").tobytes()
            _save(ds, folder / f"IM{n:04d}")


def _enhanced(phantom: Phantom, s: _Series, path: Path, uid) -> None:
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence
    from pydicom.uid import EnhancedMRImageStorage

    stored, slope, icpt = quantize(np.stack([p.images for p in s.planes]))
    times = phantom.study.frame_times
    ds = _base(phantom, s, EnhancedMRImageStorage, uid)
    ds.SOPInstanceUID = uid(f"series {s.number} enhanced")
    ds.InstanceNumber = 1
    geo = _geometry(s.planes[0])
    shared = Dataset()
    shared.PixelMeasuresSequence = Sequence([_item(PixelSpacing=geo["PixelSpacing"],
                                                   SliceThickness=geo["SliceThickness"])])
    shared.PlaneOrientationSequence = Sequence(
        [_item(ImageOrientationPatient=geo["ImageOrientationPatient"])])
    shared.PixelValueTransformationSequence = Sequence(
        [_item(RescaleSlope=_ds(slope)[0], RescaleIntercept=_ds(icpt)[0], RescaleType="US")])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    frames = []
    for k, plane in enumerate(s.planes):
        for f, t in enumerate(times):
            item = Dataset()
            item.PlanePositionSequence = Sequence(
                [_item(ImagePositionPatient=_geometry(plane)["ImagePositionPatient"])])
            item.CardiacSynchronizationSequence = Sequence(
                [_item(NominalCardiacTriggerDelayTime=1000.0 * float(t))])
            item.FrameContentSequence = Sequence(
                [_item(StackID="1", InStackPositionNumber=k + 1, TemporalPositionIndex=f + 1,
                       DimensionIndexValues=[k + 1, f + 1])])
            frames.append(item)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    ds.NumberOfFrames = len(frames)
    ds.PixelData = stored.reshape(-1, *stored.shape[2:]).astype("<u2").tobytes()
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(ds, path)


def _item(**attrs):
    from pydicom.dataset import Dataset

    item = Dataset()
    for key, value in attrs.items():
        setattr(item, key, value)
    return item


def _save(ds, path: Path) -> None:
    ds.file_meta.MediaStorageSOPClassUID = ds.SOPClassUID
    ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
    ds.save_as(path, enforce_file_format=True)


def write_dicom(phantom: Phantom, out_dir: str | Path, *, multiframe: bool = False) -> Path:
    """Write the phantom's images as a DICOM study folder (module docstring).

    Parameters
    ----------
    phantom : Phantom
        From :func:`~sdm_logic.phantom.simulate`.
    out_dir : str or Path
        Folder to create (must not exist).
    multiframe : bool, default False
        One Enhanced MR file per series instead of one MR Image file per image.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    OutputError
        If ``out_dir`` exists or cannot be written.
    DependencyError
        If pydicom is not installed.
    """
    try:
        from pydicom.uid import generate_uid
    except ImportError:
        raise DependencyError("sdm phantom --dicom needs pydicom: pip install pydicom") from None
    out = Path(out_dir)
    if out.exists():
        raise OutputError(f"{out}: exists; the DICOM study needs a new folder")

    def uid(what: str):
        return generate_uid(entropy_srcs=["sdm phantom", str(phantom.seed), what])

    try:
        out.mkdir(parents=True)
        for s in _series_list(phantom):
            if multiframe:
                _enhanced(phantom, s, out / f"S{s.number:03d}" / "enhanced", uid)
            else:
                _classic(phantom, s, out / f"S{s.number:03d}", uid)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the DICOM study ({exc.strerror or exc})") from None
    return out
