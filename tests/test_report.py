"""Tests of sdm_logic.report: PNG files, bullseye layout, CSV round trip, summary JSON."""

from __future__ import annotations

import csv
import json
import struct

import numpy as np
import pytest
from test_strain import APEX, AXIS, BASE, INSERTION, make_lv_model, twist

from sdm_logic.errors import InputError
from sdm_logic.report import (
    CSV_COLUMNS,
    _bullseye_wedges,
    end_systolic_frame,
    peak_summary,
    plot_bullseye,
    plot_strain_curves,
    render_strain,
    write_curves_csv,
    write_summary,
)
from sdm_logic.strain import COMPONENTS, aha_segments, compute, curves
from sdm_logic.vtkio import frame_grid


def png_size(path) -> tuple[int, int]:
    """Width and height of a PNG, checking its signature and IHDR chunk."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR", path
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def analysis():
    m = make_lv_model(0.6)
    X = m.points
    t = np.linspace(0, 0.12, 7)
    ph = np.sin(np.pi * t / t[-1]) ** 2
    c = m.base_center
    pos = np.stack([twist(c + (X - c) * (1 - 0.1 * p), m.apex, m.long_axis, 0.04 * p) for p in ph])
    s = compute(m, pos)
    return m, pos, s, curves(s, frame_times=t)


def test_strain_curve_and_bullseye_pngs(analysis, tmp_path):
    m, pos, s, c = analysis
    half = curves(compute(m, 0.5 * (pos + m.points)), frame_times=c.frame_times)
    p = plot_strain_curves(
        tmp_path / "strain_curves.png",
        {"l1l2": c, "ldm": half},
        truth=c,
        components=("Err", "Ecc", "Ell", "Ecl"),
    )
    w, h = png_size(p)
    assert 600 <= w <= 2000 and 600 <= h <= 2000, (w, h)
    b = plot_bullseye(tmp_path / "bullseye.png", c)
    w, h = png_size(b)
    assert 700 <= w <= 2000 and 300 <= h <= 1200, (w, h)
    with pytest.raises(InputError, match="component"):
        plot_bullseye(tmp_path / "x.png", c, components=("Exx",))
    with pytest.raises(InputError, match="methods"):
        plot_strain_curves(tmp_path / "x.png", {})


def test_render_es_png(analysis, tmp_path):
    m, pos, s, c = analysis
    es = end_systolic_frame(c)
    assert es == 3  # peak of the contraction phase sin^2 over 7 frames
    grid = frame_grid(m, pos[es], s, es)
    p = render_strain(tmp_path / "render_es.png", grid, long_axis=m.long_axis)
    assert png_size(p) == (1100, 550)
    assert p.stat().st_size > 10_000  # an actual picture, not a blank frame
    with pytest.raises(InputError, match="point array"):
        render_strain(tmp_path / "x.png", frame_grid(m, pos[es]))


def test_bullseye_layout_matches_segment_definition():
    """The wedge drawn for each segment lies where aha_segments puts that segment.

    Bullseye angle phi (counter-clockwise, 0 = right) relates to the sector angle
    theta (from the anterior RV insertion toward the septum) by phi = 120 + theta.
    """
    e0 = INSERTION - APEX
    e0 = e0 - (e0 @ AXIS) * AXIS
    e0 /= np.linalg.norm(e0)
    e1 = np.cross(-AXIS, e0)
    heights = {3.0: -1.0, 2.0: -4.0, 1.0: -7.0}  # basal, mid, apical ring (inner radius) -> z
    for seg, r0, center, _ in _bullseye_wedges():
        if seg == 17:
            continue
        th = np.deg2rad(center - 120.0)
        p = 3.0 * (np.cos(th) * e0 + np.sin(th) * e1) + heights[r0] * AXIS
        assert aha_segments(p[None], APEX, BASE, AXIS, rv_insertion=INSERTION)[0] == seg


def test_curves_csv_round_trip(analysis, tmp_path):
    _, _, _, c = analysis
    path = write_curves_csv(tmp_path / "strain_curves.csv", c)
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    n_frames = c.values.shape[1]
    assert len(rows) == len(c.labels) * n_frames * 6
    for r in rows:
        s, f, k = c.labels.index(r["segment"]), int(r["frame"]), COMPONENTS.index(r["component"])
        assert float(r["time_s"]) == c.frame_times[f]
        v = float(r["value"])
        assert v == c.values[s, f, k] or (np.isnan(v) and np.isnan(c.values[s, f, k]))
    both = write_curves_csv(tmp_path / "two.csv", {"l1l2": c, "ldm": c})
    with open(both, newline="") as fh:
        rows2 = list(csv.DictReader(fh))
    assert tuple(rows2[0]) == ("method", *CSV_COLUMNS) and len(rows2) == 2 * len(rows)
    assert {r["method"] for r in rows2} == {"l1l2", "ldm"}


def test_summary_json_strict_and_peaks(analysis, tmp_path):
    _, _, _, c = analysis
    peaks = peak_summary(c)
    g = peaks["global"]["Ecc"]
    assert g["peak"] == pytest.approx(c.peak[0, 1]) and g["frame"] == 3
    assert g["time_to_peak_s"] == pytest.approx(c.frame_times[3] - c.frame_times[0])
    summary = {
        "parameters": {"method": "l1l2", "lam": np.float64(1.0)},
        "peaks": peaks,
        "n_gross_errors": np.int64(12),
        "bad": float("nan"),
        "arr": np.arange(3),
        "out": tmp_path,
    }
    path = write_summary(tmp_path / "summary.json", summary)
    text = path.read_text()
    assert "NaN" not in text
    back = json.loads(text)
    assert back["bad"] is None and back["arr"] == [0, 1, 2] and back["n_gross_errors"] == 12
    assert back["peaks"]["mid"]["Err"]["peak"] == pytest.approx(c.peak[1, 0])
    assert back["out"] == str(tmp_path)


def test_questionable_frames_are_shaded(analysis, tmp_path):
    from matplotlib.figure import Figure

    from sdm_logic.report import _shade_frames

    ax = Figure().subplots()
    x = np.array([0.0, 10.0, 20.0, 40.0])
    _shade_frames(ax, x, [0, 3, 3])
    spans = [(p.get_x(), p.get_x() + p.get_width()) for p in ax.patches]
    assert spans == [(-5.0, 5.0), (30.0, 50.0)]
    assert [p.get_label() for p in ax.patches][0] == "questionable frames"
    c = analysis[3]
    p = plot_strain_curves(tmp_path / "q.png", {"l1l2": c}, questionable=[2, 3])
    assert png_size(p)[0] > 0
    with pytest.raises(InputError, match="questionable frames"):
        plot_strain_curves(tmp_path / "x.png", {"l1l2": c}, questionable=[7])
