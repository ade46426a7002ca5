"""SDM: sparse deformable models for tagged-MRI cardiac motion and strain.

Implements Yu, Zhang, Huang, Metaxas and Axel, *Sparse Deformable Models with
Application to Cardiac Motion Analysis*, IPMI 2013.  The public API is
re-exported here.  ``import sdm_logic`` loads no VTK: the names that write VTK
(``frame_grid``, ``write_series``) import :mod:`sdm_logic.vtkio` on first use.
"""

from importlib import import_module

from .cpd import register_affine, register_nonrigid, register_rigid
from .errors import (
    CancelledError,
    GeometryError,
    GraphError,
    InputError,
    ObservabilityError,
    OutputError,
    ParameterError,
    SDMError,
    TrackingError,
)
from .folders import atomic_output_dir
from .imageio import CinePlane, CineStudy, PlaneGeometry, load_study, read_labels, read_stack
from .model import Contours, LVTemplate, MeshlessModel, build_model, extract_contours
from .phantom import LVMotion, Phantom, PhantomParameters, simulate, write_phantom
from .pipeline import AnalysisResult, SDMParameters, analyze, compare_methods
from .solver import Fit, SparseDeformableModel
from .strain import Strain, StrainCurves, aha_segments, deformation_gradients, green_lagrange
from .tagging import (
    ControlTracks,
    TagOptions,
    TrackingOptions,
    detect_lattice,
    estimate_tag_wavevectors,
    phase_maps,
    track_plane,
    track_study,
)

_LAZY = {"frame_grid": "vtkio", "write_series": "vtkio"}  # name -> module importing pyvista

__version__ = "0.1.0"

__all__ = [
    "SDMError",
    "InputError",
    "GeometryError",
    "GraphError",
    "ObservabilityError",
    "ParameterError",
    "TrackingError",
    "OutputError",
    "CancelledError",
    "analyze",
    "compare_methods",
    "SDMParameters",
    "AnalysisResult",
    "load_study",
    "read_stack",
    "read_labels",
    "CinePlane",
    "CineStudy",
    "PlaneGeometry",
    "PhantomParameters",
    "Phantom",
    "LVMotion",
    "simulate",
    "write_phantom",
    "SparseDeformableModel",
    "Fit",
    "Strain",
    "StrainCurves",
    "aha_segments",
    "deformation_gradients",
    "green_lagrange",
    "atomic_output_dir",
    "frame_grid",
    "write_series",
    "ControlTracks",
    "track_plane",
    "track_study",
    "phase_maps",
    "estimate_tag_wavevectors",
    "TagOptions",
    "TrackingOptions",
    "detect_lattice",
    "register_rigid",
    "register_affine",
    "register_nonrigid",
    "MeshlessModel",
    "build_model",
    "Contours",
    "extract_contours",
    "LVTemplate",
]


def __getattr__(name: str):
    """The VTK-writing names of :data:`_LAZY`, imported when first used (PEP 562)."""
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
