"""An SDM output folder read back: the meshes, surfaces and strain curves of one analysis.

``sdm run`` / ``sdm demo`` write ``mesh/frame.pvd``, ``endo/endo.pvd`` and
``epi/epi.pvd`` (see :mod:`sdm_logic.results`).  :func:`load_result` reads
them and recomputes the strain curves from the strain point data of the
volumetric frames (the same means :func:`sdm_logic.strain.curves` takes during
the analysis), so a viewer such as the 3D Slicer module can rebuild its scene
from disk without re-running the analysis.  Positions stay LPS, mm.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyvista as pv

from .errors import InputError
from .strain import COMPONENTS, StrainCurves, curves
from .vtkio import read_series

__all__ = ["LoadedResult", "SavedStrain", "load_result"]


@dataclass(frozen=True)
class SavedStrain:
    """The strain arrays stored with the frames of an output folder.

    Attributes
    ----------
    values : ndarray of shape (F, n, 6)
        Green-Lagrange strain per frame and model point, :data:`COMPONENTS` order.
    segments : ndarray of shape (n,), int
        AHA segment of every point (0 = none).
    """

    values: np.ndarray
    segments: np.ndarray


@dataclass
class LoadedResult:
    """What an output folder holds, with the accessors of ``AnalysisResult`` a viewer uses.

    Attributes
    ----------
    name : str
        Study name (from ``summary.json``; the folder name when absent).
    frame_times : ndarray of shape (F,)
        s.
    grids : list of pyvista.UnstructuredGrid, length F
        Volumetric frames (LPS, mm) with ``Displacement``, strain and ``AHASegment``.
    endo, epi : list of pyvista.PolyData, length F
        Surfaces with interpolated strain.
    curves : StrainCurves
        Global, mid and AHA segment curves recomputed from ``grids``.
    summary : dict
        ``summary.json`` (empty when the folder has none).
    """

    name: str
    frame_times: np.ndarray
    grids: list
    endo: list
    epi: list
    curves: StrainCurves
    summary: dict = field(default_factory=dict)

    def frame_grids(self) -> list:
        return self.grids

    def surfaces(self) -> tuple[list, list]:
        return self.endo, self.epi


def _saved_strain(grids: list[pv.DataSet], folder: Path) -> SavedStrain:
    names = (*COMPONENTS, "AHASegment")
    for f, grid in enumerate(grids):
        missing = [n for n in names if n not in grid.point_data]
        if missing or grid.n_points != grids[0].n_points:
            raise InputError(
                f"{folder}: frame {f} of mesh/frame.pvd lacks {missing or 'the ED point count'}; "
                "it was not written by sdm run or sdm demo")
    values = np.stack([np.column_stack([g.point_data[c] for c in COMPONENTS]) for g in grids])
    return SavedStrain(values, np.asarray(grids[0].point_data["AHASegment"], dtype=int))


def _summary(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"{path} is not valid JSON ({e}); rewrite it with sdm run") from None


def load_result(folder: str | os.PathLike) -> LoadedResult:
    """Read the output folder of one analysis.

    Parameters
    ----------
    folder : path
        Written by ``sdm run --out`` (or one study folder of ``sdm demo``):
        ``mesh/frame.pvd``, ``endo/endo.pvd`` and ``epi/epi.pvd`` are required.

    Returns
    -------
    LoadedResult
    """
    root = Path(folder)
    if not (root / "mesh" / "frame.pvd").is_file():
        raise InputError(f"{root} has no mesh/frame.pvd; choose the folder sdm run --out wrote")
    times, grids = read_series(root / "mesh" / "frame.pvd")
    surfaces = [read_series(root / sub / f"{sub}.pvd") for sub in ("endo", "epi")]
    for sub, (t, _) in zip(("endo", "epi"), surfaces, strict=True):
        if t.shape != times.shape or not np.allclose(t, times):
            raise InputError(f"{root}: {sub}/{sub}.pvd has other frames than mesh/frame.pvd; "
                             "the folder mixes two analyses")
    summary = _summary(root)
    return LoadedResult(
        name=str(summary.get("study") or root.name), frame_times=times, grids=grids,
        endo=surfaces[0][1], epi=surfaces[1][1],
        curves=curves(_saved_strain(grids, root), frame_times=times), summary=summary,
    )
