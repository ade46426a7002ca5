"""Strain curves and peak strains -> MRML table, plot series and plot chart nodes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkStringArray

from sdm_logic.errors import InputError

from .outputs import STRAIN_COMPONENTS, put_in_folder

__all__ = [
    "TIME_COLUMN",
    "curve_rows",
    "curve_column",
    "curves_table",
    "peaks_table",
    "TABLE_ROLE",
    "strain_chart",
    "chart_series",
    "select_chart_component",
]

TIME_COLUMN = "time_s"
"""Name of the time column (s) of the curves table."""

_SEGMENT_ORDER = ["global", "mid"] + [str(k) for k in range(1, 18)]


def curve_column(segment: str, component: str) -> str:
    """Column name of one curve, e.g. ``"global Ecc"`` or ``"7 Err"``."""
    return f"{segment} {component}"


def curve_rows(curves) -> tuple[dict, list[dict]]:
    """Plain curves and peak rows from ``sdm_logic``'s ``StrainCurves``.

    Parameters
    ----------
    curves : StrainCurves
        ``labels`` (S,), ``values`` (S, F, 6), ``counts`` (S,), ``peak`` (S, 6),
        ``time_to_peak`` (S, 6) s and ``frame_times`` (F,) s; components in
        ``Err Ecc Ell Erc Erl Ecl`` order.

    Returns
    -------
    curves : dict
        ``"time_s"`` -> (F,) and ``(segment, component)`` -> (F,), for :func:`curves_table`.
    rows : list of dict
        ``segment, component, peak, time_to_peak_s, points`` per series and
        component, for :func:`peaks_table`.
    """
    if curves.frame_times is None:
        raise InputError("the strain curves carry no frame times; analyze with frame times set")
    table = {TIME_COLUMN: np.asarray(curves.frame_times, float)}
    rows = []
    time_to_peak = curves.time_to_peak
    for s, segment in enumerate(curves.labels):
        for c, component in enumerate(STRAIN_COMPONENTS):
            table[(segment, component)] = curves.values[s, :, c]
            rows.append({"segment": segment, "component": component,
                         "peak": float(curves.peak[s, c]),
                         "time_to_peak_s": float(time_to_peak[s, c]),
                         "points": int(curves.counts[s])})
    return table, rows


def _curve_keys(curves: Mapping) -> list[tuple[str, str]]:
    keys = [k for k in curves if k != TIME_COLUMN]
    bad = [k for k in keys if not (isinstance(k, tuple) and len(k) == 2)]
    if bad:
        raise InputError(f"curve keys must be (segment, component) tuples, got {bad[:3]}")
    rank = {s: r for r, s in enumerate(_SEGMENT_ORDER)}
    order = {c: r for r, c in enumerate(STRAIN_COMPONENTS)}

    def key(k):
        return (rank.get(str(k[0]), len(rank)), str(k[0]), order.get(str(k[1]), len(order)),
                str(k[1]))

    return sorted(keys, key=key)


def _column(column, name: str, values, cast):
    """``column`` (an empty vtkDoubleArray or vtkStringArray) named and filled with ``values``."""
    column.SetName(name)
    column.SetNumberOfValues(len(values))
    for k, v in enumerate(values):
        column.SetValue(k, cast(v))
    return column


def _double_column(name: str, values: np.ndarray) -> vtkDoubleArray:
    return _column(vtkDoubleArray(), name, values, float)


def _string_column(name: str, values: Sequence[str]) -> vtkStringArray:
    return _column(vtkStringArray(), name, values, str)


def curves_table(scene, curves: Mapping, *, name: str):
    """Table of strain curves: a time column then one column per (segment, component).

    Parameters
    ----------
    scene : vtkMRMLScene
    curves : mapping
        ``curves["time_s"]`` ndarray of shape (F,), s, and
        ``curves[(segment, component)]`` ndarray of shape (F,) (dimensionless
        mean strain), segments ``"global"``, ``"mid"``, ``"1"``..``"17"``.
    name : str
        Node name.

    Returns
    -------
    vtkMRMLTableNode
        Columns ``time_s`` then ``"<segment> <component>"`` (global first, then
        mid, then AHA segments 1..17).
    """
    if TIME_COLUMN not in curves:
        raise InputError(f"curves need a '{TIME_COLUMN}' entry (frame times, s)")
    time = np.asarray(curves[TIME_COLUMN], float).ravel()
    node = scene.AddNewNodeByClass("vtkMRMLTableNode", name)
    table = node.GetTable()
    table.AddColumn(_double_column(TIME_COLUMN, time))
    for segment, component in _curve_keys(curves):
        values = np.asarray(curves[(segment, component)], float).ravel()
        if values.shape != time.shape:
            raise InputError(
                f"curve ({segment!r}, {component!r}) has {values.size} values for "
                f"{time.size} frame times"
            )
        table.AddColumn(_double_column(curve_column(str(segment), str(component)), values))
    node.SetColumnUnitLabel(TIME_COLUMN, "s")
    node.Modified()
    return node


def peaks_table(scene, rows: Sequence[Mapping], *, name: str):
    """Table of peak strains: one row per (segment, component).

    Parameters
    ----------
    rows : sequence of mapping
        Each ``{"segment", "component", "peak", "time_to_peak_s", "points"}``;
        peak is dimensionless strain (NaN for an empty segment), time to peak in
        s after end-diastole, points the number of model points averaged.

    Returns
    -------
    vtkMRMLTableNode
        Columns ``segment``, ``component`` (text), ``peak``, ``time_to_peak_s``, ``points``.
    """
    needed = ("segment", "component", "peak", "time_to_peak_s", "points")
    for k, row in enumerate(rows):
        missing = [key for key in needed if key not in row]
        if missing:
            raise InputError(f"peak row {k} lacks {missing}; rows need {needed}")
    node = scene.AddNewNodeByClass("vtkMRMLTableNode", name)
    table = node.GetTable()
    table.AddColumn(_string_column("segment", [str(r["segment"]) for r in rows]))
    table.AddColumn(_string_column("component", [str(r["component"]) for r in rows]))
    table.AddColumn(_double_column("peak", np.array([r["peak"] for r in rows], float)))
    table.AddColumn(_double_column(
        "time_to_peak_s", np.array([r["time_to_peak_s"] for r in rows], float)))
    table.AddColumn(_double_column("points", np.array([r["points"] for r in rows], float)))
    node.SetColumnUnitLabel("time_to_peak_s", "s")
    node.Modified()
    return node


def _segment_color(segment: str) -> tuple[float, float, float]:
    if segment == "global":
        return (0.0, 0.0, 0.0)
    if segment == "mid":
        return (0.45, 0.45, 0.45)
    hue = (int(segment) - 1) / 17.0
    return tuple(float(c) for c in _hsv_to_rgb(hue, 0.75, 0.85))


def _hsv_to_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


TABLE_ROLE = "sdmTable"
"""Node reference role from a strain chart to its curves table."""


def strain_chart(scene, table, *, name: str, component: str = "Ecc"):
    """Plot chart of the curves table, showing the curves of one strain component.

    Only the shown curves have plot series nodes (x = time, y = strain; global
    in black, wider): :func:`select_chart_component` replaces them.

    Returns
    -------
    vtkMRMLPlotChartNode
        Referencing ``table`` under the role :data:`TABLE_ROLE`.
    """
    chart = scene.AddNewNodeByClass("vtkMRMLPlotChartNode", name)
    chart.SetXAxisTitle("time (s)")
    chart.SetNodeReferenceID(TABLE_ROLE, table.GetID())
    select_chart_component(scene, chart, component)
    return chart


def _series(scene, table, name: str, column: str):
    """A line plot series of ``column`` against time, colored by its segment."""
    segment = column.split(" ", 1)[0]
    series = scene.AddNewNodeByClass("vtkMRMLPlotSeriesNode", name)
    series.SetAndObserveTableNodeID(table.GetID())
    series.SetXColumnName(TIME_COLUMN)
    series.SetYColumnName(column)
    series.SetPlotType(series.PlotTypeScatter)
    series.SetMarkerStyle(series.MarkerStyleNone)
    series.SetLineWidth(4 if segment == "global" else 2)
    series.SetColor(*_segment_color(segment))
    return series


def chart_series(chart) -> list:
    """The plot series nodes ``chart`` shows, in order."""
    return [chart.GetNthPlotSeriesNode(k) for k in range(chart.GetNumberOfPlotSeriesNodes())]


def select_chart_component(scene, chart, component: str) -> None:
    """Show in ``chart`` the curves of one strain component only, in table column order.

    The chart's previous series nodes are removed from the scene and new ones
    made, so the scene holds only the series shown.
    """
    table = chart.GetNodeReference(TABLE_ROLE)
    if table is None:
        raise InputError(f"chart '{chart.GetName()}' was not made by strain_chart (no table)")
    vtk_table = table.GetTable()
    columns = [vtk_table.GetColumnName(k) for k in range(vtk_table.GetNumberOfColumns())]
    chosen = [c for c in columns if c != TIME_COLUMN and c.split(" ", 1)[1] == component]
    if not chosen:
        raise InputError(f"chart '{chart.GetName()}' has no curves of component '{component}'")
    old = [s for s in chart_series(chart) if s is not None]
    chart.RemoveAllPlotSeriesNodeIDs()
    hierarchy = scene.GetSubjectHierarchyNode()
    for series in old:
        item = hierarchy.GetItemByDataNode(series)
        if item:
            hierarchy.RemoveItem(item, False, False)
        scene.RemoveNode(series)
    item = hierarchy.GetItemByDataNode(chart)
    folder = hierarchy.GetItemParent(item) if item else 0
    for column in chosen:
        series = _series(scene, table, f"{chart.GetName()} {column}", column)
        chart.AddAndObservePlotSeriesNodeID(series.GetID())
        if folder:  # next to the chart, in its analysis folder
            put_in_folder(scene, folder, series)
    chart.SetTitle(f"{component} strain")
    chart.SetYAxisTitle(f"{component} (Green-Lagrange)")
