"""Cine stacks and label maps on disk (sdm_logic.imageio)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from sdm_logic.cli import _study_kwargs, build_parser
from sdm_logic.errors import GeometryError, InputError
from sdm_logic.imageio import (
    BLOOD_POOL,
    MYOCARDIUM,
    CinePlane,
    PlaneGeometry,
    check_whole,
    load_study,
    planes_from_grid,
    read_labels,
    read_stack,
    write_labels,
    write_stack,
)

SHAPE = (4, 3, 12, 10)  # frames, slices, rows, cols


def _rotation(a: float, b: float) -> np.ndarray:
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    return np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]]) @ np.array(
        [[1, 0, 0], [0, cb, -sb], [0, sb, cb]])


@pytest.fixture
def stack(rng):
    """Oblique planes with integer-valued images and ED labels, and frame times."""
    arr = rng.integers(0, 500, SHAPE).astype(np.float32)
    planes = planes_from_grid(arr, np.array([3.0, -4.0, 12.5]), _rotation(0.4, 0.7),
                              np.array([0.2, 0.25, 0.8]), name="SA")
    for k, p in enumerate(planes):
        lab = np.zeros(SHAPE[2:], np.int16)
        lab[2:9, 2:8], lab[4:7, 4:6] = MYOCARDIUM, BLOOD_POOL
        lab[0, k] = 1  # another structure, different per slice
        p.labels = lab
    return planes, 0.025 * np.arange(SHAPE[0])


def _label_image(arr: np.ndarray, like: Path) -> sitk.Image:
    img = sitk.GetImageFromArray(arr)
    ref = sitk.ReadImage(str(like))
    img.SetOrigin(ref.GetOrigin())
    img.SetSpacing(ref.GetSpacing())
    img.SetDirection(ref.GetDirection())
    return img


# ----------------------------------------------------------------------------- geometry
def test_planes_from_grid_geometry():
    d = _rotation(0.3, -0.2)
    planes = planes_from_grid(np.zeros((2, 3, 5, 6), np.float32), np.array([1.0, 2.0, 3.0]), d,
                              np.array([0.5, 0.4, 2.0]), kind="LA", name="X", thickness=1.5)
    assert [p.name for p in planes] == ["X0", "X1", "X2"]
    for k, p in enumerate(planes):
        assert np.allclose(p.geometry.origin, [1, 2, 3] + 2.0 * k * d[:, 2])
        assert p.geometry.thickness == 1.5 and p.kind == "LA"
        # pixel (i, j) = (5, 4) of slice k lies at origin + 5 * 0.5 i + 4 * 0.4 j
        assert np.allclose(p.geometry.index_to_physical([5, 4]),
                           p.geometry.origin + 2.5 * d[:, 0] + 1.6 * d[:, 1])


@pytest.mark.parametrize("ext", ["nii.gz", "nrrd", "mha"])
def test_stack_and_labels_round_trip(tmp_path, stack, ext):
    planes, times = stack
    write_stack(tmp_path / f"sa.{ext}", planes, times)
    write_labels(tmp_path / f"lab.{ext}", planes)
    back, t = read_stack(tmp_path / f"sa.{ext}")
    read_labels(tmp_path / f"lab.{ext}", back)
    assert np.allclose(t, times, atol=1e-7)
    for a, b in zip(back, planes, strict=True):
        assert np.array_equal(a.images, b.images) and np.array_equal(a.labels, b.labels)
        assert np.allclose(a.geometry.origin, b.geometry.origin, atol=1e-5)
        assert np.allclose(a.geometry.direction, b.geometry.direction, atol=1e-6)
        assert np.allclose(a.geometry.spacing, b.geometry.spacing, rtol=1e-6)


# ----------------------------------------------------------------------------- bad files
def test_check_whole(tmp_path, stack):
    planes, times = stack
    good = tmp_path / "sa.nii.gz"
    write_stack(good, planes, times)
    check_whole(good)
    check_whole(tmp_path)  # folders and uncompressed files pass unchanged
    raw = good.read_bytes()
    (tmp_path / "cut.nii.gz").write_bytes(raw[: len(raw) // 2])
    bad = bytearray(raw)
    bad[len(raw) // 2] ^= 0xFF  # inside the deflate stream
    (tmp_path / "flip.nii.gz").write_bytes(bytes(bad))
    for name in ("cut.nii.gz", "flip.nii.gz"):
        with pytest.raises(InputError, match="corrupt or truncated gzip"):
            check_whole(tmp_path / name)


@pytest.mark.parametrize("ext", ["nii", "nii.gz", "nrrd", "mha"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_voxels_rejected(tmp_path, stack, ext, value):
    """ITK's NIfTI reader turns NaN and inf into 0; the file itself is checked."""
    planes, times = stack
    planes[1].images[2, 3, 4] = value
    write_stack(tmp_path / f"sa.{ext}", planes, times)
    with pytest.raises(InputError, match="NaN or inf"):
        read_stack(tmp_path / f"sa.{ext}")


def test_wrong_dimension_and_frames(tmp_path, stack):
    planes, times = stack
    write_labels(tmp_path / "three_d.nii.gz", planes)
    with pytest.raises(InputError, match="4D"):
        read_stack(tmp_path / "three_d.nii.gz")
    one = [CinePlane(p.images[:1], p.geometry, None, "SA", p.name) for p in planes]
    write_stack(tmp_path / "one.nrrd", one, times[:1])
    with pytest.raises(InputError, match="at least 2 frames"):
        read_stack(tmp_path / "one.nrrd")
    with pytest.raises(InputError, match="does not exist"):
        read_stack(tmp_path / "missing.nii.gz")


def test_zero_spacing_in_header(tmp_path, stack):
    planes, times = stack
    path = tmp_path / "sa.nrrd"
    write_stack(path, planes, times)
    head, sep, body = path.read_bytes().partition(b"\n\n")
    lines = [b"space directions: (0,0,0,0)" + line[line.index(b")") + 1:]
             if line.startswith(b"space directions:") else line for line in head.split(b"\n")]
    path.write_bytes(b"\n".join(lines) + sep + body)
    with pytest.raises(InputError):  # ITK refuses it, or the spacing check does
        read_stack(path)


# ----------------------------------------------------------------------------- label maps
@pytest.fixture
def files(tmp_path, stack):
    planes, times = stack
    write_stack(tmp_path / "sa.nii.gz", planes, times)
    write_labels(tmp_path / "lab.nii.gz", planes)
    return tmp_path, planes


def test_label_map_checks(files):
    folder, planes = files
    lab = np.stack([p.labels for p in planes]).astype(np.float32)
    cases = {
        "fraction.nii.gz": (np.where(lab == 1, 1.5, lab), InputError, "integer labels"),
        "big.nrrd": (np.where(lab == 1, 65538, lab).astype(np.int32), InputError, "32767"),
        "negative.mha": (np.where(lab == 1, -2, lab).astype(np.int16), InputError, "32767"),
        "cropped.nii.gz": (lab[:, 1:], GeometryError, "does not match"),
    }
    for name, (arr, error, message) in cases.items():
        sitk.WriteImage(_label_image(arr, folder / "lab.nii.gz"), str(folder / name))
        with pytest.raises(error, match=message):
            read_labels(folder / name, planes)
    with pytest.raises(InputError, match="is a folder"):
        read_labels(folder, planes)


def _segmentation(arr: np.ndarray, like: Path, segments: list[dict]) -> sitk.Image:
    """A 3D Slicer-style ``.seg.nrrd``: label layers and ``SegmentN_*`` header fields."""
    img = (_label_image(arr, like) if arr.ndim == 3 else
           sitk.Compose([_label_image(arr[..., k], like) for k in range(arr.shape[-1])]))
    for k, seg in enumerate(segments):
        for key, value in seg.items():
            img.SetMetaData(f"Segment{k}_{key}", str(value))
    return img


def test_seg_nrrd_by_name(files):
    folder, planes = files
    lab = np.stack([p.labels for p in planes])
    arr = np.select([lab == MYOCARDIUM, lab == BLOOD_POOL], [7, 4], 0).astype(np.uint8)
    segs = [{"Name": "LV blood pool", "LabelValue": 4, "Layer": 0},
            {"Name": "Myocardium", "LabelValue": 7, "Layer": 0},
            {"Name": "RV", "LabelValue": 9, "Layer": 0}]
    path = folder / "ed.seg.nrrd"
    sitk.WriteImage(_segmentation(arr, folder / "lab.nii.gz", segs), str(path))
    read_labels(path, planes)
    for p in planes:
        expected = np.where(np.isin(p.labels, [MYOCARDIUM, BLOOD_POOL]), p.labels, 0)
        assert np.array_equal(p.labels, expected)


def test_seg_nrrd_layers_and_label_value(files):
    """Two layers, segments named by Slicer's defaults: found by label value."""
    folder, planes = files
    lab = np.stack([p.labels for p in planes])
    layers = np.stack([(lab == BLOOD_POOL), (lab == MYOCARDIUM) * 5], axis=-1).astype(np.uint8)
    segs = [{"Name": "Segment_1", "LabelValue": 1, "Layer": 0},
            {"Name": "Segment_2", "LabelValue": 5, "Layer": 1}]
    path = folder / "ed.seg.nrrd"
    sitk.WriteImage(_segmentation(layers, folder / "lab.nii.gz", segs), str(path))
    read_labels(path, planes, myocardium_label=5, blood_pool_label=1)
    for p, ref in zip(planes, lab, strict=True):
        assert np.array_equal(p.labels, np.select([ref == MYOCARDIUM, ref == BLOOD_POOL],
                                                  [5, 1], 0))


@pytest.mark.parametrize("segs, message", [
    ([{"Name": "myo a", "LabelValue": 1}, {"Name": "myo b", "LabelValue": 3}], "cannot tell"),
    ([{"Name": "Segment_1", "LabelValue": 4}], "cannot tell"),
    ([], "not a 3D Slicer segmentation"),
])
def test_seg_nrrd_errors(files, segs, message):
    folder, planes = files
    lab = np.stack([p.labels for p in planes]).astype(np.uint8)
    path = folder / "ed.seg.nrrd"
    sitk.WriteImage(_segmentation(lab, folder / "lab.nii.gz", segs), str(path))
    with pytest.raises(InputError, match=message):
        read_labels(path, planes)


def test_load_study_myocardium_label(files):
    folder, planes = files
    lab = np.stack([p.labels for p in planes])
    acdc_1 = np.select([lab == MYOCARDIUM, lab == BLOOD_POOL], [1, 3], 0).astype(np.uint8)
    sitk.WriteImage(_label_image(acdc_1, folder / "lab.nii.gz"), str(folder / "one.nii.gz"))
    with pytest.raises(InputError, match="--myocardium-label"):
        load_study(folder / "sa.nii.gz", folder / "one.nii.gz")
    study = load_study(folder / "sa.nii.gz", folder / "one.nii.gz", myocardium_label=1)
    assert study.myocardium_label == 1
    assert all(np.array_equal(p.labels, a) for p, a in zip(study.planes, acdc_1, strict=True))
    with pytest.raises(InputError, match="0 long-axis planes but 1"):
        load_study(folder / "sa.nii.gz", folder / "lab.nii.gz", la_labels=(folder / "x",))


def test_cli_study_options():
    parse = build_parser().parse_args
    base = ["run", "--sa", "a", "--labels", "b", "--out", "c"]
    assert _study_kwargs(parse(base)) == {"sa_series": None, "myocardium_label": MYOCARDIUM}
    got = _study_kwargs(parse([*base, "--sa-series", "7, 1.2.3", "--myocardium-label", "1"]))
    assert got == {"sa_series": ("7", "1.2.3"), "myocardium_label": 1}


def test_plane_geometry_rejects_bad_values():
    with pytest.raises(GeometryError):
        PlaneGeometry(np.zeros(3), np.eye(3), (0.2, 0.0), 1.0)
    with pytest.raises(GeometryError):
        PlaneGeometry(np.zeros(3), np.eye(3) * 2, (0.2, 0.2), 1.0)
