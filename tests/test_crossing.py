"""Observations moved from the tag-line crossing to the material point (sdm_logic.crossing)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from sdm_logic.crossing import material_targets
from sdm_logic.graph import build_graph


def _lattice_case(a: float, b: float, stretch: float, dz: float):
    """Points of a 3D lattice, the plane z = 0 and an affine motion that shears the normal.

    Motion ``x = A X + c``: ``F N = (a, b, stretch)``, through-plane shift ``dz``.
    """
    g = np.arange(-3.0, 4.0)
    points = np.stack(np.meshgrid(g, g, np.arange(-2.0, 3.0), indexing="ij"), -1).reshape(-1, 3)
    control = np.flatnonzero(points[:, 2] == 0)
    A = np.array([[1.0, 0.1, a], [-0.05, 1.0, b], [0.0, 0.0, stretch]])
    c = np.array([0.2, -0.1, dz])
    positions = np.stack([points, points @ A.T + c])  # frames ED and t
    model = SimpleNamespace(points=points, graph=build_graph(points, neighbors=12),
                            control_idx=control)
    plane = SimpleNamespace(geometry=SimpleNamespace(normal=np.array([0.0, 0.0, 1.0])))
    study = SimpleNamespace(planes=[plane])
    tracks = SimpleNamespace(plane=np.zeros(len(control), int))
    # where the deformed tag line X + s N crosses z = 0 at frame t: s = -dz / stretch
    seen = positions[:, control].copy()
    seen[1] += -dz / stretch * np.array([a, b, 0.0])
    seen[..., 2] = 0.0
    material = positions[:, control].copy()
    material[..., 2] = 0.0
    return study, tracks, model, seen, positions, material


@pytest.mark.parametrize(("a", "b", "stretch", "dz"),
                         [(0.2, -0.1, 1.1, 0.4), (0.0, 0.3, 0.9, -0.5), (0.0, 0.0, 1.0, 0.3)])
def test_crossings_move_to_the_material_points(a, b, stretch, dz):
    study, tracks, model, seen, positions, material = _lattice_case(a, b, stretch, dz)
    used = np.ones(len(model.control_idx), bool)
    out = material_targets([p.geometry for p in study.planes], tracks.plane[used], model, seen,
                           positions)
    np.testing.assert_allclose(out[..., :2], material[..., :2], atol=1e-9)
    if a or b:  # the crossing itself is off the material point by s (a, b)
        assert np.abs(seen[1, :, :2] - material[1, :, :2]).max() > 0.02


def test_a_tag_line_lying_in_the_plane_is_left_alone():
    study, tracks, model, seen, positions, _ = _lattice_case(0.5, 0.0, 0.3, 0.4)
    used = np.ones(len(model.control_idx), bool)
    out = material_targets([p.geometry for p in study.planes], tracks.plane[used], model, seen,
                           positions)
    np.testing.assert_array_equal(out, seen)
