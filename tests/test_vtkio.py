"""Tests of sdm_logic.vtkio: VTK and pyvista read back grids and surfaces; .pvd; atomic output."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import pyvista as pv
import vtk
from test_strain import make_lv_model, twist
from vtk.util.numpy_support import vtk_to_numpy

from sdm_logic.errors import InputError, OutputError
from sdm_logic.folders import atomic_output_dir
from sdm_logic.strain import COMPONENTS, compute
from sdm_logic.vtkio import (
    frame_grid,
    interpolation_weights,
    surface_series,
    write_series,
)

NAMES = (
    "Displacement",
    *COMPONENTS,
    "AHASegment",
    "IsControl",
    "ObservedPosition",
    "OutlierMagnitude",
)


@pytest.fixture(scope="module")
def motion():
    m = make_lv_model(0.6)
    X = m.points
    pos = np.stack([twist(X, m.apex, m.long_axis, k) for k in (0.0, 0.03, 0.06)])
    pos[2] += 0.02 * (X - m.base_center)  # add a dilation so the frames differ in volume
    return m, pos, compute(m, pos)


def _grids(m, pos, s, rng):
    times = np.array([0.0, 0.012, 0.024])
    mc = len(m.control_idx)
    grids, obs = [], []
    for f in range(len(pos)):
        o = pos[f, m.control_idx] + rng.normal(0, 0.01, (mc, 3))
        o[::5] = np.nan  # unobserved in this frame
        obs.append(o)
        grids.append(
            frame_grid(
                m, pos[f], s, f, observed=o, outlier_magnitude=np.abs(o[:, 0]), time=times[f]
            )
        )
    return grids, obs, times


def test_frame_grid_arrays_round_trip_through_vtk_and_pyvista(motion, tmp_path, rng):
    m, pos, s = motion
    grids, obs, times = _grids(m, pos, s, rng)
    pvd = write_series(tmp_path, grids, times, name="lv")
    ctrl = m.control_idx
    for f in range(len(pos)):
        path = tmp_path / f"lv_{f:03d}.vtu"
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.Update()
        out = reader.GetOutput()
        assert out.GetNumberOfCells() == len(m.cells)
        assert out.GetCellType(0) == vtk.VTK_TETRA
        pd = out.GetPointData()
        for name in NAMES:
            assert pd.GetArray(name) is not None, name
        pts = vtk_to_numpy(out.GetPoints().GetData())
        disp = vtk_to_numpy(pd.GetArray("Displacement"))
        assert np.allclose(disp, pts - m.points, atol=1e-12)  # acceptance 4
        assert np.allclose(pts, pos[f])
        assert out.GetFieldData().GetAbstractArray("SPACE").GetValue(0) == "LPS"
        assert vtk_to_numpy(out.GetFieldData().GetArray("TimeValue"))[0] == times[f]
        g = pv.read(path)
        for c, name in enumerate(COMPONENTS):
            assert np.allclose(g.point_data[name], s.values[f, :, c])
        assert np.array_equal(g.point_data["AHASegment"], s.segments)
        is_ctrl = g.point_data["IsControl"].astype(bool)
        assert np.flatnonzero(is_ctrl).tolist() == sorted(ctrl.tolist())
        op = g.point_data["ObservedPosition"]
        assert np.isnan(op[~is_ctrl]).all()
        assert np.allclose(op[ctrl], obs[f], equal_nan=True)
        om = g.point_data["OutlierMagnitude"]
        assert (om[~is_ctrl] == 0).all()
        assert np.allclose(om[ctrl], np.abs(obs[f][:, 0]), equal_nan=True)
        assert list(g.field_data["SPACE"]) == ["LPS"]
    sets = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert [d.get("file") for d in sets] == [f"lv_{f:03d}.vtu" for f in range(3)]
    assert np.allclose([float(d.get("timestep")) for d in sets], times)
    assert all((tmp_path / d.get("file")).is_file() for d in sets)


def test_pvd_opens_with_pyvista_reader(motion, tmp_path, rng):
    m, pos, s = motion
    grids, _, times = _grids(m, pos, s, rng)
    pvd = write_series(tmp_path, grids, times)
    reader = pv.get_reader(pvd)
    assert np.allclose(reader.time_values, times)
    reader.set_active_time_value(times[2])
    block = reader.read()
    assert np.allclose(block[0].points, pos[2])


def test_surfaces_follow_model_and_carry_strain(motion, tmp_path):
    m, pos, s = motion
    times = np.array([0.0, 0.01, 0.02])
    series = surface_series(m.epi, m, pos, s, frame_times=times)
    assert len(series) == 3 and series[0].n_points == m.epi.n_points
    # frame 0: no displacement; every frame: moved by the interpolated displacement
    assert np.allclose(series[0].points, m.epi.points)
    moved = series[1].points - m.epi.points
    assert np.allclose(moved, series[1].point_data["Displacement"])
    exact = twist(np.asarray(m.epi.points), m.apex, m.long_axis, 0.03) - m.epi.points
    err = np.linalg.norm(moved - exact, axis=1)
    scale = np.linalg.norm(exact, axis=1).max()
    assert np.median(err) < 0.05 * scale, (np.median(err), scale)  # smooth: follows the motion
    for name in (*COMPONENTS, "AHASegment"):
        assert name in series[2].point_data
    vals = series[2].point_data["Ecc"]
    assert s.values[2, :, 1].min() - 1e-12 <= vals.min() <= vals.max() <= s.values[2, :, 1].max()
    pvd = write_series(tmp_path, series, times, name="epi")
    assert (tmp_path / "epi_001.vtp").is_file() and pvd.name == "epi.pvd"
    back = pv.read(tmp_path / "epi_002.vtp")
    assert np.allclose(back.point_data["Ecc"], vals)
    assert list(back.field_data["SPACE"]) == ["LPS"]


def test_interpolation_is_linear_inside_cells_and_convex(motion, rng):
    m = motion[0]
    corners = m.points[m.cells[:40]]
    bary = rng.dirichlet(np.ones(4), 40)
    inside = np.einsum("pk,pkc->pc", bary, corners)
    outside = m.epi.points[::10] + 0.3 * (m.epi.points[::10] - m.base_center)  # beyond the wall
    idx, w = interpolation_weights(m.points, m.cells, np.concatenate([inside, outside]))
    assert np.allclose(w.sum(axis=1), 1) and (w[40:] >= 0).all() and (w[:40] > -1e-3).all()
    A, b = np.array([[0.3, -1.2, 0.5], [2.0, 0.1, -0.4]]), np.array([1.0, -2.0])
    field = m.points @ A.T + b  # a linear field is reproduced exactly inside the cells
    got = np.einsum("pk,pkc->pc", w[:40], field[idx[:40]])
    assert np.abs(got - (inside @ A.T + b)).max() < 1e-10
    # outside: the closest point of the mesh, which lies within the model's bounds
    out_pts = np.einsum("pk,pkc->pc", w[40:], m.points[idx[40:]])
    assert np.all(out_pts >= m.points.min(0) - 1e-9) and np.all(out_pts <= m.points.max(0) + 1e-9)


def test_affine_motion_moves_surface_vertices_inside_cells_exactly(motion):
    m = motion[0]
    A = np.array([[1.05, 0.1, -0.04], [-0.07, 0.88, 0.12], [0.03, 0.05, 1.1]])
    pos = np.stack([m.points, m.points @ A.T + [0.2, 0.0, -0.1]])
    endo = surface_series(m.endo, m, pos)[1]
    cell = pv.UnstructuredGrid({vtk.VTK_TETRA: m.cells}, m.points)
    inside = cell.find_containing_cell(m.endo.points) >= 0
    exact = np.asarray(m.endo.points) @ A.T + [0.2, 0.0, -0.1]
    assert inside.mean() > 0.2, inside.mean()
    assert np.abs(endo.points[inside] - exact[inside]).max() < 1e-9


def test_frame_grid_bad_inputs(motion):
    m, pos, s = motion
    with pytest.raises(InputError, match="positions_f"):
        frame_grid(m, pos[0, :-1], s, 0)
    with pytest.raises(InputError, match="observed"):
        frame_grid(m, pos[0], s, 0, observed=np.zeros((3, 3)))
    with pytest.raises(InputError, match="frame_times"):
        write_series(".", [frame_grid(m, pos[0])], np.zeros(2))
    with pytest.raises(InputError, match="MeshlessModel"):
        surface_series(m.epi, m.points, pos)


# --- atomic output ----------------------------------------------------------------------


def test_atomic_dir_renames_at_the_end(tmp_path):
    dest = tmp_path / "new" / "run"
    with atomic_output_dir(dest) as tmp:
        (tmp / "a.txt").write_text("x")
        assert not dest.exists() and tmp.parent == dest.parent
    assert (dest / "a.txt").read_text() == "x"
    assert sorted(p.name for p in dest.parent.iterdir()) == ["run"]


def test_atomic_dir_failure_leaves_nothing(tmp_path):
    dest = tmp_path / "new" / "run"
    with pytest.raises(RuntimeError), atomic_output_dir(dest) as tmp:
        (tmp / "half.vtu").write_text("partial")
        raise RuntimeError("solver failed")
    assert list(tmp_path.iterdir()) == []  # nor the parent it created


def test_atomic_dir_refuses_non_empty_without_force(tmp_path):
    dest = tmp_path / "run"
    dest.mkdir()
    (dest / "old.txt").write_text("keep")
    with pytest.raises(OutputError, match="not empty.*--force"), atomic_output_dir(dest):
        pass
    assert (dest / "old.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    with pytest.raises(KeyboardInterrupt), atomic_output_dir(dest, force=True) as tmp:
        (tmp / "new.txt").write_text("x")
        raise KeyboardInterrupt
    assert [p.name for p in dest.iterdir()] == ["old.txt"]
    with atomic_output_dir(dest, force=True) as tmp:
        (tmp / "new.txt").write_text("x")
    assert [p.name for p in dest.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_atomic_dir_empty_dest_and_file_dest(tmp_path):
    (tmp_path / "empty").mkdir()
    with atomic_output_dir(tmp_path / "empty") as tmp:
        (tmp / "f").write_text("1")
    assert (tmp_path / "empty" / "f").is_file()
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="is a file"), atomic_output_dir(tmp_path / "file"):
        pass
