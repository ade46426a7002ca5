"""Tag tracking: Gabor filter bank phase maps, tag intersections, tracking through the cycle.

Components 1-2 of the system of Yu et al. (IPMI 2013, Sec. 2.3): grid-tagged cine
planes -> :class:`ControlTracks` for the sparse deformable model.
"""

from .geometry import TagOptions, TagSpec, parse_tag_options, plane_lattice, study_lattices
from .harp import PhaseField, find_phase_points, newton_search
from .lattice import TagLattice, detect_lattice
from .options import TrackingOptions
from .phase import PhaseMap, estimate_tag_wavevectors, gabor_bank, phase_maps, wrap
from .tracking import track_plane, track_study
from .tracks import DENSE, INTERSECTION, TAG_LINE, ControlTracks

__all__ = [
    "ControlTracks",
    "track_plane",
    "track_study",
    "INTERSECTION",
    "TAG_LINE",
    "DENSE",
    "PhaseMap",
    "phase_maps",
    "estimate_tag_wavevectors",
    "gabor_bank",
    "wrap",
    "PhaseField",
    "newton_search",
    "find_phase_points",
    "TagLattice",
    "TagOptions",
    "TagSpec",
    "TrackingOptions",
    "detect_lattice",
    "parse_tag_options",
    "plane_lattice",
    "study_lattices",
]
