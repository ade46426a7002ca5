"""DICOM cine studies as they leave the scanner: discovery, checks and assembly.

A study folder (any depth, any file names, with or without ``.dcm``) is read
with pydicom.  Every file that starts with the DICOM preamble (``DICM``) and
holds an image is indexed: classic MR Image Storage files contribute one 2D
image each, multi-frame (Enhanced MR) files one image per frame, with the
per-frame attributes taken from ``PerFrameFunctionalGroupsSequence`` and,
where absent there, from ``SharedFunctionalGroupsSequence``.

A file whose ``SOPInstanceUID`` was already seen (the same instance copied
twice) is skipped.  Images are grouped by ``SeriesInstanceUID``; within a series by position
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

Coordinates: ``ImagePositionPatient`` is the LPS center of the first pixel,
``ImageOrientationPatient`` the row direction (along increasing column index
``i``) then the column direction (along ``j``), ``PixelSpacing`` the spacing
between rows then between columns, i.e. ``(spacing_j, spacing_i)``.
"""

from .files import PARALLEL_DEG, DicomImage, DicomSeries, read_pixels, scan_folder
from .study import (
    LA_MIN_DEG,
    DicomStudy,
    find_study,
    read_la_views,
    read_sa,
    series_table,
    write_inputs,
)

__all__ = [
    "DicomImage",
    "DicomSeries",
    "DicomStudy",
    "scan_folder",
    "read_pixels",
    "find_study",
    "read_sa",
    "read_la_views",
    "series_table",
    "write_inputs",
    "PARALLEL_DEG",
    "LA_MIN_DEG",
]
