"""Static checks of the 3D Slicer extension (no Slicer needed).

They read SDM.py as a syntax tree, SDM.ui as XML and the CMake lists as text,
and cross-check them: widget names and classes used by the code exist in the
.ui, parameter-node fields match the widgets that show them (type, range,
default), CMake lists exactly the files in the module folder.
"""

from __future__ import annotations

import ast
import json
import re
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXT = ROOT / "SDMExtension"
MODULE = EXT / "SDM"
SDM_PY = MODULE / "SDM.py"
UI = MODULE / "Resources" / "UI" / "SDM.ui"

BASES = {
    "SDM": ["ScriptedLoadableModule"],
    "SDMWidget": ["ScriptedLoadableModuleWidget", "VTKObservationMixin"],
    "SDMLogic": ["ScriptedLoadableModuleLogic"],
    "SDMTest": ["ScriptedLoadableModuleTest"],
}

# which widget classes have the attribute/method the code uses on them
_ANY = {"QWidget"}
_BUTTONS = {"QPushButton", "QCheckBox", "QToolButton", "QRadioButton"}
_NUMBERS = {"QSpinBox", "QDoubleSpinBox", "ctkDoubleSpinBox", "ctkSliderWidget", "QSlider"}
ATTRIBUTE_CLASSES = {
    "connect": _ANY, "enabled": _ANY, "toolTip": _ANY, "visible": _ANY,
    "text": {"QLabel", "QLineEdit"} | _BUTTONS, "checked": _BUTTONS,
    "currentNode": {"qMRMLNodeComboBox"}, "value": _NUMBERS,
    "currentIndex": {"QComboBox"}, "currentText": {"QComboBox"},
    "checkedNodes": {"qMRMLCheckableNodeComboBox"},
}
SIGNAL_CLASSES = {"clicked(bool)": _BUTTONS, "clicked()": _BUTTONS,
                  "currentNodeChanged(vtkMRMLNode*)": {"qMRMLNodeComboBox"}}
# widgets the parameter node wrapper connects to each field type
TYPE_WIDGETS = {
    "bool": {"QCheckBox", "ctkCheckBox"},
    "int": {"QSpinBox", "QSlider"},
    "float": {"QDoubleSpinBox", "ctkDoubleSpinBox", "ctkSliderWidget", "ctkDoubleSlider"},
    "str": {"QComboBox", "ctkComboBox", "QLineEdit"},
}


@pytest.fixture(scope="module")
def tree() -> ast.Module:
    return ast.parse(SDM_PY.read_text(encoding="utf-8"), filename=str(SDM_PY))


@pytest.fixture(scope="module")
def ui() -> ET.Element:
    return ET.parse(UI).getroot()


def _classes(tree) -> dict[str, ast.ClassDef]:
    return {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}


def _widgets(ui) -> dict[str, ET.Element]:
    return {w.get("name"): w for w in ui.iter("widget")}


def _prop(widget, name):
    for p in widget.findall("property"):
        if p.get("name") == name:
            return p
    return None


def _prop_value(widget, name):
    p = _prop(widget, name)
    if p is None:
        return None
    child = list(p)[0]
    if child.tag == "stringlist":
        return [s.text for s in child]
    return child.text


def _mro(cls: str, ui) -> set[str]:
    """Class names a widget is: itself, its declared custom-widget base, QWidget."""
    names = {cls, "QWidget"}
    for cw in ui.iter("customwidget"):
        if cw.findtext("class") == cls:
            names.add(cw.findtext("extends"))
    return names


def test_sdm_py_compiles(tree):
    compile(tree, str(SDM_PY), "exec")


@pytest.mark.parametrize("name", list(BASES))
def test_module_classes_have_conventional_bases(tree, name):
    classes = _classes(tree)
    assert name in classes, f"SDM.py lacks class {name}"
    bases = [b.id if isinstance(b, ast.Name) else ast.unparse(b) for b in classes[name].bases]
    assert bases == BASES[name]


def _parent_assignments(cls: ast.ClassDef) -> dict[str, ast.expr]:
    out = {}
    for node in ast.walk(cls):
        if isinstance(node, ast.Assign):
            for target in node.targets:
                text = ast.unparse(target)
                if text.startswith("self.parent."):
                    out[text.removeprefix("self.parent.")] = node.value
    return out


def test_module_metadata(tree):
    assigned = _parent_assignments(_classes(tree)["SDM"])
    for key in ("title", "categories", "contributors", "helpText", "acknowledgementText"):
        assert key in assigned, f"SDM does not set parent.{key}"
    assert "'Cardiac'" in ast.unparse(assigned["categories"])
    constants = {t.id: n.value for n in tree.body if isinstance(n, ast.Assign)
                 for t in n.targets if isinstance(t, ast.Name)}
    paper = ast.literal_eval(constants["PAPER"])
    assert "Sparse Deformable Models with Application to Cardiac Motion Analysis" in paper
    assert "IPMI 2013" in paper
    assert "PAPER" in ast.unparse(assigned["acknowledgementText"])


def test_nothing_heavy_is_imported_at_module_level(tree):
    """sdm_logic, SDMLib and pip run only when needed (after the user agreed)."""
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            top.add((node.module or "").split(".")[0])
    assert not top & {"sdm_logic", "SDMLib", "pip", "numpy", "pyvista"}
    top_calls = [ast.unparse(n.value) for n in tree.body
                 if isinstance(n, ast.Expr) and isinstance(n.value, ast.Call)]
    assert not top_calls, f"SDM.py runs code at import: {top_calls}"


def test_sdmlib_never_imports_slicer_or_qt():
    for path in (MODULE / "SDMLib").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for name in names:
                assert name.split(".")[0] not in {"slicer", "qt", "ctk", "PythonQt"}, path


def _ui_uses(tree) -> list[tuple[str, str, ast.AST]]:
    """(widget name, attribute used on it, node) for every ``self.ui.<name>.<attr>``."""
    uses = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute)
                and isinstance(node.value.value, ast.Attribute)
                and ast.unparse(node.value.value) == "self.ui"):
            uses.append((node.value.attr, node.attr, node))
    return uses


def test_every_ui_widget_used_exists_with_a_matching_class(tree, ui):
    widgets = _widgets(ui)
    uses = _ui_uses(tree)
    assert uses, "SDM.py uses no self.ui widgets"
    bare = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute)
            and ast.unparse(n.value) == "self.ui"]
    for node in bare:
        assert node.attr in widgets, f"self.ui.{node.attr} is not a widget of SDM.ui"
    for name, attribute, _ in uses:
        assert attribute in ATTRIBUTE_CLASSES, f"add '{attribute}' to ATTRIBUTE_CLASSES"
        classes = _mro(widgets[name].get("class"), ui)
        assert classes & ATTRIBUTE_CLASSES[attribute], (
            f"self.ui.{name}.{attribute}: {widgets[name].get('class')} has no '{attribute}'")


def test_connected_signals_exist_on_the_widget(tree, ui):
    widgets = _widgets(ui)
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "connect"
                and ast.unparse(node.func.value).startswith("self.ui.")):
            name = ast.unparse(node.func.value).removeprefix("self.ui.")
            signal = ast.literal_eval(node.args[0])
            assert signal in SIGNAL_CLASSES, f"add {signal} to SIGNAL_CLASSES"
            assert widgets[name].get("class") in SIGNAL_CLASSES[signal]


def _parameter_fields(tree) -> dict[str, tuple[str, ast.AST | None]]:
    cls = _classes(tree)["SDMParameterNode"]
    assert [ast.unparse(d) for d in cls.decorator_list] == ["parameterNodeWrapper"]
    return {n.target.id: (ast.unparse(n.annotation), n.value)
            for n in cls.body if isinstance(n, ast.AnnAssign)}


def _aliases(tree) -> dict[str, str]:
    return {t.id: ast.unparse(n.value) for n in tree.body if isinstance(n, ast.Assign)
            for t in n.targets if isinstance(t, ast.Name)}


def _module_constant(tree, name):
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(getattr(t, "id", None) == name for t in n.targets):
            return ast.literal_eval(n.value)
    raise KeyError(name)


def test_parameter_widgets_match_fields(tree, ui):
    """Each SlicerParameterName widget shows a field of a type, range and default it can hold."""
    fields = _parameter_fields(tree)
    aliases = _aliases(tree)
    bound = {}
    for name, widget in _widgets(ui).items():
        parameter = _prop_value(widget, "SlicerParameterName")
        if parameter is None:
            continue
        assert parameter in fields, f"{name} shows unknown parameter {parameter}"
        assert parameter not in bound, f"{parameter} shown twice"
        bound[parameter] = name
        annotation, default = fields[parameter]
        annotation = aliases.get(annotation, annotation)
        cls = widget.get("class")
        nodes = re.findall(r"vtkMRML\w+", annotation)
        if nodes:
            assert cls == "qMRMLNodeComboBox", name
            assert sorted(_prop_value(widget, "nodeTypes")) == sorted(nodes), name
            continue
        base = re.match(r"(?:Annotated\[)?(\w+)", annotation).group(1)
        assert cls in TYPE_WIDGETS[base], f"{name} ({cls}) cannot show a {base}"
        if "Choice(" in annotation:
            assert cls in {"QComboBox", "ctkComboBox"}
        if "WithinRange(" in annotation:
            low, high = (float(v) for v in re.search(r"WithinRange\(([^,]+),([^)]+)\)",
                                                    annotation).groups())
            assert float(_prop_value(widget, "minimum")) == low, name
            assert float(_prop_value(widget, "maximum")) == high, name
        if default is not None and base in ("int", "float"):
            assert float(_prop_value(widget, "value")) == float(ast.literal_eval(default)), name
    unbound = set(fields) - set(bound) - {"outputMesh"}
    assert not unbound, f"parameters without a widget: {unbound}"


def test_choices_match_the_library(tree):
    from sdm_logic.strain import COMPONENTS

    assert _module_constant(tree, "COMPONENTS") == COMPONENTS
    from sdm_logic.solver import METHODS

    assert set(_module_constant(tree, "METHODS")) == set(METHODS)
    assert _module_constant(tree, "METHODS")[0] == "l1l2"  # the paper's method is the default


def test_ui_is_valid_qt_designer_xml(ui):
    assert ui.tag == "ui" and ui.get("version") == "4.0"
    assert ui.findtext("class") == "SDM"
    top = ui.find("widget")
    assert top.get("class") == "qMRMLWidget" and top.get("name") == "SDM"
    names = [w.get("name") for w in ui.iter("widget")]
    assert len(names) == len(set(names)), "widget names must be unique"
    declared = {cw.findtext("class") for cw in ui.iter("customwidget")}
    for w in ui.iter("widget"):
        cls = w.get("class")
        assert cls.startswith("Q") or cls in declared, f"custom widget {cls} not declared"
    for cw in ui.iter("customwidget"):
        assert cw.findtext("extends") and cw.findtext("header").endswith(".h")
    for item in ui.iter("item"):
        assert len(item) == 1 and item[0].tag in {"widget", "layout", "spacer"}
    for layout in ui.iter("layout"):
        assert layout.get("class") in {"QVBoxLayout", "QHBoxLayout", "QFormLayout", "QGridLayout"}
        if layout.get("class") == "QFormLayout":
            cells = [(i.get("row"), i.get("column")) for i in layout.findall("item")]
            assert len(cells) == len(set(cells)) and all(r is not None for r, _ in cells)
    widgets = _widgets(ui)
    for c in ui.iter("connection"):
        assert c.findtext("sender") in widgets and c.findtext("receiver") in widgets
    combos = {n for n, w in widgets.items()
              if w.get("class") in {"qMRMLNodeComboBox", "qMRMLCheckableNodeComboBox"}}
    scene_linked = {c.findtext("receiver") for c in ui.iter("connection")
                    if c.findtext("slot") == "setMRMLScene(vtkMRMLScene*)"}
    assert combos == scene_linked, "every node combo box needs the scene from the top widget"


def test_ui_has_the_panel_sections(ui):
    widgets = _widgets(ui)
    classes = [w.get("class") for w in widgets.values()]
    assert classes.count("ctkCollapsibleButton") >= 4
    assert widgets["applyButton"].get("class") == "QPushButton"
    assert _prop_value(widgets["advancedCollapsibleButton"], "collapsed") == "true"
    for name in ("methodComboBox", "lambdaSliderWidget", "gammaSpinBox", "statusLabel",
                 "cineSelector", "labelsSelector"):
        assert name in widgets
    for name, w in widgets.items():
        if w.get("class") not in {"QLabel"} and _prop_value(w, "SlicerParameterName"):
            assert _prop_value(w, "toolTip"), f"{name} needs a tool tip"


def _cmake_list(text: str, variable: str, module: str) -> list[str]:
    body = re.search(rf"set\({variable}\s+(.*?)\)", text, re.S).group(1)
    return [e.replace("${MODULE_NAME}", module) for e in body.split()]


def test_cmake_lists_exactly_the_module_files():
    text = (MODULE / "CMakeLists.txt").read_text(encoding="utf-8")
    module = re.search(r"set\(MODULE_NAME (\w+)\)", text).group(1)
    assert module == "SDM"
    scripts = _cmake_list(text, "MODULE_PYTHON_SCRIPTS", module)
    resources = _cmake_list(text, "MODULE_PYTHON_RESOURCES", module)
    listed = {s if s.endswith(".py") else s + ".py" for s in scripts} | set(resources)
    for entry in listed:
        assert (MODULE / entry).is_file(), f"CMake lists missing file {entry}"
    on_disk = {p.relative_to(MODULE).as_posix() for p in MODULE.rglob("*.py")
               if "__pycache__" not in p.parts}
    on_disk |= {p.relative_to(MODULE).as_posix() for p in (MODULE / "Resources").rglob("*")
                if p.is_file()}
    assert on_disk == listed
    assert "slicerMacroBuildScriptedModule" in text and "WITH_GENERIC_TESTS" in text
    for sub in re.findall(r"add_subdirectory\((\w+)\)", text):
        assert (MODULE / sub / "CMakeLists.txt").is_file()


def test_extension_cmake_and_catalog_entry():
    text = (ROOT / "CMakeLists.txt").read_text(encoding="utf-8")  # the Index builds the root
    assert re.search(r"^project\(SDMExtension\)", text, re.M)
    for var in ("HOMEPAGE", "CONTRIBUTORS", "DESCRIPTION", "ICONURL", "SCREENSHOTURLS", "DEPENDS"):
        assert re.search(rf'set\(EXTENSION_{var} "[^"]+"\)', text), var
    assert 'set(EXTENSION_DEPENDS "NA")' in text
    order = ["find_package(Slicer REQUIRED)", "include(${Slicer_USE_FILE})",
             "add_subdirectory(SDMExtension/SDM)", "include(${Slicer_EXTENSION_GENERATE_CONFIG})",
             "include(${Slicer_EXTENSION_CPACK})"]
    positions = [text.index(s) for s in order]
    assert positions == sorted(positions)
    entry = json.loads((EXT / "SDMExtension.json").read_text(encoding="utf-8"))
    allowed = {"$schema", "category", "scm_url", "scm_revision", "scm_type", "build_dependencies",
               "dicom_support_rule", "build_subdirectory", "enabled", "tier"}
    assert set(entry) <= allowed and {"$schema", "category", "scm_url"} <= set(entry)
    assert entry["category"] == "Cardiac" and entry["scm_url"]


def test_requirements_follow_pyproject():
    """Slicer installs what pyproject asks for, except VTK (Slicer ships and registers its own)."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    wanted = {re.split(r"[<>=!~ ]", d, maxsplit=1)[0].lower(): d.replace(" ", "")
              for d in project["project"]["dependencies"]}
    wanted.pop("vtk")
    lines = [line.strip() for line in (MODULE / "Resources" / "requirements.txt").read_text(
        encoding="utf-8").splitlines() if line.strip() and not line.startswith("#")]
    got = {re.split(r"[<>=!~ ]", d, maxsplit=1)[0].lower(): d.replace(" ", "") for d in lines}
    assert got == wanted


def test_icon_is_a_128_pixel_png():
    data = (MODULE / "Resources" / "Icons" / "SDM.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    assert struct.unpack(">II", data[16:24]) == (128, 128)


CATALOG_SCHEMAS = ("v1.0.0", "v1.0.1")
"""Versions of Slicer's ``Schemas/slicer-extension-catalog-entry-schema-<v>.json`` that exist."""


def test_catalog_entry_follows_the_index_schema():
    """The rules of the Index schema v1.0.1: required keys, no others, their types and ranges."""
    entry = json.loads((EXT / "SDMExtension.json").read_text(encoding="utf-8"))
    match = re.fullmatch(r"https://raw\.githubusercontent\.com/Slicer/Slicer/main/Schemas/"
                         r"slicer-extension-catalog-entry-schema-(v[\d.]+)\.json#",
                         entry["$schema"])
    assert match and match.group(1) in CATALOG_SCHEMAS, entry["$schema"]
    types = {"$schema": str, "category": str, "scm_url": str, "scm_revision": str,
             "scm_type": str, "build_dependencies": list, "build_subdirectory": str,
             "enabled": bool, "tier": int}
    assert {"$schema", "category", "scm_url"} <= set(entry) <= set(types)
    for key, value in entry.items():
        assert isinstance(value, types[key]), key
    assert all(isinstance(d, str) for d in entry.get("build_dependencies", []))
    assert entry.get("scm_type", "git") in {"git", "local"}
    assert 1 <= entry.get("tier", 1) <= 5
    assert entry["scm_url"].endswith(".git") and entry.get("build_subdirectory", ".") == "."


def test_license_is_the_bsd_3_clause_pyproject_declares():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert project["project"]["license"] == "BSD-3-Clause"
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("BSD 3-Clause License")
    assert "Neither the name of the copyright holder" in text


def test_minimum_slicer_is_the_first_with_python_3_10():
    """pyproject's Python floor; Slicer 5.8 ships Python 3.9.10, Slicer 5.10 Python 3.12.10."""
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert project["project"]["requires-python"] == ">=3.10"
    cmake = (ROOT / "CMakeLists.txt").read_text(encoding="utf-8")
    assert 'if(Slicer_REQUIRED_PYTHON_VERSION_DOT VERSION_LESS "3.10")' in cmake
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "3D Slicer 5.10 or later" in readme
    assert not re.search(r"Slicer 5\.[0-8] or later", readme)


def test_help_links_the_documentation_and_contributors_name_an_organization(tree):
    assigned = _parent_assignments(_classes(tree)["SDM"])
    assert "DOCUMENTATION" in ast.unparse(assigned["helpText"])
    docs = _module_constant(tree, "DOCUMENTATION")
    assert docs.startswith("https://") and docs.endswith("#use-in-3d-slicer")
    assert "## Use in 3D Slicer" in (ROOT / "README.md").read_text(encoding="utf-8")
    contributors = ast.literal_eval(assigned["contributors"])
    assert contributors and all(re.fullmatch(r"[^()]+ \([^()]+\)", c) for c in contributors)
    cmake = (ROOT / "CMakeLists.txt").read_text(encoding="utf-8")
    line = re.search(r'set\(EXTENSION_CONTRIBUTORS "([^"]+)"\)', cmake).group(1)
    assert line == ", ".join(contributors)
    assert re.search(rf'set\(EXTENSION_HOMEPAGE "{re.escape(docs)}"\)', cmake)
