"""Stand-ins for the parts of the 3D Slicer application SDM.py touches, over slicer-core's MRML.

``slicer-core`` has the MRML classes and ``slicer.util`` but no Qt application:
no ``slicer.mrmlScene``, ``slicer.modules``, ``slicer.i18n``,
``slicer.ScriptedLoadableModule`` or ``slicer.parameterNodeWrapper``.  Inside
:func:`slicer_app` these exist: the scene is a real ``vtkMRMLScene`` with a real
``vtkSlicerSequencesLogic``, the parameter node wrapper is the re-statement of
Slicer's rules in ``slicer_parameter_node``, the rest are inert.  Installing
packages or asking the user raises, so a test sees when SDM.py would.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
import types
from pathlib import Path

import slicer
import slicer.util
import slicer_parameter_node as wrapper


class _Base:
    def __init__(self, *args, **kwargs):
        pass


def _module(name: str, **attributes) -> types.ModuleType:
    module = types.ModuleType(name)
    module.__dict__.update(attributes)
    return module


def _refuse(what: str):
    def call(*args, **kwargs):
        raise AssertionError(f"SDM.py called {what}{args} in a test")

    return call


@contextlib.contextmanager
def slicer_app(scene=None):
    """Stand-in Slicer application; yields a namespace with ``scene`` and ``charts_shown``."""
    scene = scene or slicer.vtkMRMLScene()
    sequences_logic = slicer.vtkSlicerSequencesLogic()
    sequences_logic.SetMRMLScene(scene)
    shown = []
    modules = types.SimpleNamespace(
        sequences=types.SimpleNamespace(logic=lambda: sequences_logic),
        plots=types.SimpleNamespace(logic=lambda: types.SimpleNamespace(
            ShowChartInLayout=shown.append)),
    )
    stubs = {
        "slicer.parameterNodeWrapper": _module(
            "slicer.parameterNodeWrapper", parameterNodeWrapper=wrapper.parameterNodeWrapper,
            Choice=wrapper.Choice, WithinRange=wrapper.WithinRange),
        "slicer.i18n": _module("slicer.i18n", tr=lambda text: text,
                               translate=lambda context, text: text),
        "slicer.ScriptedLoadableModule": _module(
            "slicer.ScriptedLoadableModule", **{n: type(n, (_Base,), {}) for n in (
                "ScriptedLoadableModule", "ScriptedLoadableModuleLogic",
                "ScriptedLoadableModuleTest", "ScriptedLoadableModuleWidget")}),
    }
    attributes = {"mrmlScene": scene, "modules": modules}
    util = {"pip_install": _refuse("slicer.util.pip_install"),
            "confirmOkCancelDisplay": _refuse("slicer.util.confirmOkCancelDisplay")}
    saved_modules = {name: sys.modules.get(name) for name in stubs}
    saved = [(obj, name, getattr(obj, name, None)) for obj, names in
             ((slicer, attributes), (slicer.util, util)) for name in names]
    sys.modules.update(stubs)
    for obj, values in ((slicer, attributes), (slicer.util, util)):
        for name, value in values.items():
            setattr(obj, name, value)
    try:
        yield types.SimpleNamespace(scene=scene, charts_shown=shown)
    finally:
        for name, old in saved_modules.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old
        for obj, name, old in saved:
            if old is None:
                delattr(obj, name)
            else:
                setattr(obj, name, old)


def load_sdm(path: Path, name: str = "SDM") -> types.ModuleType:
    """Execute ``SDM.py`` at ``path`` as module ``name`` (call inside :func:`slicer_app`)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
