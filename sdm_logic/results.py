"""Write an analysis into an output folder, atomically.

Layout of the folder (``sdm run`` and each study of ``sdm demo``)::

    mesh/frame.pvd, mesh/frame_000.vtu ...   volumetric grids with strain point data
    endo/endo.pvd, epi/epi.pvd (+ .vtp)      surfaces with interpolated strain
    strain_curves.csv                        frame, time_s, segment, component, value
    summary.json                             parameters, peaks, timing, gross errors, quality
    strain_curves.png, bullseye.png, render_es.png

:func:`frame_grids` and :func:`surfaces` build the VTK datasets of an
:class:`~sdm_logic.pipeline.AnalysisResult` (the pipeline itself imports no
VTK); :func:`viewable` gives a viewer such as the 3D Slicer module the kind of
object :func:`sdm_logic.loaded.load_result` reads back from a written folder.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyvista as pv

from .folders import atomic_output_dir
from .loaded import LoadedResult
from .pipeline import AnalysisResult
from .report import (
    end_systolic_frame,
    peak_summary,
    plot_bullseye,
    plot_strain_curves,
    render_strain,
    write_curves_csv,
    write_summary,
)
from .strain import StrainCurves
from .vtkio import frame_grid, surface_series, write_series

__all__ = [
    "frame_grids", "surfaces", "summary_of", "viewable", "write_result", "write_result_into",
]


def frame_grids(result: AnalysisResult) -> list[pv.UnstructuredGrid]:
    """One volumetric grid per frame with the strain point data.

    Parameters
    ----------
    result : AnalysisResult

    Returns
    -------
    list of pyvista.UnstructuredGrid, length F
        :func:`~sdm_logic.vtkio.frame_grid` of every frame (LPS, mm): the
        model's tetrahedra at the fitted positions, with the strain, the
        observed control positions (NaN where not observed) and the outlier
        magnitudes the solver saw.
    """
    obs = result.tracks.positions[:, result.used]
    valid = result.tracks.valid[:, result.used]
    mags = result.outlier_magnitude()
    return [
        frame_grid(
            result.model,
            result.positions[f],
            result.strain,
            f,
            observed=np.where(valid[f][:, None], obs[f], np.nan),
            outlier_magnitude=mags[f],
            time=float(result.frame_times[f]),
        )
        for f in range(result.study.n_frames)
    ]


def surfaces(result: AnalysisResult) -> tuple[list[pv.PolyData], list[pv.PolyData]]:
    """Endo- and epicardial surfaces per frame with interpolated strain.

    Returns
    -------
    endo, epi : list of pyvista.PolyData, length F
        :func:`~sdm_logic.vtkio.surface_series` of ``result.model.endo`` and
        ``result.model.epi`` (LPS, mm).
    """
    return tuple(
        surface_series(
            surf, result.model, result.positions, result.strain, frame_times=result.frame_times
        )
        for surf in (result.model.endo, result.model.epi)
    )


def viewable(result: AnalysisResult) -> LoadedResult:
    """The meshes, surfaces and curves of ``result``, as a viewer takes them.

    Returns
    -------
    LoadedResult
        What :func:`~sdm_logic.loaded.load_result` reads from the folder
        :func:`write_result` writes for ``result``, without the round trip;
        its ``summary`` is left empty (:func:`summary_of` gives it).
    """
    endo, epi = surfaces(result)
    return LoadedResult(
        name=result.study.name, frame_times=result.frame_times, grids=frame_grids(result),
        endo=endo, epi=epi, curves=result.curves,
    )


def summary_of(result: AnalysisResult) -> dict[str, Any]:
    """The ``summary.json`` content of one analysis."""
    fit = result.fit
    return {
        "study": result.study.name,
        "method": result.params.method,
        "parameters": result.params.to_dict(),
        "gamma_used_mm": None if np.isnan(fit.gamma) else float(fit.gamma),
        "frames": int(result.study.n_frames),
        "frame_times_s": result.frame_times.tolist(),
        "planes": [p.name for p in result.study.planes],
        "tag_geometry": result.tag_geometry,
        "model_points": int(len(result.model.points)),
        "control_points": int(result.used.sum()),
        "dropped_control_points": int(result.model.dropped_controls.sum()),
        "tracked_points": int(len(result.used)),
        "invalid_observations": int((~result.tracks.valid[:, result.used]).sum()),
        "gross_errors_per_frame": result.gross_errors().tolist(),
        "solver": {"iterations": int(fit.n_iter), "converged": bool(fit.converged)},
        "end_systolic_frame": int(end_systolic_frame(result.curves)),
        "peaks": peak_summary(result.curves),
        "timing_s": {k: round(v, 3) for k, v in result.timings.items()},
        "notes": result.notes,
        "quality": result.quality.to_dict(),
    }


def write_result_into(
    folder: str | os.PathLike,
    result: AnalysisResult,
    *,
    compare: Mapping[str, StrainCurves] | None = None,
    truth: StrainCurves | None = None,
    extra_summary: Mapping[str, Any] | None = None,
) -> Path:
    """Write all outputs of one analysis into an existing, empty folder.

    Parameters
    ----------
    folder : path
        Destination (must exist).
    result : AnalysisResult
    compare : mapping of method name to StrainCurves, optional
        Curves of other methods drawn with this one in ``strain_curves.png``.
    truth : StrainCurves, optional
        Ground-truth curves, drawn dashed.
    extra_summary : mapping, optional
        Added to ``summary.json``.
    """
    out = Path(folder)
    grids = frame_grids(result)
    endo, epi = surfaces(result)
    for sub, datasets in (("mesh", grids), ("endo", endo), ("epi", epi)):
        (out / sub).mkdir()
        name = "frame" if sub == "mesh" else sub
        write_series(out / sub, datasets, result.frame_times, name=name)
    write_curves_csv(out / "strain_curves.csv", result.curves)
    methods = dict(compare or {})
    methods.setdefault(result.params.method, result.curves)
    quality = result.quality
    plot_strain_curves(
        out / "strain_curves.png", methods, truth=truth,
        title=f"Strain: {result.study.name} (quality: {quality.verdict})",
        questionable=quality.questionable_frames,
    )
    plot_bullseye(out / "bullseye.png", result.curves)
    es = end_systolic_frame(result.curves)
    # both surfaces: the cut-open view shows the endocardium inside the epicardium (Fig. 4)
    render_strain(out / "render_es.png", endo[es].merge(epi[es]), long_axis=result.model.long_axis)
    write_summary(out / "summary.json", {**summary_of(result), **(extra_summary or {})})
    return out


def write_result(
    dest: str | os.PathLike, result: AnalysisResult, *, force: bool = False, **kwargs: Any
) -> Path:
    """Write all outputs of one analysis to ``dest`` atomically (see module docstring).

    ``kwargs`` go to :func:`write_result_into`.  An existing non-empty ``dest``
    needs ``force``; a failure leaves no half-written folder.
    """
    with atomic_output_dir(dest, force=force) as tmp:
        write_result_into(tmp, result, **kwargs)
    return Path(dest)
