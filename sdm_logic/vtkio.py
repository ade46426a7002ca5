"""VTK output: per-frame volumetric grids and surfaces with strain, ``.pvd`` series.

Every dataset carries the field-data string array ``SPACE`` = ``LPS`` (how 3D
Slicer tells LPS from RAS files) and ``TimeValue`` (s) when the frame time is
known.  Volumetric frames are ``vtkUnstructuredGrid`` s of the model's tetrahedra
with point data

- ``Displacement`` (n, 3): current - ED position, mm;
- ``Err Ecc Ell Erc Erl Ecl`` (n,): Green-Lagrange strain, cardiac frame;
- ``AHASegment`` (n,): 1..17 (0 = none);
- ``IsControl`` (n,) uint8, ``ObservedPosition`` (n, 3) mm (NaN for points
  that are not control points or not observed in the frame) and
  ``OutlierMagnitude`` (n,) mm (0 for non-control points): what the solver saw.

Endo- and epicardial surfaces (Fig. 4 of the paper) are moved and colored by
linear interpolation from the model points, as in the paper: every surface
vertex takes the barycentric combination of the four corners of the ED model
tetrahedron containing it (exact for fields linear over the cell); a vertex
outside the tetrahedra (the fitted surface and the cells need not agree
exactly) takes the value at the closest point of the closest tetrahedron.  The
weights are computed once on the ED configuration (material points) and
applied to every frame's displacement and strain.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import pyvista as pv

from ._checks import check_points, check_shape
from .errors import InputError, OutputError
from .strain import COMPONENTS, Strain

__all__ = [
    "frame_grid",
    "interpolation_weights",
    "read_series",
    "surface_series",
    "write_series",
]

_VTK_TETRA = 10


class GridModel(Protocol):
    """What :func:`frame_grid` needs of a :class:`~sdm_logic.model.MeshlessModel`."""

    points: np.ndarray
    cells: np.ndarray
    control_idx: np.ndarray


def _tag(ds: pv.DataSet, time: float | None) -> None:
    ds.field_data["SPACE"] = np.array(["LPS"])
    if time is not None:
        ds.field_data["TimeValue"] = np.array([float(time)])


def _strain_point_data(ds: pv.DataSet, values: np.ndarray, segments: np.ndarray) -> None:
    for c, name in enumerate(COMPONENTS):
        ds.point_data[name] = np.ascontiguousarray(values[:, c])
    ds.point_data["AHASegment"] = np.asarray(segments, dtype=np.int32)


def frame_grid(
    model: GridModel,
    positions_f: np.ndarray,
    strain: Strain | None = None,
    f: int = 0,
    *,
    observed: np.ndarray | None = None,
    outlier_magnitude: np.ndarray | None = None,
    time: float | None = None,
    point_data: Mapping[str, np.ndarray] | None = None,
) -> pv.UnstructuredGrid:
    """Volumetric grid of one frame.

    Parameters
    ----------
    model : MeshlessModel
        Uses ``points`` (n, 3) ED positions, ``cells`` (c, 4) tetrahedra and
        ``control_idx`` (m,).
    positions_f : ndarray of shape (n, 3)
        Model point positions in this frame, mm.
    strain : Strain, optional
        Adds the six strain components of frame ``f`` and ``AHASegment``.
    f : int, default 0
        Frame index into ``strain``.
    observed : ndarray of shape (m, 3), optional
        Observed positions of the control points in this frame, mm (NaN = unobserved).
    outlier_magnitude : ndarray of shape (m,), optional
        Norm of the sparse error of each control point in this frame, mm.
    time : float, optional
        Frame time, s (field data ``TimeValue``).
    point_data : mapping of str to ndarray of shape (n, ...), optional
        Further point arrays.

    Returns
    -------
    pyvista.UnstructuredGrid
        Point data and field data as in the module docstring.
    """
    ed = check_points(model.points, "model.points")
    pos = check_points(positions_f, "positions_f")
    n = len(ed)
    if pos.shape != ed.shape:
        raise InputError(
            f"positions_f must have shape {ed.shape} like model.points, got {pos.shape}"
        )
    grid = pv.UnstructuredGrid({_VTK_TETRA: _checked_cells(model.cells, n)}, pos)
    grid.point_data["Displacement"] = pos - ed
    if strain is not None:
        if strain.values.shape[1] != n:
            raise InputError(f"strain has {strain.values.shape[1]} points, the model {n}")
        _strain_point_data(grid, strain.values[f], strain.segments)
    ctrl = np.asarray(model.control_idx, dtype=np.int64)
    is_ctrl = np.zeros(n, dtype=np.uint8)
    is_ctrl[ctrl] = 1
    grid.point_data["IsControl"] = is_ctrl
    obs = np.full((n, 3), np.nan)
    if observed is not None:
        obs[ctrl] = check_shape(observed, (len(ctrl), 3), "observed")
    grid.point_data["ObservedPosition"] = obs
    mag = np.zeros(n)
    if outlier_magnitude is not None:
        mag[ctrl] = check_shape(outlier_magnitude, (len(ctrl),), "outlier_magnitude")
    grid.point_data["OutlierMagnitude"] = mag
    for name, arr in (point_data or {}).items():
        grid.point_data[name] = check_shape(arr, (n,) + np.shape(arr)[1:], name)
    _tag(grid, time)
    return grid


def _checked_cells(cells: np.ndarray, n: int) -> np.ndarray:
    c = np.asarray(cells, dtype=np.int64)
    if c.ndim != 2 or c.shape[1] != 4 or len(c) == 0 or c.min() < 0 or c.max() >= n:
        raise InputError(
            f"model.cells must be a non-empty (c, 4) array of tetrahedra over {n} points"
        )
    return c


def interpolation_weights(
    points: np.ndarray, cells: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear (barycentric) interpolation weights from tetrahedra corners to target points.

    Parameters
    ----------
    points : ndarray of shape (n, 3)
        ED model points, mm.
    cells : ndarray of shape (c, 4), int
        Tetrahedra over ``points``.
    targets : ndarray of shape (p, 3)
        Points to interpolate at (surface vertices), mm.

    Returns
    -------
    idx : ndarray of shape (p, 4), int
        Model points of the containing (else closest) tetrahedron.
    weights : ndarray of shape (p, 4)
        Barycentric coordinates of the target (else of its closest point on
        that tetrahedron); rows sum to 1.  Non-negative, except that a target
        VTK finds in a cell within its search tolerance keeps its exact
        (possibly slightly negative) coordinates.
    """
    pts, dst = check_points(points, "points"), check_points(targets, "targets")
    cells = _checked_cells(cells, len(pts))
    grid = pv.UnstructuredGrid({_VTK_TETRA: cells}, pts)
    cell_id = np.atleast_1d(grid.find_containing_cell(dst))
    at = dst.copy()
    out = cell_id < 0
    if out.any():
        cid, closest = grid.find_closest_cell(dst[out], return_closest_point=True)
        cell_id[out], at[out] = cid, np.reshape(closest, (-1, 3))
    idx = cells[cell_id]
    corners = pts[idx]  # (p, 4, 3)
    T = (corners[:, 1:] - corners[:, :1]).transpose(0, 2, 1)  # columns v1-v0, v2-v0, v3-v0
    lam = (np.linalg.pinv(T) @ (at - corners[:, 0])[..., None])[..., 0]
    w = np.column_stack([1 - lam.sum(axis=1), lam])
    # inside (within VTK's search tolerance): exact coordinates, reproducing linear fields;
    # outside: the closest point is on the cell, so only rounding can make weights negative
    w[out] = np.clip(w[out], 0, None)
    return idx, w / w.sum(axis=1, keepdims=True)


def surface_series(
    surface: pv.PolyData,
    model: GridModel,
    positions: np.ndarray,
    strain: Strain | None = None,
    *,
    frame_times: np.ndarray | None = None,
) -> list[pv.PolyData]:
    """A surface moved and colored with the model, one PolyData per frame.

    Parameters
    ----------
    surface : pyvista.PolyData
        ED surface (endo- or epicardium), mm LPS.
    model : MeshlessModel
        Uses ``points`` (ED, mm) and ``cells`` (tetrahedra).
    positions : ndarray of shape (F, n, 3)
        Model point positions per frame, mm.
    strain : Strain, optional
        Interpolated to the vertices (six components); ``AHASegment`` of the
        corner with the largest weight.
    frame_times : ndarray of shape (F,), optional
        Frame times, s.

    Returns
    -------
    list of pyvista.PolyData, length F
        Points moved by the interpolated displacement; point data
        ``Displacement`` and the strain arrays; field data ``SPACE``.
    """
    if not hasattr(model, "cells"):
        raise InputError(
            f"model must be the MeshlessModel (points and tetrahedral cells), got {type(model)}"
        )
    ed = check_points(model.points, "model.points")
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[1:] != ed.shape:
        raise InputError(f"positions must have shape (F, {len(ed)}, 3), got {pos.shape}")
    verts = np.asarray(surface.points, dtype=float)
    idx, w = interpolation_weights(ed, model.cells, verts)
    disp = np.einsum("pk,fpkc->fpc", w, (pos - ed)[:, idx])
    out = []
    for f in range(len(pos)):
        s = surface.copy(deep=True)
        s.clear_data()
        s.points = verts + disp[f]
        s.point_data["Displacement"] = disp[f]
        if strain is not None:
            vals = np.einsum("pk,pkc->pc", w, strain.values[f][idx])
            nearest = idx[np.arange(len(idx)), np.argmax(w, axis=1)]
            _strain_point_data(s, vals, strain.segments[nearest])
        _tag(s, None if frame_times is None else frame_times[f])
        out.append(s)
    return out


SERIES_COMPRESSION = "lz4"
"""Compressor of the XML frame files: LZ4 wrote the human phantom's 75 files 3x faster
than VTK's default zlib, for 1.4x their size; the XML readers of VTK (ParaView, 3D Slicer)
read it as they read zlib."""


def write_series(
    out_dir: str | os.PathLike,
    datasets: Sequence[pv.DataSet],
    frame_times: np.ndarray,
    *,
    name: str = "frame",
) -> Path:
    """Write one XML file per frame and a ParaView ``.pvd`` collection listing them.

    Parameters
    ----------
    out_dir : path
        Existing folder.
    datasets : sequence of pyvista.UnstructuredGrid or pyvista.PolyData, length F
        Written as ``{name}_{f:03d}.vtu`` (or ``.vtp``).
    frame_times : ndarray of shape (F,)
        Times of the frames, s (``timestep`` in the ``.pvd``).
    name : str, default "frame"
        File stem.

    Returns
    -------
    Path
        The ``{name}.pvd`` file.
    """
    out = Path(out_dir)
    times = check_shape(np.asarray(frame_times, dtype=float), (len(datasets),), "frame_times")
    if not out.is_dir():
        raise OutputError(f"output folder {out} does not exist; create it first")
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for f, (ds, t) in enumerate(zip(datasets, times, strict=True)):
        ext = ".vtp" if isinstance(ds, pv.PolyData) else ".vtu"
        fname = f"{name}_{f:03d}{ext}"
        ds.save(out / fname, binary=True, compression=SERIES_COMPRESSION)
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=fname)
    pvd = out / f"{name}.pvd"
    ET.ElementTree(root).write(pvd, xml_declaration=True, encoding="utf-8")
    return pvd


def read_series(pvd: str | os.PathLike) -> tuple[np.ndarray, list[pv.DataSet]]:
    """Read a ``.pvd`` collection written by :func:`write_series`.

    Parameters
    ----------
    pvd : path
        The ``{name}.pvd`` file; the files it lists are relative to its folder.

    Returns
    -------
    frame_times : ndarray of shape (F,)
        ``timestep`` of each dataset, s, in file order.
    datasets : list of pyvista.DataSet, length F
    """
    path = Path(pvd)
    if not path.is_file():
        raise InputError(f"{path} does not exist; give the .pvd file of an SDM output folder")
    try:
        entries = ET.parse(path).getroot().findall("./Collection/DataSet")
    except ET.ParseError as e:
        raise InputError(f"{path} is not a ParaView .pvd collection ({e}); give the .pvd "
                         "file an SDM run wrote") from None
    missing = [e.get("file") for e in entries if not (path.parent / e.get("file", "")).is_file()]
    if not entries or missing:
        raise InputError(f"{path} lists {len(entries)} datasets, missing {missing[:3]}; copy the "
                         "whole output folder")
    times = np.array([float(e.get("timestep", "nan")) for e in entries])
    return times, [pv.read(path.parent / e.get("file")) for e in entries]
