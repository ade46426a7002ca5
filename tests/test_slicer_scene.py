"""SDMLib against real MRML classes (the ``slicer-core`` wheel).

Skipped where ``slicer-core`` is not installed; CI runs it in its own venv
(``slicer-core`` pins its own VTK).  Geometry is checked against Slicer's own
readers and writers, not only against our inverse functions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

slicer = pytest.importorskip("slicer")
if not hasattr(slicer, "vtkMRMLScene"):
    pytest.skip("the 'slicer' module found is not slicer-core's MRML", allow_module_level=True)

from vtkmodules.util import numpy_support  # noqa: E402
from vtkmodules.vtkCommonMath import vtkMatrix4x4  # noqa: E402

from sdm_logic.errors import GeometryError, InputError, ParameterError  # noqa: E402
from sdm_logic.imageio import CinePlane, CineStudy, PlaneGeometry, write_labels  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "SDMExtension" / "SDM"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import SDMLib  # noqa: E402
from slicer_synthetic import COMPONENTS, SyntheticResult  # noqa: E402

RAS = np.array([-1.0, -1.0, 1.0])


def _rotation(rng, handedness: float = 1.0) -> np.ndarray:
    """Random orthonormal matrix with determinant ``handedness`` (+1 or -1)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    q[:, 2] *= np.sign(np.linalg.det(q)) * handedness
    return q


@pytest.fixture(params=[1.0, -1.0], ids=["right-handed", "left-handed"])
def study(rng, request) -> CineStudy:
    """Oblique 3-slice SA stack and one LA plane, 5 frames, labels and an RV point."""
    frames, rows, cols = 5, 12, 16
    direction = _rotation(rng, request.param)
    sa = []
    for k in range(3):
        geo = PlaneGeometry(np.array([12.0, -40.0, 7.5]) + k * 1.5 * direction[:, 2],
                            direction, np.array([0.25, 0.3]), 1.5)
        labels = rng.integers(0, 4, size=(rows, cols))
        sa.append(CinePlane(rng.random((frames, rows, cols)), geo, labels, "SA", f"SA{k}"))
    la_dir = _rotation(rng)
    la = CinePlane(rng.random((frames, 10, 14)), PlaneGeometry([3.0, 4.0, -5.0], la_dir,
                   [0.3, 0.3], 1.0), rng.integers(0, 4, size=(10, 14)), "LA", "LA1")
    return CineStudy(sa + [la], np.arange(frames) * 0.0125, np.array([20.0, -35.0, 10.0]))


@pytest.fixture
def scene():
    scene = slicer.vtkMRMLScene()
    logic = slicer.vtkSlicerSequencesLogic()
    logic.SetMRMLScene(scene)  # registers the sequence browser node class
    scene.sequences_logic = logic
    return scene


def _to_scene(scene, study):
    sa, la = study.sa_planes, study.la_planes
    cine = SDMLib.sequence_from_planes(scene, sa, study.frame_times, name="SA cine")
    labels = SDMLib.labelmap_from_planes(scene, sa, name="SA labels")
    la_cine = SDMLib.sequence_from_planes(scene, la, study.frame_times, name="LA cine")
    la_labels = SDMLib.labelmap_from_planes(scene, la, name="LA labels")
    return cine, labels, la_cine, la_labels


def test_volume_node_geometry_is_ras(scene, study):
    cine, *_ = _to_scene(scene, study)
    node = cine.GetNthDataNode(0)
    matrix = vtkMatrix4x4()
    node.GetIJKToRASMatrix(matrix)
    for i, j, k in [(0, 0, 0), (15, 0, 2), (3, 11, 1)]:
        ras = np.array(matrix.MultiplyPoint((i, j, k, 1.0))[:3])
        lps = study.planes[k].geometry.index_to_physical(np.array([i, j]))
        np.testing.assert_allclose(ras, RAS * lps, atol=1e-9)
    assert node.GetImageData().GetDimensions() == (16, 12, 3)


def test_round_trip_sequence_to_study(scene, study):
    cine, labels, la_cine, la_labels = _to_scene(scene, study)
    markups = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "RV")
    markups.AddControlPoint(*(RAS * study.rv_insertion))
    back = SDMLib.study_from_nodes(scene, cine, labels, long_axis=[(la_cine, la_labels)],
                                   rv_insertion=markups)
    np.testing.assert_allclose(back.frame_times, study.frame_times, rtol=1e-12)
    np.testing.assert_allclose(back.rv_insertion, study.rv_insertion, atol=1e-9)
    assert [p.kind for p in back.planes] == ["SA", "SA", "SA", "LA"]
    for got, want in zip(back.planes, study.planes, strict=True):
        np.testing.assert_array_equal(got.images, want.images)
        np.testing.assert_array_equal(got.labels, want.labels)
        np.testing.assert_allclose(got.geometry.origin, want.geometry.origin, atol=1e-9)
        np.testing.assert_allclose(got.geometry.direction, want.geometry.direction, atol=1e-12)
        np.testing.assert_allclose(got.geometry.spacing, want.geometry.spacing, rtol=1e-12)
    assert scene.GetNodesByClass("vtkMRMLLabelMapVolumeNode").GetNumberOfItems() == 2


def test_labels_read_by_slicer_match_cine_grid(scene, study, tmp_path):
    """A label file written by sdm_logic (LPS) and read by Slicer's reader lies on the cine."""
    cine, *_ = _to_scene(scene, study)
    write_labels(tmp_path / "labels.nii.gz", study.sa_planes)
    node = scene.AddNewNodeByClass("vtkMRMLLabelMapVolumeNode", "from file")
    storage = scene.AddNewNodeByClass("vtkMRMLVolumeArchetypeStorageNode")
    storage.SetFileName(str(tmp_path / "labels.nii.gz"))
    assert storage.ReadData(node)
    grid = SDMLib.volume_grid(cine.GetNthDataNode(0))
    labels = SDMLib.labels_from_labelmap(node, grid)
    np.testing.assert_array_equal(labels, np.stack([p.labels for p in study.sa_planes]))
    # Slicer reverses the slice axis of a left-handed file; the planes are the same set
    planes = study.sa_planes
    if np.linalg.det(planes[0].geometry.direction) < 0:
        planes = planes[::-1]
    for got, want in zip(SDMLib.volume_grid(node).planes(), planes, strict=True):
        np.testing.assert_allclose(got.origin, want.geometry.origin, atol=1e-4)
        np.testing.assert_allclose(np.abs(got.normal), np.abs(want.geometry.normal), atol=1e-6)


def test_parent_transform_moves_the_cine(scene, study):
    cine, labels, *_ = _to_scene(scene, study)
    browser = SDMLib.synchronize(scene, cine, [], sequences_logic=scene.sequences_logic)
    shift = scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")
    m = vtkMatrix4x4()
    m.SetElement(0, 3, 5.0)  # +5 mm towards R = -5 mm in L
    shift.SetMatrixTransformToParent(m)
    browser.GetProxyNode(cine).SetAndObserveTransformNodeID(shift.GetID())
    labels.SetAndObserveTransformNodeID(shift.GetID())
    back = SDMLib.study_from_nodes(scene, cine, labels)
    np.testing.assert_allclose(back.planes[0].geometry.origin,
                               study.planes[0].geometry.origin + [-5.0, 0, 0], atol=1e-9)


def test_labels_on_another_grid_are_rejected(scene, study):
    cine, labels, *_ = _to_scene(scene, study)
    labels.SetOrigin(*(np.array(labels.GetOrigin()) + [0.1, 0.0, 0.0]))
    with pytest.raises(GeometryError, match="resample"):
        SDMLib.study_from_nodes(scene, cine, labels)


def test_frame_index_needs_an_interval(scene, study):
    cine, labels, *_ = _to_scene(scene, study)
    cine.SetIndexName("frame")
    cine.SetIndexUnit("")
    with pytest.raises(ParameterError, match="frame interval"):
        SDMLib.study_from_nodes(scene, cine, labels)
    back = SDMLib.study_from_nodes(scene, cine, labels, frame_interval=0.02)
    np.testing.assert_allclose(back.frame_times, np.arange(5) * 0.02)
    cine.SetIndexUnit("ms")
    np.testing.assert_allclose(SDMLib.sequence_frame_times(cine), study.frame_times / 1000.0)


def test_segmentation_labels(scene, study):
    cine, labels, *_ = _to_scene(scene, study)
    seg = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "ED")
    logic = slicer.vtkSlicerSegmentationsModuleLogic
    assert logic.ImportLabelmapToSegmentationNode(labels, seg)
    segmentation = seg.GetSegmentation()
    names = {2: "LV myocardium", 3: "LV blood pool", 1: "RV"}
    for k in range(segmentation.GetNumberOfSegments()):
        segment = segmentation.GetNthSegment(k)
        segment.SetName(names[int(segment.GetName().split("_")[-1])])
    back = SDMLib.study_from_nodes(scene, cine, seg, export=logic.ExportSegmentsToLabelmapNode)
    for got, want in zip(back.planes, study.sa_planes, strict=True):
        expected = np.where(np.isin(want.labels, (2, 3)), want.labels, 0)
        np.testing.assert_array_equal(got.labels, expected)
    assert scene.GetFirstNodeByName("SDM temporary labels") is None
    segmentation.GetNthSegment(0).SetName("something")
    segmentation.GetNthSegment(1).SetName("else")
    segmentation.GetNthSegment(2).SetName("entirely")
    with pytest.raises(InputError, match="myocardium"):
        SDMLib.study_from_nodes(scene, cine, seg, export=logic.ExportSegmentsToLabelmapNode)


@pytest.fixture
def outputs(scene, study):
    result = SyntheticResult(n_frames=study.n_frames)
    cine, *_ = _to_scene(scene, study)
    out = SDMLib.add_result(scene, result, cine, name="SDM", sequences_logic=scene.sequences_logic)
    return result, cine, out


def _points(mesh) -> np.ndarray:
    return numpy_support.vtk_to_numpy(mesh.GetPoints().GetData())


def test_model_sequence_holds_ras_grids(outputs):
    result, cine, out = outputs
    seq = out.mesh_sequence
    assert seq.GetNumberOfDataNodes() == result.n_frames
    grids = result.frame_grids()
    for f in range(result.n_frames):
        assert seq.GetNthIndexValue(f) == cine.GetNthIndexValue(f)
        mesh = seq.GetNthDataNode(f).GetMesh()
        assert mesh.IsA("vtkUnstructuredGrid")
        assert mesh.GetNumberOfCells() == grids[f].n_cells
        np.testing.assert_allclose(_points(mesh), RAS * grids[f].points, atol=1e-12)
        pd = mesh.GetPointData()
        assert pd.GetScalars().GetName() == "Ecc"
        disp = numpy_support.vtk_to_numpy(pd.GetArray("Displacement"))
        np.testing.assert_allclose(disp, RAS * grids[f].point_data["Displacement"], atol=1e-12)
        for c in COMPONENTS:
            np.testing.assert_array_equal(numpy_support.vtk_to_numpy(pd.GetArray(c)),
                                          grids[f].point_data[c])
        np.testing.assert_array_equal(numpy_support.vtk_to_numpy(pd.GetArray("AHASegment")),
                                      result.segments)
        assert mesh.GetFieldData().GetAbstractArray("SPACE") is None
    endo, epi = result.surfaces()
    for seq, surfaces in ((out.endo_sequence, endo), (out.epi_sequence, epi)):
        assert seq.GetNumberOfDataNodes() == result.n_frames
        mesh = seq.GetNthDataNode(2).GetMesh()
        assert mesh.IsA("vtkPolyData") and mesh.GetNumberOfPolys() == surfaces[2].n_cells
        np.testing.assert_allclose(_points(mesh), RAS * surfaces[2].points)


def test_browser_plays_mesh_with_cine(outputs, scene):
    result, cine, out = outputs
    browser = out.browser
    assert SDMLib.find_browser(scene, cine) is browser
    for seq in (out.mesh_sequence, out.endo_sequence, out.epi_sequence):
        assert browser.IsSynchronizedSequenceNode(seq, True)
    browser.SetSelectedItemNumber(3)
    scene.sequences_logic.UpdateProxyNodesFromSequences(browser)
    np.testing.assert_allclose(_points(out.mesh.GetMesh()),
                               RAS * result.frame_grids()[3].points, atol=1e-12)
    shown = browser.GetProxyNode(cine).GetImageData().GetPointData().GetScalars()
    frame3 = cine.GetNthDataNode(3).GetImageData().GetPointData().GetScalars()
    np.testing.assert_array_equal(numpy_support.vtk_to_numpy(shown),
                                  numpy_support.vtk_to_numpy(frame3))


def test_display_uses_diverging_table(outputs):
    result, _, out = outputs
    display = out.mesh.GetDisplayNode()
    assert display.GetActiveScalarName() == "Ecc"
    assert display.GetScalarVisibility()
    assert display.GetColorNodeID() == out.color_table.GetID()
    half = max(np.abs(result.strain["Ecc"]).max(), 1e-9)
    lo, hi = display.GetScalarRange()
    assert lo == -hi and hi >= half and hi - half < 0.05 + 1e-12
    table = out.color_table
    n = table.GetNumberOfColors()
    rgb = np.array([table.GetLookupTable().GetTableValue(k)[:3] for k in range(n)])
    # vtkLookupTable stores 8-bit colors: equal up to half a quantisation step
    np.testing.assert_allclose(rgb, SDMLib.diverging_rgb(n), atol=0.5 / 255 + 1e-9)
    assert rgb[0, 2] > rgb[0, 0] and rgb[-1, 0] > rgb[-1, 2]  # blue low, red high
    SDMLib.show_component(out.mesh, out.mesh_sequence, table, "Err")
    assert display.GetActiveScalarName() == "Err"
    assert display.GetScalarRange()[1] >= np.abs(result.strain["Err"]).max()
    with pytest.raises(InputError, match="Exx"):
        SDMLib.show_component(out.mesh, out.mesh_sequence, table, "Exx")


def test_curves_chart_and_peaks(outputs, scene):
    result, _, out = outputs
    table = out.curves.GetTable()
    curves = result.curves
    assert table.GetNumberOfColumns() == 1 + 19 * 6
    assert table.GetColumnName(0) == "time_s" and table.GetColumnName(1) == "global Err"
    np.testing.assert_allclose(numpy_support.vtk_to_numpy(table.GetColumnByName("time_s")),
                               result.frame_times)
    for segment, c in [("global", 1), ("mid", 0), ("17", 2), ("4", 5)]:
        column = table.GetColumnByName(f"{segment} {COMPONENTS[c]}")
        np.testing.assert_allclose(numpy_support.vtk_to_numpy(column),
                                   curves.series(segment)[:, c])
    # independent check of one curve: mean over the points of AHA segment 4
    np.testing.assert_allclose(numpy_support.vtk_to_numpy(table.GetColumnByName("4 Ecc")),
                               result.strain["Ecc"][:, result.segments == 4].mean(axis=1))
    chart = out.chart
    assert chart.GetNumberOfPlotSeriesNodes() == 19
    first = chart.GetNthPlotSeriesNode(0)
    assert first.GetYColumnName() == "global Ecc" and first.GetXColumnName() == "time_s"
    assert first.GetTableNode() is out.curves
    assert [chart.GetNthPlotSeriesNode(k).GetYColumnName() for k in (1, 2, 19 - 1)] == \
        ["mid Ecc", "1 Ecc", "17 Ecc"]
    SDMLib.select_chart_component(scene, chart, "Ell")
    assert {chart.GetNthPlotSeriesNode(k).GetYColumnName().split()[1] for k in range(19)} == {"Ell"}
    peaks = out.peaks.GetTable()
    assert peaks.GetNumberOfRows() == 19 * 6
    for r in (0, 7, 40, 19 * 6 - 1):
        s, c = divmod(r, 6)
        assert peaks.GetValueByName(r, "segment").ToString() == curves.labels[s]
        assert peaks.GetValueByName(r, "component").ToString() == COMPONENTS[c]
        assert peaks.GetValueByName(r, "peak").ToDouble() == pytest.approx(curves.peak[s, c])
        assert peaks.GetValueByName(r, "time_to_peak_s").ToDouble() == pytest.approx(
            curves.time_to_peak[s, c])
        assert peaks.GetValueByName(r, "points").ToDouble() == curves.counts[s]
    # systole peaks at the middle frame of the synthetic cycle: min Ecc there
    r = 1  # global Ecc
    assert peaks.GetValueByName(r, "time_to_peak_s").ToDouble() == pytest.approx(
        result.frame_times[int(np.argmax(result.systole))])
    assert peaks.GetValueByName(r, "peak").ToDouble() < 0


def test_saved_model_is_lps_on_disk(outputs, scene, tmp_path):
    """Slicer's model storage node writes our RAS mesh back as the LPS grid we were given."""
    result, _, out = outputs
    import pyvista as pv

    model = scene.AddNewNodeByClass("vtkMRMLModelNode", "frame 2")
    model.SetAndObserveMesh(out.mesh_sequence.GetNthDataNode(2).GetMesh())
    storage = scene.AddNewNodeByClass("vtkMRMLModelStorageNode")
    storage.SetFileName(str(tmp_path / "frame2.vtu"))
    assert storage.WriteData(model)
    saved = pv.read(tmp_path / "frame2.vtu")
    want = result.frame_grids()[2]
    np.testing.assert_allclose(saved.points, want.points, atol=1e-9)
    np.testing.assert_allclose(saved.point_data["Displacement"], want.point_data["Displacement"],
                               atol=1e-9)
    # and a .vtu written by sdm_logic (field data SPACE=LPS) loads into the same RAS mesh
    want.save(tmp_path / "lps.vtu")
    loaded = scene.AddNewNodeByClass("vtkMRMLModelNode", "loaded")
    reader = scene.AddNewNodeByClass("vtkMRMLModelStorageNode")
    reader.SetFileName(str(tmp_path / "lps.vtu"))
    assert reader.ReadData(loaded)
    np.testing.assert_allclose(_points(loaded.GetMesh()),
                               _points(out.mesh_sequence.GetNthDataNode(2).GetMesh()), atol=1e-9)


def test_result_frame_count_must_match(scene, study):
    cine, *_ = _to_scene(scene, study)
    with pytest.raises(InputError, match="frames"):
        SDMLib.add_result(scene, SyntheticResult(n_frames=3), cine)


def test_select_component_updates_all_outputs(outputs, scene):
    result, _, out = outputs
    SDMLib.select_component(scene, out.mesh_sequence, "Ell")
    for proxy in (out.mesh, out.endo, out.epi):
        assert proxy.GetDisplayNode().GetActiveScalarName() == "Ell"
    assert out.mesh.GetDisplayNode().GetVisibility()
    assert not out.endo.GetDisplayNode().GetVisibility()
    assert out.chart.GetNthPlotSeriesNode(0).GetYColumnName() == "global Ell"
    half = out.mesh.GetDisplayNode().GetScalarRange()[1]
    assert half == SDMLib.symmetric_range(np.abs(result.strain["Ell"]).max())
    with pytest.raises(InputError, match="not an SDM mesh sequence"):
        SDMLib.select_component(scene, out.endo_sequence, "Ell")


@pytest.fixture(scope="module")
def phantom():
    """A small tagged phantom (few frames, coarse pixels): geometry checks only."""
    from sdm_logic.phantom import PhantomParameters, simulate

    params = PhantomParameters(n_frames=3, image_size=(64, 64), pixel_spacing=0.2,
                               supersampling=1, slice_samples=1, n_sa=3)
    return simulate(params, seed=0)


def test_phantom_round_trip_lands_in_the_myocardium(scene, phantom):
    """Phantom -> scene nodes -> study: the labeled voxels Slicer places in RAS are myocardium."""
    study = phantom.study
    cine = SDMLib.sequence_from_planes(scene, study.sa_planes, study.frame_times, name="SA")
    labels = SDMLib.labelmap_from_planes(scene, study.sa_planes, name="SA labels")
    la = [(SDMLib.sequence_from_planes(scene, [p], study.frame_times, name=p.name),
           SDMLib.labelmap_from_planes(scene, [p], name=f"{p.name} labels"))
          for p in study.la_planes]
    rv = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "RV")
    rv.AddControlPoint(*SDMLib.flip_points(study.rv_insertion))
    back = SDMLib.study_from_nodes(scene, cine, labels, long_axis=la, rv_insertion=rv)
    assert [p.kind for p in back.planes] == [p.kind for p in study.planes]
    np.testing.assert_allclose(back.rv_insertion, study.rv_insertion, atol=1e-9)
    for got, want in zip(back.planes, study.planes, strict=True):
        np.testing.assert_array_equal(got.images, want.images)
        np.testing.assert_array_equal(got.labels, want.labels)
        np.testing.assert_allclose(got.geometry.origin, want.geometry.origin, atol=1e-9)
        np.testing.assert_allclose(got.geometry.direction, want.geometry.direction, atol=1e-12)
    # independent of our inverse: Slicer's own IJK->RAS of the label map node, flipped to LPS
    matrix = vtkMatrix4x4()
    labels.GetIJKToRASMatrix(matrix)
    values = numpy_support.vtk_to_numpy(labels.GetImageData().GetPointData().GetScalars())
    k, j, i = np.nonzero(values.reshape(labels.GetImageData().GetDimensions()[::-1]) == 2)
    ras = np.array([matrix.MultiplyPoint((a, b, c, 1.0))[:3] for a, b, c in zip(i, j, k,
                                                                              strict=True)])
    inside = phantom.motion.inside_myocardium(SDMLib.flip_points(ras))
    assert inside.mean() > 0.9
    assert phantom.motion.inside_myocardium(ras).mean() < 0.5  # RAS taken for LPS misses it


def test_cancelled_analysis_raises(phantom):
    from sdm_logic.errors import CancelledError
    from sdm_logic.pipeline import analyze

    calls = []
    with pytest.raises(CancelledError):
        analyze(phantom.study, progress=lambda fraction, message: calls.append(message) or False)
    assert len(calls) == 1


def test_ambiguous_segments_and_empty_markups_are_refused(scene, study):
    cine, labels, *_ = _to_scene(scene, study)
    seg = scene.AddNewNodeByClass("vtkMRMLSegmentationNode", "ED")
    assert slicer.vtkSlicerSegmentationsModuleLogic.ImportLabelmapToSegmentationNode(labels, seg)
    segmentation = seg.GetSegmentation()
    for k, name in enumerate(("myocardium", "blood pool", "myocardium copy")):
        segmentation.GetNthSegment(k).SetName(name)
    with pytest.raises(InputError, match="keep one"):
        SDMLib.find_segments(seg)
    segmentation.GetNthSegment(2).SetName("RV")
    ids = SDMLib.find_segments(seg)
    assert segmentation.GetSegment(ids["myocardium"]).GetName() == "myocardium"
    assert segmentation.GetSegment(ids["blood_pool"]).GetName() == "blood pool"
    empty = scene.AddNewNodeByClass("vtkMRMLMarkupsFiducialNode", "RV")
    with pytest.raises(InputError, match="place the anterior RV insertion point"):
        SDMLib.study_from_nodes(scene, cine, labels, rv_insertion=empty)


def test_mesh_conversion_rotates_vectors_and_tensors(rng):
    """LPS -> RAS is the rotation S = diag(-1, -1, 1): x -> S x, v -> S v, T -> S T S."""
    import pyvista as pv

    points = rng.normal(size=(5, 3))
    mesh = pv.PolyData(points)
    mesh.point_data["v"] = rng.normal(size=(5, 3))
    mesh.point_data["T"] = rng.normal(size=(5, 9))
    mesh.point_data["s"] = rng.normal(size=5)
    mesh.field_data["SPACE"] = np.array(["LPS"])
    out = pv.wrap(SDMLib.mesh_lps_to_ras(mesh))
    S = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(out.points, points @ S)
    np.testing.assert_allclose(out.point_data["v"], mesh.point_data["v"] @ S)
    tensors = mesh.point_data["T"].reshape(-1, 3, 3)
    np.testing.assert_allclose(out.point_data["T"].reshape(-1, 3, 3), S @ tensors @ S)
    np.testing.assert_array_equal(out.point_data["s"], mesh.point_data["s"])
    assert "SPACE" not in out.field_data and "SPACE" in mesh.field_data  # input untouched
    np.testing.assert_array_equal(mesh.points, points)
