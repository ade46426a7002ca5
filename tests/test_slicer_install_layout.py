"""The installed extension works from its own files: SDM, SDMLib and the bundled sdm_logic.

The files the module's CMake lists install into Slicer's scripted-modules
folder (the module's scripts and resources, and the ``sdm_logic`` sources
globbed from the repository root) are copied into an empty folder, laid out
as the build lays them out; a fresh interpreter with only that folder added
to its path then runs ``SDMLogic.run`` on a small phantom.  A file missing
from the lists makes the import or the run fail.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

slicer = pytest.importorskip("slicer")
if not hasattr(slicer, "vtkMRMLScene"):
    pytest.skip("the 'slicer' module found is not slicer-core's MRML", allow_module_level=True)

TESTS = Path(__file__).resolve().parent
MODULE = TESTS.parent / "SDMExtension" / "SDM"
CMAKE = MODULE / "CMakeLists.txt"


def _cmake_set(text: str, variable: str) -> list[str]:
    body = re.search(rf"set\({variable}\s+(.*?)\)", text, re.S).group(1)
    return [e.replace("${MODULE_NAME}", "SDM") for e in body.split()]


def _bundled(text: str) -> tuple[Path, list[Path]]:
    """Root and files of the ``file(GLOB_RECURSE ...)`` that bundles sdm_logic."""
    relative = re.search(
        r'get_filename_component\(SDM_LOGIC_ROOT "\$\{CMAKE_CURRENT_SOURCE_DIR\}/([^"]+)" '
        r"REALPATH\)", text).group(1)
    root = (MODULE / relative).resolve()
    body = re.search(r"file\(GLOB_RECURSE SDM_LOGIC_SCRIPTS (.*?)\)", text, re.S).group(1)
    assert 'RELATIVE "${SDM_LOGIC_ROOT}"' in body
    files = []
    for pattern in re.findall(r'"\$\{SDM_LOGIC_ROOT\}/([^"]+)"', body):
        folder, name = pattern.rsplit("/", 1)
        files += sorted((root / folder).rglob(name))
    call = re.search(r"ctkMacroCompilePythonScript\((.*?)\n  \)", text, re.S).group(1)
    for needed in ('SCRIPTS "${SDM_LOGIC_SCRIPTS}"', 'SOURCE_DIR "${SDM_LOGIC_ROOT}"',
                   "DESTINATION_DIR ${CMAKE_BINARY_DIR}/${Slicer_QTSCRIPTEDMODULES_LIB_DIR}",
                   "INSTALL_DIR ${Slicer_INSTALL_QTSCRIPTEDMODULES_LIB_DIR}",
                   "NO_INSTALL_SUBDIR"):
        assert needed in call, needed
    return root, files


def _installed_layout(target: Path) -> Path:
    text = CMAKE.read_text(encoding="utf-8")
    scripts = [s if s.endswith(".py") else s + ".py"
               for s in _cmake_set(text, "MODULE_PYTHON_SCRIPTS")]
    for entry in scripts + _cmake_set(text, "MODULE_PYTHON_RESOURCES"):
        (target / entry).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(MODULE / entry, target / entry)
    root, files = _bundled(text)
    assert files, "the sdm_logic glob matches nothing"
    for path in files:
        destination = target / path.relative_to(root)
        destination.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, destination)
    return target


def test_bundle_holds_every_sdm_logic_module():
    root, files = _bundled(CMAKE.read_text(encoding="utf-8"))
    tracked = {p.relative_to(root) for p in (root / "sdm_logic").rglob("*")
               if p.is_file() and "__pycache__" not in p.parts}
    assert tracked == {p.relative_to(root) for p in files}


def test_logic_runs_from_the_installed_layout_alone(tmp_path):
    layout = _installed_layout(tmp_path / "lib" / "Slicer-5.10" / "qt-scripted-modules")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run(
        [sys.executable, str(TESTS / "slicer_installed_run.py"), str(layout)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    for name, path in summary["files"].items():
        assert Path(path).resolve().is_relative_to(layout.resolve()), (name, path)
    assert summary["ready"] and summary["source_checkout"] is None
    assert summary["frames"] == summary["n_frames"] == 2
    assert summary["points"] > 100
    ecc = summary["global_ecc"]
    assert ecc[0] == pytest.approx(0.0, abs=1e-9)  # end-diastole is the reference
    assert ecc[1] < 0.0  # the phantom contracts
    assert summary["charts_shown"] == ["SDM SA cine strain"]
