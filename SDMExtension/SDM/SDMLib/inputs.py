"""MRML input nodes -> ``sdm_logic`` inputs (and back, to load a study into a scene).

A tagged cine in Slicer is a ``vtkMRMLSequenceNode`` whose items are
``vtkMRMLScalarVolumeNode`` frames sharing one grid; a stack of ``K`` slices
gives ``K`` planes.  Volume arrays are ``[k, j, i]`` like SimpleITK's, so a
plane's images are ``(F, rows, cols)`` indexed ``[frame, j, i]`` exactly as in
:mod:`sdm_logic.imageio`.  Geometry comes from the node's IJK-to-RAS matrix
(composed with any linear parent transform) and is converted to LPS.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkCommonMath import vtkMatrix4x4

from sdm_logic.errors import GeometryError, InputError, ParameterError
from sdm_logic.imageio import CinePlane, PlaneGeometry

from .coords import LPS_FROM_RAS, flip_points, matrix_to_numpy, node_to_world, numpy_to_matrix

__all__ = [
    "VolumeGrid",
    "volume_grid",
    "planes_from_sequence",
    "sequence_frame_times",
    "sequence_from_planes",
    "labels_from_labelmap",
    "labelmap_from_planes",
    "find_segments",
    "labels_from_segmentation",
    "rv_insertion_from_markups",
]

_TIME_UNITS = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "ms": 1e-3, "msec": 1e-3}


@dataclass(frozen=True)
class VolumeGrid:
    """Voxel grid of a volume node in LPS.

    Attributes
    ----------
    shape : tuple of int
        Array shape ``(slices, rows, cols)``, i.e. ``[k, j, i]``.
    ijk_to_lps : ndarray of shape (4, 4)
        Homogeneous map from voxel index ``(i, j, k)`` to LPS position, mm.
    """

    shape: tuple[int, int, int]
    ijk_to_lps: np.ndarray

    def matches(self, other: VolumeGrid, *, atol_mm: float = 1e-3) -> bool:
        """Whether two grids coincide (same shape, voxel centers and steps within ``atol_mm``)."""
        if self.shape != other.shape:
            return False
        far = np.array([self.shape[2] - 1, self.shape[1] - 1, self.shape[0] - 1, 1.0])
        probe = np.column_stack([[0.0, 0.0, 0.0, 1.0], far, np.eye(4)[:, :3]])
        return bool(np.allclose(self.ijk_to_lps @ probe, other.ijk_to_lps @ probe, atol=atol_mm))

    def planes(self, *, thickness: float | None = None) -> list[PlaneGeometry]:
        """One :class:`PlaneGeometry` per slice ``k`` (LPS, mm)."""
        linear = self.ijk_to_lps[:3, :3]
        spacing = np.linalg.norm(linear, axis=0)
        if np.any(spacing <= 0):
            raise GeometryError("volume has a zero voxel spacing; fix the volume's geometry")
        direction = linear / spacing
        origin = self.ijk_to_lps[:3, 3]
        return [
            PlaneGeometry(
                origin=origin + k * linear[:, 2],
                direction=direction,
                spacing=spacing[:2],
                thickness=float(thickness or spacing[2]),
            )
            for k in range(self.shape[0])
        ]


def volume_grid(node, *, to_world: np.ndarray | None = None) -> VolumeGrid:
    """Grid of a volume node in LPS.

    Parameters
    ----------
    node : vtkMRMLVolumeNode
        Volume with image data.
    to_world : ndarray of shape (4, 4), optional
        RAS transform to world applied on top of the node's own IJK-to-RAS
        (defaults to the node's parent transform).
    """
    image = node.GetImageData()
    if image is None:
        raise InputError(f"volume '{node.GetName()}' has no image data; load the volume first")
    matrix = vtkMatrix4x4()
    node.GetIJKToRASMatrix(matrix)
    world = node_to_world(node) if to_world is None else np.asarray(to_world, float)
    nx, ny, nz = image.GetDimensions()
    return VolumeGrid((nz, ny, nx), LPS_FROM_RAS @ world @ matrix_to_numpy(matrix))


def _volume_array(node) -> np.ndarray:
    image = node.GetImageData()
    if image is None or image.GetPointData().GetScalars() is None:
        raise InputError(f"volume '{node.GetName()}' has no voxel data")
    if image.GetNumberOfScalarComponents() != 1:
        raise InputError(
            f"volume '{node.GetName()}' has {image.GetNumberOfScalarComponents()} components per "
            "voxel; SDM needs a scalar (magnitude) cine, one frame per sequence item"
        )
    nx, ny, nz = image.GetDimensions()
    return numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(nz, ny, nx)


def sequence_frame_times(sequence, *, frame_interval: float | None = None) -> np.ndarray:
    """Frame times of a cine sequence, s.

    Parameters
    ----------
    sequence : vtkMRMLSequenceNode
        Cine sequence.  Its index gives the times when it is numeric with a time
        unit (``s`` or ``ms``), as Slicer records for a time axis.
    frame_interval : float, optional
        Time between frames, s.  Overrides the index (needed when the index is a
        plain frame number).

    Returns
    -------
    ndarray of shape (F,)
        Increasing frame times, s.
    """
    count = sequence.GetNumberOfDataNodes()
    if frame_interval is not None:
        if not frame_interval > 0:
            raise ParameterError(f"frame_interval must be > 0 s, got {frame_interval}")
        return np.arange(count) * float(frame_interval)
    unit = (sequence.GetIndexUnit() or "").strip().lower()
    if unit not in _TIME_UNITS:
        raise ParameterError(
            f"sequence '{sequence.GetName()}' is indexed by '{sequence.GetIndexName()}' "
            f"(unit '{sequence.GetIndexUnit()}'), not by time; give the frame interval in s"
        )
    try:
        times = np.array([float(sequence.GetNthIndexValue(k)) for k in range(count)])
    except ValueError:
        raise ParameterError(
            f"sequence '{sequence.GetName()}' has non-numeric index values; give the frame "
            "interval in s"
        ) from None
    times = times * _TIME_UNITS[unit]
    if np.any(np.diff(times) <= 0):
        raise InputError(f"sequence '{sequence.GetName()}': frame times must increase")
    return times


def planes_from_sequence(
    sequence,
    *,
    kind: str = "SA",
    name: str | None = None,
    to_world: np.ndarray | None = None,
    frame_interval: float | None = None,
    thickness: float | None = None,
) -> tuple[list[CinePlane], np.ndarray]:
    """Convert a volume sequence into cine planes.

    Parameters
    ----------
    sequence : vtkMRMLSequenceNode
        Items are scalar volumes on one grid, frame 0 = end-diastole.
    kind : {"SA", "LA"}
        Plane kind given to every slice.
    name : str, optional
        Prefix of plane names (default ``kind``).
    to_world : ndarray of shape (4, 4), optional
        Linear RAS transform of the sequence's proxy node to world (identity).
    frame_interval : float, optional
        Time between frames, s, when the sequence index is not a time.
    thickness : float, optional
        Slice thickness, mm (default: the slice spacing).

    Returns
    -------
    planes : list of CinePlane
        One plane per slice, images ``(F, rows, cols)`` float32, LPS geometry, no labels.
    frame_times : ndarray of shape (F,)
        Frame times, s.
    """
    count = sequence.GetNumberOfDataNodes()
    if count < 2:
        raise InputError(f"sequence '{sequence.GetName()}' has {count} frame(s); a cine needs >= 2")
    frames, grid = [], None
    for f in range(count):
        node = sequence.GetNthDataNode(f)
        if not node.IsA("vtkMRMLScalarVolumeNode") or node.IsA("vtkMRMLLabelMapVolumeNode"):
            raise InputError(
                f"sequence '{sequence.GetName()}' item {f} is a {node.GetClassName()}; "
                "choose a sequence of scalar volumes (the tagged cine)"
            )
        g = volume_grid(node, to_world=np.eye(4) if to_world is None else to_world)
        if grid is None:
            grid = g
        elif not grid.matches(g):
            raise GeometryError(
                f"sequence '{sequence.GetName()}': frame {f} lies on another grid than frame 0; "
                "all frames of a cine must share one geometry"
            )
        frames.append(_volume_array(node).astype(np.float32))
    times = sequence_frame_times(sequence, frame_interval=frame_interval)
    stack = np.stack(frames)  # (F, K, rows, cols)
    prefix = name or kind
    planes = [
        CinePlane(stack[:, k], geo, None, kind, f"{prefix}{k}" if stack.shape[1] > 1 else prefix)
        for k, geo in enumerate(grid.planes(thickness=thickness))
    ]
    return planes, times


def _stack_grid(planes: list[CinePlane]) -> VolumeGrid:
    """Grid of parallel, evenly spaced planes sharing a pixel grid."""
    g0 = planes[0].geometry
    shape = planes[0].images.shape[1:]
    if len(planes) == 1:
        step = g0.thickness * g0.normal
    else:
        step = planes[1].geometry.origin - g0.origin
    for k, p in enumerate(planes):
        g = p.geometry
        if (
            p.images.shape[1:] != shape
            or not np.allclose(g.direction, g0.direction, atol=1e-6)
            or not np.allclose(g.spacing, g0.spacing)
            or not np.allclose(g.origin, g0.origin + k * step, atol=1e-4)
        ):
            raise GeometryError(
                f"plane {p.name}: planes of one volume must be parallel, evenly spaced and share "
                "one pixel grid; put other planes (e.g. each LA plane) in their own sequence"
            )
    if abs(float(step @ g0.normal)) <= 1e-9 or not np.allclose(
        step, (step @ g0.normal) * g0.normal, atol=1e-6
    ):
        raise GeometryError("planes must be stacked along their normal")
    ijk = np.eye(4)
    ijk[:3, 0] = g0.direction[:, 0] * g0.spacing[0]
    ijk[:3, 1] = g0.direction[:, 1] * g0.spacing[1]
    ijk[:3, 2] = step
    ijk[:3, 3] = g0.origin
    return VolumeGrid((len(planes),) + tuple(shape), ijk)


def _image_data(array: np.ndarray) -> vtkImageData:
    array = np.ascontiguousarray(array)
    nz, ny, nx = array.shape
    image = vtkImageData()
    image.SetDimensions(nx, ny, nz)
    scalars = numpy_support.numpy_to_vtk(array.ravel(), deep=True)
    scalars.SetName("ImageScalars")
    image.GetPointData().SetScalars(scalars)
    return image


def _set_grid(node, grid: VolumeGrid) -> None:
    node.SetIJKToRASMatrix(numpy_to_matrix(LPS_FROM_RAS @ grid.ijk_to_lps))


def sequence_from_planes(scene, planes: list[CinePlane], frame_times: np.ndarray, *, name: str):
    """Build a volume sequence node (one scalar volume per frame) from cine planes.

    The inverse of :func:`planes_from_sequence`: geometry is converted from LPS
    to RAS and the index is the frame time in s.

    Parameters
    ----------
    scene : vtkMRMLScene
        Scene the sequence node is added to.
    planes : list of CinePlane
        Parallel, evenly spaced planes on one pixel grid (e.g. a SA stack or one LA plane).
    frame_times : ndarray of shape (F,)
        Frame times, s.
    name : str
        Node name.

    Returns
    -------
    vtkMRMLSequenceNode
    """
    grid = _stack_grid(planes)
    stack = np.stack([p.images for p in planes], axis=1)  # (F, K, rows, cols)
    sequence = scene.AddNewNodeByClass("vtkMRMLSequenceNode", name)
    sequence.SetIndexName("time")
    sequence.SetIndexUnit("s")
    sequence.SetIndexType(sequence.NumericIndex)
    for f, t in enumerate(np.asarray(frame_times, float)):
        volume = scene.CreateNodeByClass("vtkMRMLScalarVolumeNode")
        volume.SetName(f"{name}_{f:04d}")
        volume.SetAndObserveImageData(_image_data(stack[f]))
        _set_grid(volume, grid)
        sequence.SetDataNodeAtValue(volume, format(float(t), ".12g"))
        volume.UnRegister(None)
    return sequence


def labelmap_from_planes(scene, planes: list[CinePlane], *, name: str):
    """Put the ED label maps of parallel planes in a ``vtkMRMLLabelMapVolumeNode`` on their grid."""
    if any(p.labels is None for p in planes):
        raise InputError("every plane needs ED labels to build a label map volume")
    node = scene.AddNewNodeByClass("vtkMRMLLabelMapVolumeNode", name)
    node.SetAndObserveImageData(_image_data(np.stack([p.labels for p in planes]).astype(np.int16)))
    _set_grid(node, _stack_grid(planes))
    return node


def labels_from_labelmap(node, grid: VolumeGrid) -> np.ndarray:
    """ED labels of a label map volume on the cine grid.

    Parameters
    ----------
    node : vtkMRMLLabelMapVolumeNode or vtkMRMLScalarVolumeNode
        Integer label volume.
    grid : VolumeGrid
        Grid of the cine it must lie on (see :func:`volume_grid`).

    Returns
    -------
    ndarray of shape (slices, rows, cols), int16

    Raises
    ------
    GeometryError
        If the label map is on another grid: resample it onto the cine first
        (Slicer: Resample Image (BRAINS) or Segmentations > Export to label map
        with the cine as reference volume).
    """
    own = volume_grid(node)
    flips = _axis_flips(own, grid)
    if flips is None:
        raise GeometryError(
            f"label map '{node.GetName()}' (size {own.shape[::-1]}) is not on the cine grid "
            f"(size {grid.shape[::-1]}); resample it onto the cine, e.g. export the "
            "segmentation to a label map with the cine as reference volume"
        )
    values = _volume_array(node)
    if flips:
        values = np.flip(values, axis=flips)
    if not np.allclose(values, np.round(values)):
        raise InputError(f"label map '{node.GetName()}' must hold integer labels")
    return values.astype(np.int16)


def _axis_flips(own: VolumeGrid, grid: VolumeGrid) -> tuple[int, ...] | None:
    """Array axes to reverse so that ``own``'s voxels land on ``grid``'s, or None if impossible.

    Slicer stores a volume whose direction matrix is left-handed with its slice
    axis reversed, so the same voxels can come with reversed index axes.
    """
    if own.shape != grid.shape:
        return None
    if own.matches(grid):
        return ()
    index_map = np.linalg.inv(own.ijk_to_lps) @ grid.ijk_to_lps  # grid index -> own index
    signs = np.round(np.diag(index_map[:3, :3]))
    size = np.array(grid.shape[::-1], float) - 1  # (i, j, k) extents
    expected = np.where(signs < 0, size, 0.0)
    if (
        not np.all(np.abs(signs) == 1)
        or not np.allclose(index_map[:3, :3], np.diag(signs), atol=1e-6)
        or not np.allclose(index_map[:3, 3], expected, atol=1e-4)
    ):
        return None
    return tuple(2 - a for a in range(3) if signs[a] < 0)  # ijk axis a is array axis 2 - a


_SEGMENT_PATTERNS = {
    "myocardium": re.compile(r"myo|wall", re.IGNORECASE),
    "blood_pool": re.compile(r"blood|pool|cavity|lumen|lv\s*bp|endo", re.IGNORECASE),
}


def find_segments(segmentation) -> dict[str, str]:
    """Segment IDs of the myocardium and the blood pool, matched by segment name.

    Names containing "myo" or "wall" are the myocardium; "blood", "pool",
    "cavity", "lumen" or "endo" the blood pool.

    Returns
    -------
    dict
        ``{"myocardium": id, "blood_pool": id}``; the blood pool is omitted when absent.
    """
    seg = segmentation.GetSegmentation()
    names = {seg.GetNthSegmentID(k): seg.GetNthSegment(k).GetName()
             for k in range(seg.GetNumberOfSegments())}
    found: dict[str, str] = {}
    for role, pattern in _SEGMENT_PATTERNS.items():
        hits = [sid for sid, label in names.items() if pattern.search(label)]
        hits = [sid for sid in hits if sid not in found.values()]
        if len(hits) > 1:
            raise InputError(
                f"segmentation '{segmentation.GetName()}': segments {[names[h] for h in hits]} "
                f"all look like the {role.replace('_', ' ')}; keep one or rename the others"
            )
        if hits:
            found[role] = hits[0]
    if "myocardium" not in found:
        raise InputError(
            f"segmentation '{segmentation.GetName()}' has no myocardium segment (segments: "
            f"{sorted(names.values())}); name the LV myocardium segment 'myocardium'"
        )
    return found


def labels_from_segmentation(
    scene,
    segmentation,
    reference_volume,
    *,
    export,
    myocardium_label: int,
    blood_pool_label: int,
) -> np.ndarray:
    """ED labels from a segmentation node, rasterised on the cine grid.

    Parameters
    ----------
    scene : vtkMRMLScene
        Scene for the temporary label map node (removed before returning).
    segmentation : vtkMRMLSegmentationNode
        ED segmentation with a myocardium and optionally a blood-pool segment
        (see :func:`find_segments`).
    reference_volume : vtkMRMLScalarVolumeNode
        A frame of the cine: the grid the labels are rasterised on.
    export : callable
        ``export(segmentation, segment_ids: list[str], labelmap_node, reference_volume) -> bool``,
        Slicer's ``vtkSlicerSegmentationsModuleLogic.ExportSegmentsToLabelmapNode``
        (which resamples onto the reference).
    myocardium_label, blood_pool_label : int
        Label values written for the two segments.

    Returns
    -------
    ndarray of shape (slices, rows, cols), int16
    """
    grid = volume_grid(reference_volume)
    roles = find_segments(segmentation)
    values = {"myocardium": myocardium_label, "blood_pool": blood_pool_label}
    labels = np.zeros(grid.shape, np.int16)
    temporary = scene.AddNewNodeByClass("vtkMRMLLabelMapVolumeNode", "SDM temporary labels")
    try:
        for role in ("blood_pool", "myocardium"):  # myocardium wins where both overlap
            if role not in roles:
                continue
            if not export(segmentation, [roles[role]], temporary, reference_volume):
                raise InputError(
                    f"segmentation '{segmentation.GetName()}': exporting segment "
                    f"'{roles[role]}' to a label map failed"
                )
            mask = labels_from_labelmap(temporary, grid) > 0
            labels[mask] = values[role]
    finally:
        scene.RemoveNode(temporary)
    return labels


def rv_insertion_from_markups(markups, *, index: int = 0) -> np.ndarray:
    """Anterior RV insertion point from a markups node, LPS mm, ndarray of shape (3,).

    Uses the world position of control point ``index`` (RAS in the scene).
    """
    count = markups.GetNumberOfControlPoints()
    if count <= index:
        raise InputError(
            f"markups '{markups.GetName()}' has {count} control point(s); place the anterior "
            "RV insertion point first"
        )
    position = [0.0, 0.0, 0.0]
    markups.GetNthControlPointPositionWorld(index, position)
    return flip_points(np.array(position))
