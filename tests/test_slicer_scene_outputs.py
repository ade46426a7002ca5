"""An analysis in a Slicer scene (slicer-core): coloring, legend, links, re-runs, folders.

The result is the analytic ``SyntheticResult``; the scene has the node classes
Slicer's Sequences and Colors modules register.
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

from sdm_logic.errors import InputError  # noqa: E402
from sdm_logic.imageio import CinePlane, PlaneGeometry  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "SDMExtension" / "SDM"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import SDMLib  # noqa: E402
from slicer_synthetic import COMPONENTS, SyntheticResult, scene_nodes  # noqa: E402

FRAMES = 5
POINT_DATA = 0  # vtkAssignAttribute.POINT_DATA


def _scene():
    scene = slicer.vtkMRMLScene()
    logic = slicer.vtkSlicerSequencesLogic()
    logic.SetMRMLScene(scene)  # registers the sequence browser node class
    scene.RegisterNodeClass(slicer.vtkMRMLColorLegendDisplayNode())  # as the Colors module does
    scene.sequences_logic = logic
    return scene


def _cine(scene, rng, name="SA cine"):
    planes = [CinePlane(rng.random((FRAMES, 8, 10)),
                        PlaneGeometry(np.array([0.0, 0.0, 1.5 * k]), np.eye(3),
                                      np.array([0.25, 0.3]), 1.5),
                        rng.integers(0, 4, size=(8, 10)), "SA", f"SA{k}") for k in range(3)]
    return SDMLib.sequence_from_planes(scene, planes, np.arange(FRAMES) * 0.0125, name=name)


def _add(scene, cine, **kwargs):
    return SDMLib.add_result(scene, SyntheticResult(n_frames=FRAMES), cine,
                             sequences_logic=scene.sequences_logic, **kwargs)


@pytest.fixture
def scene():
    return _scene()


@pytest.fixture
def analysis(scene, rng):
    cine = _cine(scene, rng)
    return cine, _add(scene, cine, name="SDM")




@pytest.mark.parametrize("component", COMPONENTS)
def test_coloring_is_by_point_data(scene, analysis, component):
    """What the display pipeline hands the renderer is the component's point array."""
    _, out = analysis
    SDMLib.select_component(scene, out.mesh_sequence, component)
    for proxy in (out.mesh, out.endo, out.epi):
        display = proxy.GetDisplayNode()
        assert display.GetActiveAttributeLocation() == POINT_DATA
        shown = display.GetOutputMesh().GetPointData().GetScalars()
        assert shown is not None and shown.GetName() == component
        np.testing.assert_array_equal(
            numpy_support.vtk_to_numpy(shown),
            numpy_support.vtk_to_numpy(proxy.GetMesh().GetPointData().GetArray(component)))


def test_legend_shows_the_mesh_coloring(scene, analysis):
    _, out = analysis
    legends = scene_nodes(scene, "vtkMRMLColorLegendDisplayNode")
    assert legends == [out.legend]
    display = out.mesh.GetDisplayNode()
    assert out.legend.GetPrimaryDisplayNode() is display
    assert out.legend.GetVisibility() and out.legend.GetTitleText() == "Ecc strain"
    assert out.legend.GetID() in [out.mesh.GetNthDisplayNodeID(k)
                                  for k in range(out.mesh.GetNumberOfDisplayNodes())]
    SDMLib.select_component(scene, out.mesh_sequence, "Err")
    assert scene_nodes(scene, "vtkMRMLColorLegendDisplayNode") == [out.legend]
    assert out.legend.GetTitleText() == "Err strain"
    assert display.GetColorNodeID() == out.color_table.GetID()


def test_only_the_shown_plot_series_exist(scene, analysis):
    _, out = analysis
    for component in ("Ecc", "Ell", "Erc"):
        SDMLib.select_component(scene, out.mesh_sequence, component)
        series = scene_nodes(scene, "vtkMRMLPlotSeriesNode")
        assert len(series) == out.chart.GetNumberOfPlotSeriesNodes() == 19
        assert {s.GetYColumnName().split()[1] for s in series} == {component}
        assert all(s.GetTableNode() is out.curves for s in series)


def _saved(scene, folder: Path) -> Path:
    """The scene written with its data as Slicer's *Save* does; the .mrml file."""
    logic = slicer.vtkMRMLApplicationLogic()
    logic.SetMRMLScene(scene)
    assert logic.SaveSceneToSlicerDataBundleDirectory(str(folder), None)
    (mrml,) = folder.glob("*.mrml")
    return mrml


def test_links_survive_a_scene_import_that_renumbers_ids(scene, analysis, tmp_path):
    _, out = analysis
    mrml = _saved(scene, tmp_path)
    target = _scene()
    for cls in ("vtkMRMLSequenceNode", "vtkMRMLTableNode", "vtkMRMLPlotChartNode",
                "vtkMRMLPlotSeriesNode", "vtkMRMLModelNode"):
        for _ in range(6):  # occupy the IDs the saved scene used
            target.AddNewNodeByClass(cls, "occupant")
    cache = slicer.vtkCacheManager()  # Slicer's file reading needs one for .seq.mrb files
    cache.SetRemoteCacheDirectory(str(tmp_path / "cache"))
    io = slicer.vtkDataIOManager()
    io.SetCacheManager(cache)
    target.SetDataIOManager(io)
    target.SetCacheManager(cache)
    target.SetURL(str(mrml))
    assert target.Import()
    meshes = [n for n in scene_nodes(target, "vtkMRMLSequenceNode") if n.GetName() == "SDM mesh"]
    assert len(meshes) == 1
    assert meshes[0].GetID() != out.mesh_sequence.GetID()  # the import renumbered
    linked = SDMLib.linked_outputs(meshes[0])
    for field, node in linked.items():
        assert node.GetScene() is target and node.GetName() == getattr(out, field).GetName()
    SDMLib.select_component(target, meshes[0], "Ell")
    chart = linked["chart"]
    assert chart.GetNumberOfPlotSeriesNodes() == 19
    assert chart.GetNthPlotSeriesNode(0).GetTableNode() is linked["curves"]
    assert chart.GetNthPlotSeriesNode(0).GetYColumnName() == "global Ell"


def test_a_rerun_replaces_its_own_nodes(scene, analysis, rng):
    cine, first = analysis
    other = _add(scene, cine, name="SDM other")  # another analysis stays untouched
    count = scene.GetNumberOfNodes()
    old = [n.GetID() for n in first.nodes() if n is not first.color_table
           and n is not first.browser]
    second = _add(scene, cine, name="SDM", replace=first.mesh_sequence)
    assert scene.GetNumberOfNodes() == count
    assert all(scene.GetNodeByID(i) is None for i in old)
    assert all(n.GetScene() is scene for n in other.nodes() + second.nodes())
    browser = second.browser
    assert browser is first.browser
    synced = [s.GetName() for s in scene_nodes(scene, "vtkMRMLSequenceNode")
              if browser.IsSynchronizedSequenceNode(s, True)]
    assert sorted(synced) == sorted(["SA cine", "SDM mesh", "SDM endocardium", "SDM epicardium",
                                     "SDM other mesh", "SDM other endocardium",
                                     "SDM other epicardium"])
    with pytest.raises(InputError, match="not an SDM mesh sequence"):
        _add(scene, cine, replace=cine)
    assert scene.GetNumberOfNodes() == count


def test_one_subject_hierarchy_folder_per_analysis(scene, analysis):
    cine, first = analysis
    second = _add(scene, cine, name="SDM again")
    hierarchy = scene.GetSubjectHierarchyNode()
    assert first.folder and second.folder and first.folder != second.folder
    for out, name in ((first, "SDM"), (second, "SDM again")):
        assert hierarchy.GetItemName(out.folder) == name
        assert hierarchy.GetItemParent(out.folder) == hierarchy.GetSceneItemID()
        for node in (out.mesh_sequence, out.endo_sequence, out.epi_sequence, out.mesh, out.endo,
                     out.epi, out.curves, out.peaks, out.chart):
            assert hierarchy.GetItemParent(hierarchy.GetItemByDataNode(node)) == out.folder


def test_remove_result_leaves_the_scene_as_before(scene, rng):
    cine = _cine(scene, rng)
    _add(scene, cine, name="first")  # makes the browser, color table and hierarchy
    before = {scene.GetNthNode(k).GetID() for k in range(scene.GetNumberOfNodes())}
    out = _add(scene, cine, name="second")
    SDMLib.remove_result(scene, out.mesh_sequence)
    after = {scene.GetNthNode(k).GetID() for k in range(scene.GetNumberOfNodes())}
    assert after == before
    hierarchy = scene.GetSubjectHierarchyNode()
    assert hierarchy.GetItemName(out.folder) == ""  # the emptied folder is gone


def test_a_result_loaded_from_disk_gets_its_own_browser_and_goes_away_cleanly(scene, tmp_path):
    from sdm_logic.loaded import load_result

    result = SyntheticResult(n_frames=FRAMES)
    _write_folder(tmp_path, result)
    before = scene.GetNumberOfNodes()
    out = SDMLib.add_result(scene, load_result(tmp_path), None, name="loaded",
                            sequences_logic=scene.sequences_logic)
    assert out.browser.GetMasterSequenceNode() is out.mesh_sequence
    assert out.mesh_sequence.GetNumberOfDataNodes() == FRAMES
    assert [float(out.mesh_sequence.GetNthIndexValue(f)) for f in range(FRAMES)] == \
        pytest.approx(result.frame_times)
    shown = out.mesh.GetDisplayNode().GetOutputMesh().GetPointData().GetScalars()
    assert shown.GetName() == "Ecc" and out.legend.GetTitleText() == "Ecc strain"
    ecc = out.curves.GetTable().GetColumnByName("global Ecc")
    np.testing.assert_allclose(numpy_support.vtk_to_numpy(ecc),
                               result.curves.series("global")[:, 1])
    assert out.chart.GetNumberOfPlotSeriesNodes() == 19
    SDMLib.remove_result(scene, out.mesh_sequence)
    color_table = 1  # the shared color table stays
    assert scene.GetNumberOfNodes() == before + color_table + 1  # + the hierarchy node


def _write_folder(folder: Path, result: SyntheticResult) -> Path:
    from sdm_logic.vtkio import write_series

    endo, epi = result.surfaces()
    for sub, datasets in (("mesh", result.frame_grids()), ("endo", endo), ("epi", epi)):
        (folder / sub).mkdir(parents=True)
        write_series(folder / sub, datasets, result.frame_times,
                     name="frame" if sub == "mesh" else sub)
    return folder


def test_module_logic_loads_an_output_folder_and_replaces_it(tmp_path):
    from slicer_app_stub import load_sdm, slicer_app

    folder = _write_folder(tmp_path / "mouse 1", SyntheticResult(n_frames=FRAMES))
    with slicer_app(_scene()) as app:
        sdm = load_sdm(Path(SDMLib.__file__).parents[1] / "SDM.py", "SDM_loading")
        logic = sdm.SDMLogic()
        first = logic.loadResult(str(folder), component="Ell")
        count = app.scene.GetNumberOfNodes()
        second = logic.loadResult(str(folder), component="Err", replace=first.mesh_sequence)
        assert app.scene.GetNumberOfNodes() == count
        assert first.mesh_sequence.GetScene() is None
        assert second.mesh_sequence.GetName() == "SDM mouse 1 mesh"
        assert second.legend.GetTitleText() == "Err strain"
        assert app.charts_shown == [first.chart, second.chart]
        reader = sdm.SDMFileReader(None)
        assert reader.canLoadFile(str(folder / "mesh" / "frame.pvd"))
        assert not reader.canLoadFile(str(folder / "endo" / "endo.pvd"))
        with pytest.raises(InputError, match="not an SDM mesh sequence"):
            logic.loadResult(str(folder), replace=second.endo_sequence)
        assert app.scene.GetNumberOfNodes() == count


def test_panel_states_the_quality_verdict_when_the_folder_has_one(tmp_path):
    import json

    from slicer_app_stub import load_sdm, slicer_app

    folder = _write_folder(tmp_path / "mouse 2", SyntheticResult(n_frames=FRAMES))
    with slicer_app(_scene()):
        sdm = load_sdm(Path(SDMLib.__file__).parents[1] / "SDM.py", "SDM_quality")
        logic = sdm.SDMLogic()
        logic.loadResult(str(folder))
        assert logic.qualityText() == ""  # no summary.json
        quality = {"verdict": "questionable", "reasons": ["few control points", "late ED"]}
        (folder / "summary.json").write_text(json.dumps({"quality": quality}), encoding="utf-8")
        logic.loadResult(str(folder))
        assert logic.qualityText() == "Quality: questionable (few control points; late ED)"
        (folder / "summary.json").write_text(json.dumps({"quality": "good"}), encoding="utf-8")
        logic.loadResult(str(folder))
        assert logic.qualityText() == ""  # malformed: nothing rather than an error
