"""Short-axis input as one sequence per slice, and up to four long-axis cines (slicer-core)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

slicer = pytest.importorskip("slicer")
if not hasattr(slicer, "vtkMRMLScene"):
    pytest.skip("the 'slicer' module found is not slicer-core's MRML", allow_module_level=True)

from sdm_logic.errors import InputError  # noqa: E402
from sdm_logic.imageio import CinePlane, CineStudy, PlaneGeometry  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "SDMExtension" / "SDM"))

import SDMLib  # noqa: E402

FRAMES = 4


def _rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    q[:, 2] *= np.sign(np.linalg.det(q))
    return q


@pytest.fixture
def study(rng) -> CineStudy:
    """Four oblique SA slices (unevenly spaced: no single volume holds them) and four LA planes."""
    direction = _rotation(rng)
    offsets = [0.0, 1.5, 3.2, 4.6]
    planes = [CinePlane(rng.random((FRAMES, 9, 11)),
                        PlaneGeometry(np.array([5.0, -3.0, 2.0]) + d * direction[:, 2], direction,
                                      np.array([0.25, 0.3]), 1.5),
                        rng.integers(0, 4, size=(9, 11)), "SA", f"SA{k}")
              for k, d in enumerate(offsets, start=1)]
    for k in range(1, 5):
        planes.append(CinePlane(rng.random((FRAMES, 8, 10)),
                                PlaneGeometry(rng.normal(size=3), _rotation(rng), [0.3, 0.3], 1.0),
                                rng.integers(0, 4, size=(8, 10)), "LA", f"LA{k}"))
    return CineStudy(planes, np.arange(FRAMES) * 0.0125, None)


@pytest.fixture
def scene():
    scene = slicer.vtkMRMLScene()
    logic = slicer.vtkSlicerSequencesLogic()
    logic.SetMRMLScene(scene)
    scene.sequences_logic = logic
    return scene


def _per_plane(scene, planes, times):
    return ([SDMLib.sequence_from_planes(scene, [p], times, name=p.name) for p in planes],
            [SDMLib.labelmap_from_planes(scene, [p], name=f"{p.name} labels") for p in planes])


def test_per_slice_sa_sequences_and_four_long_axis_cines(scene, study):
    times = study.frame_times
    sa_cines, sa_labels = _per_plane(scene, study.sa_planes, times)
    la_cines, la_labels = _per_plane(scene, study.la_planes, times)
    back = SDMLib.study_from_nodes(scene, sa_cines, sa_labels,
                                   long_axis=list(zip(la_cines, la_labels, strict=True)))
    assert [p.name for p in back.planes] == [p.name for p in study.planes]
    assert [p.kind for p in back.planes] == ["SA"] * 4 + ["LA"] * 4
    for got, want in zip(back.planes, study.planes, strict=True):
        np.testing.assert_array_equal(got.images, want.images)
        np.testing.assert_array_equal(got.labels, want.labels)
        np.testing.assert_allclose(got.geometry.origin, want.geometry.origin, atol=1e-9)
        np.testing.assert_allclose(got.geometry.direction, want.geometry.direction, atol=1e-12)
    np.testing.assert_allclose(back.frame_times, times)
    assert back.name == "SA1"


def test_per_slice_inputs_must_pair_up_and_share_frames(scene, study):
    times = study.frame_times
    sa_cines, sa_labels = _per_plane(scene, study.sa_planes, times)
    with pytest.raises(InputError, match="4 short-axis cines but 3 labels"):
        SDMLib.study_from_nodes(scene, sa_cines, sa_labels[:3])
    late = SDMLib.sequence_from_planes(scene, [study.sa_planes[1]], times + 0.001, name="late")
    with pytest.raises(InputError, match="cine 'late' has 4 frames at other times"):
        SDMLib.study_from_nodes(scene, [sa_cines[0], late], sa_labels[:2])
