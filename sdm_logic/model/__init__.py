"""Meshless LV volume model from sparse ED contours (template + coherent point drift).

Component 3 of the paper's system (Yu et al. 2013, Sec. 2.3): ED contours of
every labeled plane (:mod:`.contours`) are fitted by a standard LV template
(:mod:`.template`) with coarse-to-fine coherent point drift (:mod:`.fit`), and
the fitted wall is filled with an evenly spaced point cloud, the control points,
a neighbor graph and tetrahedra (:mod:`.cloud`, :mod:`.build`);
:func:`render_model` draws the figure of ``docs/model.md``.
"""

from .build import MAX_POINTS, MeshlessModel, build_model
from .contours import Contours, estimate_long_axis, extract_contours
from .fit import SurfaceFit, fit_surfaces
from .render import render_model
from .template import LVTemplate

__all__ = [
    "MAX_POINTS",
    "MeshlessModel",
    "build_model",
    "Contours",
    "estimate_long_axis",
    "extract_contours",
    "SurfaceFit",
    "fit_surfaces",
    "LVTemplate",
    "render_model",
]
