"""Reports: strain-curve and bullseye plots, an end-systolic render, CSV and JSON summaries.

Plots are drawn on :class:`matplotlib.figure.Figure` objects (no pyplot state,
no display needed) and show strain in percent; CSV and JSON keep the
dimensionless values.  The render uses pyvista off screen (VTK falls back to
its headless OpenGL when no X server is reachable).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pyvista as pv
from matplotlib import colors
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from vtkmodules.vtkCommonCore import vtkLogger

from .errors import InputError
from .strain import COMPONENTS, StrainCurves

__all__ = [
    "CSV_COLUMNS",
    "end_systolic_frame",
    "peak_summary",
    "plot_bullseye",
    "plot_strain_curves",
    "render_strain",
    "write_curves_csv",
    "write_summary",
]

_CMAP = "RdBu_r"  # diverging: blue = shortening, red = thickening
_SERIES_TITLES = {"global": "global", "mid": "mid-ventricular (AHA 7-12)"}
CSV_COLUMNS = ("frame", "time_s", "segment", "component", "value")


def _component_index(name: str) -> int:
    if name not in COMPONENTS:
        raise InputError(f"unknown strain component {name!r}; choose from {COMPONENTS}")
    return COMPONENTS.index(name)


def end_systolic_frame(curves: StrainCurves) -> int:
    """End-systolic frame: where the global circumferential strain is most negative.

    Parameters
    ----------
    curves : StrainCurves

    Returns
    -------
    int
        Frame index of the global Ecc peak.
    """
    return int(curves.peak_frame[curves.labels.index("global"), COMPONENTS.index("Ecc")])


def _x_axis(curves: Sequence[StrainCurves]) -> tuple[list[np.ndarray], str]:
    """One x array per curve set: time after ED in ms if all have frame times, else frames."""
    if any(c.frame_times is None for c in curves):
        return [np.arange(c.values.shape[1]) for c in curves], "frame"
    return [1e3 * (c.frame_times - c.frame_times[0]) for c in curves], "time after ED (ms)"


def plot_strain_curves(
    path: str | os.PathLike,
    methods: Mapping[str, StrainCurves],
    *,
    truth: StrainCurves | None = None,
    series: Sequence[str] = ("global", "mid"),
    components: Sequence[str] = ("Err", "Ecc", "Ell"),
    title: str = "Strain over the cardiac cycle",
    questionable: Sequence[int] = (),
) -> Path:
    """Strain curves in the style of the paper's Fig. 3, saved as PNG.

    Parameters
    ----------
    path : path
        Output ``.png``.
    methods : mapping of str to StrainCurves
        One solid line per method (e.g. ``{"l1l2": ..., "ldm": ...}``).
    truth : StrainCurves, optional
        Ground truth, drawn dashed black.
    series : sequence of str, default ("global", "mid")
        One column per series (labels of :class:`StrainCurves`).
    components : sequence of str, default ("Err", "Ecc", "Ell")
        One row per component; add shears (``"Erc"`` ...) as wanted.
    title : str
        Figure title.
    questionable : sequence of int, default ()
        Frames the quality verdict found questionable, shaded (each frame's
        span reaches halfway to its neighbors).

    Returns
    -------
    Path
    """
    if not methods:
        raise InputError("methods is empty; pass at least one {name: StrainCurves}")
    rows = [_component_index(c) for c in components]
    styles = [(name, cur, {"lw": 1.6, "marker": ".", "ms": 4}) for name, cur in methods.items()]
    if truth is not None:
        styles.append(("ground truth", truth, {"color": "k", "ls": "--", "lw": 1.4}))
    xs, xlabel = _x_axis([cur for _, cur, _ in styles])
    fig = Figure(figsize=(4.2 * len(series) + 0.6, 2.5 * len(rows) + 0.9), layout="constrained")
    axes = fig.subplots(len(rows), len(series), squeeze=False, sharex=True)
    for col, label in enumerate(series):
        for row, c in enumerate(rows):
            ax = axes[row, col]
            _shade_frames(ax, xs[0], questionable)
            for x, (name, cur, style) in zip(xs, styles, strict=True):
                ax.plot(x, 100 * cur.series(label)[:, c], label=name, **style)
            ax.axhline(0, color="0.6", lw=0.6)
            ax.grid(alpha=0.3)
            ax.set_ylabel(f"{COMPONENTS[c]} (%)")
            if row == 0:
                ax.set_title(_SERIES_TITLES.get(label, f"AHA segment {label}"))
            if row == len(rows) - 1:
                ax.set_xlabel(xlabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), frameon=False)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    return Path(path)


def _shade_frames(ax, x: np.ndarray, frames: Sequence[int]) -> None:
    """Shade the spans of ``frames`` on the axis ``x`` (F,), each halfway to its neighbors."""
    if len(frames) == 0:
        return
    if min(frames) < 0 or max(frames) >= len(x):
        raise InputError(f"questionable frames must lie in [0, {len(x) - 1}], got {list(frames)}")
    mid = (x[1:] + x[:-1]) / 2 if len(x) > 1 else np.zeros(0)
    edges = np.r_[x[0] - (mid[0] - x[0] if len(mid) else 0.5), mid,
                  x[-1] + (x[-1] - mid[-1] if len(mid) else 0.5)]
    for k, f in enumerate(sorted(set(int(f) for f in frames))):
        ax.axvspan(edges[f], edges[f + 1], color="tab:orange", alpha=0.18, lw=0,
                   label="questionable frames" if k == 0 else None)


def _bullseye_wedges():
    """(segment, inner radius, center angle deg, width deg) in the AHA bullseye layout."""
    out = [(17, 0.0, 90.0, 360.0)]
    for k in range(1, 13):  # basal outer ring, mid ring: 1 at the top, counter-clockwise
        out.append((k, 3.0 if k <= 6 else 2.0, 90.0 + 60.0 * ((k - 1) % 6), 60.0))
    for k in range(13, 17):  # apical ring: 13 anterior (top), 14 septal (left), ...
        out.append((k, 1.0, 90.0 + 90.0 * (k - 13), 90.0))
    return out


def plot_bullseye(
    path: str | os.PathLike,
    curves: StrainCurves,
    *,
    components: Sequence[str] = ("Ecc", "Err"),
    title: str = "Peak strain per AHA segment",
) -> Path:
    """AHA 17-segment bullseye of peak strains, saved as PNG.

    Standard layout, as seen from the apex: outer ring basal (1 anterior at the
    top, septum on the left), then mid, apical, apex (17) in the center.  Each
    segment shows its number and its peak (percent); colors use a diverging
    map centered on zero; empty segments are gray.

    Parameters
    ----------
    path : path
        Output ``.png``.
    curves : StrainCurves
    components : sequence of str, default ("Ecc", "Err")
        One bullseye per component.
    title : str
        Figure title.

    Returns
    -------
    Path
    """
    fig = Figure(figsize=(4.6 * len(components), 4.9), layout="constrained")
    cmap = matplotlib.colormaps[_CMAP]
    for p, name in enumerate(components):
        c = _component_index(name)
        peaks = 100 * curves.peak[[curves.labels.index(str(k)) for k in range(1, 18)], c]
        vmax = np.nanmax(np.abs(peaks)) if np.isfinite(peaks).any() else 1.0
        norm = colors.Normalize(-vmax, vmax)
        ax = fig.add_subplot(1, len(components), p + 1, projection="polar")
        for seg, r0, center, width in _bullseye_wedges():
            v = peaks[seg - 1]
            face = cmap(norm(v)) if np.isfinite(v) else (0.85, 0.85, 0.85, 1)
            ax.bar(
                np.deg2rad(center),
                1.0,
                width=np.deg2rad(width),
                bottom=r0,
                color=face,
                edgecolor="none" if seg == 17 else "k",  # no radial seam in the full circle
                linewidth=0.8,
            )
            rt = 0.0 if seg == 17 else r0 + 0.5
            dark = np.isfinite(v) and abs(v) > 0.6 * vmax
            text = f"{seg}\n{v:.1f}" if np.isfinite(v) else f"{seg}\n-"
            ax.text(
                np.deg2rad(center),
                rt,
                text,
                ha="center",
                va="center",
                fontsize=8,
                color="w" if dark else "k",
            )
        ax.plot(np.linspace(0, 2 * np.pi, 181), np.ones(181), "k", lw=0.8)
        ax.set_ylim(0, 4)
        ax.set_axis_off()
        ax.set_title(f"peak {name}", pad=10)
        bar = fig.colorbar(
            ScalarMappable(norm, cmap), ax=ax, orientation="horizontal", fraction=0.05, pad=0.02
        )
        bar.set_label(f"peak {name} (%)")
    fig.suptitle(f"{title}\n(viewed from the apex: anterior top, septum left)", fontsize=10)
    fig.savefig(path, dpi=110)
    return Path(path)


def render_strain(
    path: str | os.PathLike,
    grid: pv.DataSet,
    *,
    component: str = "Ecc",
    long_axis: np.ndarray | None = None,
    title: str = "Ecc at end-systole",
    window_size: tuple[int, int] = (1100, 550),
) -> Path:
    """Off-screen render of the LV colored by a strain component, saved as PNG.

    Two views side by side: the whole LV (epicardium) and the LV cut in half
    along the long axis (endocardium and wall), with a diverging color map
    centered on zero and a scalar bar in percent.

    Parameters
    ----------
    path : path
        Output ``.png``.
    grid : pyvista.DataSet
        A frame from :func:`sdm_logic.vtkio.frame_grid` (point data ``component``).
    component : str, default "Ecc"
    long_axis : ndarray of shape (3,), optional
        Apex -> base direction, drawn upward; default: the grid's longest extent.
    title : str
    window_size : (int, int)
        Pixels.

    Returns
    -------
    Path
    """
    _component_index(component)
    if component not in grid.point_data:
        raise InputError(
            f"grid has no point array {component!r}; build it with frame_grid(strain=)"
        )
    ds = grid.copy()
    ds.point_data["strain (%)"] = 100 * np.asarray(grid.point_data[component])
    surf = ds if isinstance(ds, pv.PolyData) else ds.extract_surface(algorithm=None)
    up = _up_direction(surf, long_axis)
    side = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
    side /= np.linalg.norm(side)
    vmax = float(np.abs(ds.point_data["strain (%)"]).max()) or 1.0
    # keep the half behind the plane; its cut face looks toward +side
    cut = ds.clip(normal=side, origin=ds.center).extract_surface(algorithm=None)
    bar = {
        "title": f"{component} (%)",
        "vertical": True,
        "position_x": 0.83,
        "height": 0.7,
        "position_y": 0.15,
        "fmt": "%.0f",
        "color": "black",
    }
    center, dist = np.asarray(ds.center), 3.2 * ds.length / 2
    views = ((surf, "outside", -1.0), (cut, "cut open along the long axis", 1.0))
    with _quiet_vtk_stderr():
        plotter = pv.Plotter(off_screen=True, shape=(1, 2), window_size=list(window_size))
        for i, (mesh, name, sign) in enumerate(views):
            plotter.subplot(0, i)
            plotter.set_background("white")
            plotter.add_mesh(
                mesh,
                scalars="strain (%)",
                cmap=_CMAP,
                clim=(-vmax, vmax),
                show_scalar_bar=i == 1,
                smooth_shading=True,
                ambient=0.25,
                scalar_bar_args=bar,
            )
            plotter.add_text(f"{title}: {name}", font_size=10, color="black")
            plotter.camera_position = [tuple(center + sign * dist * side), tuple(center), tuple(up)]
        plotter.screenshot(str(path))
        plotter.close()
    return Path(path)


@contextlib.contextmanager
def _quiet_vtk_stderr() -> Iterator[None]:
    """Without an X server VTK warns once on stderr, then renders through EGL: keep it quiet."""
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    try:
        yield
    finally:
        vtkLogger.SetStderrVerbosity(verbosity)


def _up_direction(surf: pv.DataSet, long_axis: np.ndarray | None) -> np.ndarray:
    if long_axis is not None:
        return np.asarray(long_axis, float) / np.linalg.norm(long_axis)
    pts = np.asarray(surf.points) - surf.center
    return np.linalg.svd(pts, full_matrices=False)[2][0]


def write_curves_csv(
    path: str | os.PathLike, curves: StrainCurves | Mapping[str, StrainCurves]
) -> Path:
    """Strain curves as a long table.

    Columns ``frame, time_s, segment, component, value`` (``segment`` is
    ``global``, ``mid`` or ``1`` .. ``17``; ``time_s`` is ``nan`` when the frame
    times are unknown; ``value`` is the dimensionless mean strain, ``nan`` for an
    empty segment).  With a mapping of method names a leading ``method``
    column is added.

    Parameters
    ----------
    path : path
        Output ``.csv``.
    curves : StrainCurves or mapping of str to StrainCurves

    Returns
    -------
    Path
    """
    named = curves if isinstance(curves, Mapping) else {None: curves}
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow((("method",) if None not in named else ()) + CSV_COLUMNS)
        for method, cur in named.items():
            lead = () if method is None else (method,)
            n_frames = cur.values.shape[1]
            times = cur.frame_times if cur.frame_times is not None else np.full(n_frames, np.nan)
            for s, label in enumerate(cur.labels):
                for f in range(n_frames):
                    for c, comp in enumerate(COMPONENTS):
                        v = cur.values[s, f, c]
                        w.writerow(lead + (f, repr(float(times[f])), label, comp, repr(float(v))))
    return Path(path)


def peak_summary(curves: StrainCurves) -> dict[str, dict[str, dict[str, float | int | None]]]:
    """Peaks per series and component, for :func:`write_summary`.

    Returns
    -------
    dict
        ``{series: {component: {"peak": value, "frame": int, "time_to_peak_s": s}}}``
        with ``None`` for unknown values.
    """
    ttp = curves.time_to_peak
    return {
        label: {
            comp: {
                "peak": _finite(curves.peak[s, c]),
                "frame": int(curves.peak_frame[s, c]) if curves.peak_frame[s, c] >= 0 else None,
                "time_to_peak_s": _finite(ttp[s, c]),
            }
            for c, comp in enumerate(COMPONENTS)
        }
        for s, label in enumerate(curves.labels)
    }


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, (float, np.floating)):
        return _finite(float(obj))
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_summary(path: str | os.PathLike, summary: Mapping[str, Any]) -> Path:
    """Write a summary as strict JSON.

    NumPy scalars and arrays become numbers and lists, NaN/inf become
    ``null``, paths become strings.

    Parameters
    ----------
    path : path
        Output ``.json``.
    summary : mapping
        E.g. ``{"parameters": ..., "peaks": peak_summary(curves), "timing_s": ...}``.

    Returns
    -------
    Path
    """
    text = json.dumps(_jsonable(summary), indent=2, allow_nan=False)
    Path(path).write_text(text + "\n")
    return Path(path)
