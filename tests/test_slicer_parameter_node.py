"""SDMParameterNode built under the rules of Slicer's parameter node wrapper (slicer-core).

``SDM.py`` is imported with ``slicer.parameterNodeWrapper`` replaced by the
re-statement of Slicer's rules in ``slicer_parameter_node`` and the Qt-only
``slicer`` modules by the stand-ins of ``slicer_app_stub``; the parameter node
is a real ``vtkMRMLScriptedModuleNode`` of a real scene.
"""

from __future__ import annotations

import sys
import typing
from pathlib import Path
from typing import Union

import pytest

slicer = pytest.importorskip("slicer")
if not hasattr(slicer, "vtkMRMLScene"):
    pytest.skip("the 'slicer' module found is not slicer-core's MRML", allow_module_level=True)

sys.path.insert(0, str(Path(__file__).resolve().parent))

import slicer_parameter_node as wrapper  # noqa: E402
from slicer_app_stub import load_sdm, slicer_app  # noqa: E402
from slicer_synthetic import scene_nodes  # noqa: E402

SDM_PY = Path(__file__).resolve().parents[1] / "SDMExtension" / "SDM" / "SDM.py"


@pytest.fixture(scope="module")
def sdm_module():
    """SDM.py imported over slicer-core with the wrapper rules of ``slicer_parameter_node``."""
    with slicer_app():
        return load_sdm(SDM_PY, "SDM_under_test")


def _fresh(scene):
    return scene.AddNewNodeByClass("vtkMRMLScriptedModuleNode", "SDM")


def _node_fields(sdm_module) -> dict[str, list[str]]:
    """Field name -> the MRML classes it accepts (node fields only)."""
    out = {}
    hints = typing.get_type_hints(sdm_module.SDMParameterNode, include_extras=True)
    for name, hint in hints.items():
        classes = [a.__name__ for a in _flatten(hint) if a.__name__.startswith("vtkMRML")]
        if classes:
            out[name] = classes
    return out


def _flatten(hint) -> list:
    args = typing.get_args(hint)
    if not args:
        return [hint] if isinstance(hint, type) else []
    return [a for arg in args for a in _flatten(arg)]


def test_rules_refuse_a_node_union_without_none():
    """The wrapper rules reproduce the error of the issue (so the test below can fail)."""
    @wrapper.parameterNodeWrapper
    class Broken:
        labels: Union[slicer.vtkMRMLLabelMapVolumeNode, slicer.vtkMRMLSegmentationNode]  # noqa: UP007

    with pytest.raises(TypeError, match="Unable to write value 'None'"):
        Broken(_fresh(slicer.vtkMRMLScene()))


def test_constructs_on_a_fresh_node_with_the_declared_defaults(sdm_module):
    scene = slicer.vtkMRMLScene()
    node = sdm_module.SDMParameterNode(_fresh(scene))
    for name, (_kind, default) in node.allParameters.items():
        assert getattr(node, name) == default, name
    assert node.method == "l1l2" and node.component == "Ecc"
    for name in _node_fields(sdm_module):
        assert getattr(node, name) is None, name


def _example_nodes(scene, classes: list[str]) -> list:
    return [scene.AddNewNodeByClass(c, f"{c} example") for c in classes]


def test_every_field_sets_and_resets(sdm_module):
    scene = slicer.vtkMRMLScene()
    node = sdm_module.SDMParameterNode(_fresh(scene))
    for name, classes in _node_fields(sdm_module).items():
        for value in _example_nodes(scene, classes):
            setattr(node, name, value)
            assert getattr(node, name) is value, (name, value.GetClassName())
        setattr(node, name, None)
        assert getattr(node, name) is None, name
    values = {"method": "ldm", "lam": 2.5, "gamma": 1.0, "frameInterval": 0.02, "neighbors": 20,
              "spacing": 1.5, "groupSparsity": True, "myocardiumLabel": 1, "bloodPoolLabel": 4,
              "tagSpacing": "SA:7 LA1:8", "tagAngles": "SA:45,-45 LA2:stripe", "component": "Err"}
    for name, value in values.items():
        default = node.allParameters[name][1]
        setattr(node, name, value)
        assert getattr(node, name) == value, name
        setattr(node, name, default)
        assert getattr(node, name) == default, name
    unchecked = set(node.allParameters) - set(values) - set(_node_fields(sdm_module))
    assert not unchecked, f"add {unchecked} to this test"


def test_invalid_values_are_refused(sdm_module):
    scene = slicer.vtkMRMLScene()
    node = sdm_module.SDMParameterNode(_fresh(scene))
    with pytest.raises(ValueError):
        node.method = "unknown"
    with pytest.raises(ValueError):
        node.lam = 0.0
    with pytest.raises(TypeError):
        node.cineSequence = scene.AddNewNodeByClass("vtkMRMLScalarVolumeNode")
    assert node.method == "l1l2" and node.lam == 10.0 and node.cineSequence is None


def _xml(scene) -> str:
    scene.SetSaveToXMLString(1)
    assert scene.Commit()
    return scene.GetSceneXMLString()


def test_round_trip_through_the_scene(sdm_module):
    """Values and node references survive a save and an import that renumbers node IDs."""
    scene = slicer.vtkMRMLScene()
    node = sdm_module.SDMParameterNode(_fresh(scene))
    chosen = {}
    for name, classes in _node_fields(sdm_module).items():
        value = scene.AddNewNodeByClass(classes[-1], f"{name} node")
        setattr(node, name, value)
        chosen[name] = value.GetName()
    node.method, node.lam, node.groupSparsity = "l1", 3.5, True
    text = _xml(scene)

    target = slicer.vtkMRMLScene()
    for classes in _node_fields(sdm_module).values():  # occupy the IDs the saved scene used
        for c in classes:
            target.AddNewNodeByClass(c, "already there")
    target.SetLoadFromXMLString(1)
    target.SetSceneXMLString(text)
    target.Import()
    imported = [n for n in scene_nodes(target, "vtkMRMLScriptedModuleNode") if n.GetName() == "SDM"]
    assert len(imported) == 1
    again = sdm_module.SDMParameterNode(imported[0])
    for name, expected in chosen.items():
        value = getattr(again, name)
        assert value is not None and value.GetName() == expected, name
        assert value.GetScene() is target
    assert (again.method, again.lam, again.groupSparsity) == ("l1", 3.5, True)
