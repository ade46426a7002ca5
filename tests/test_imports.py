"""``import sdm_logic`` loads no VTK: pyvista and vtk load only when an output needs them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VTK = ("pyvista", "vtk", "vtkmodules")


def _loaded(statement: str) -> list[str]:
    """The VTK modules in ``sys.modules`` after running ``statement`` in a fresh interpreter."""
    code = f"import sys\n{statement}\nprint(' '.join(m for m in {VTK!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True, timeout=120)
    return out.stdout.split()


@pytest.mark.parametrize("module", ["sdm_logic", "sdm_logic.pipeline"])
def test_importing_the_compute_half_loads_no_vtk(module):
    assert _loaded(f"import {module}") == []


def test_the_vtk_names_of_the_package_still_resolve_and_then_load_vtk():
    loaded = _loaded("import sdm_logic\nfrom sdm_logic import frame_grid, write_series\n"
                     "assert frame_grid.__module__ == write_series.__module__ == 'sdm_logic.vtkio'")
    assert "pyvista" in loaded and "vtkmodules" in loaded
