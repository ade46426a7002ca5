"""Fuzzing every input reader: mutated NIfTI, NRRD, MHA and DICOM inputs.

Each case runs the command line (``sdm run`` with the analysis replaced by a
probe, or ``sdm dicom --out``) and must end either in exit code 2 with one
error line and no output folder, or in a study that is correct: finite
images, an orthonormal geometry with positive spacing, the myocardium
labeled, and (for mutations that keep the data) the original arrays.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import shutil
import struct
import tempfile
from collections import Counter
from pathlib import Path
from unittest import mock

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdm_logic.cli import main
from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.phantom.dicom import write_dicom

FORMATS = ("nii.gz", "nii", "nrrd", "mha")
FUZZ = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
DICOM_FUZZ = settings(FUZZ, max_examples=50)  # a case reads ~40 files: 0.4 s

#: outcomes per test (printed at the end of the module with ``pytest -s``)
TALLY: Counter = Counter()


class _Loaded(Exception):  # noqa: N818 - a probe, not an error
    """Raised by the probe that replaces the analysis: carries the study read."""


def _probe(study, params, progress=None):
    raise _Loaded(study)


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    print("\nfuzz cases:", dict(sorted(TALLY.items())))


@pytest.fixture(scope="module")
def base() -> dict:
    """A valid 4D cine (2 slices, 3 frames, oblique) and its label map, as arrays."""
    rng = np.random.default_rng(7)
    arr = rng.integers(0, 200, (3, 2, 12, 10)).astype(np.float32)  # (t, slice, y, x)
    lab = np.zeros((2, 12, 10), np.uint8)
    lab[:, 3:9, 2:8], lab[:, 5:7, 4:6] = 2, 3
    c, s = np.cos(0.3), np.sin(0.3)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, s],
                                                                    [0, -s, c]])
    return {"arr": arr, "labels": lab, "origin": np.array([4.0, -2.0, 7.5]),
            "spacing": np.array([0.2, 0.25, 0.8]), "direction": rot, "dt": 0.03}


def _image(arr, origin, spacing, direction, dt=None) -> sitk.Image:
    img = sitk.GetImageFromArray(arr, isVector=False)
    dim = img.GetDimension()
    d = np.eye(dim)
    d[:3, :3] = direction
    img.SetOrigin(tuple(origin) + (0.0,) * (dim - 3))
    img.SetSpacing(tuple(spacing) + ((dt,) if dim == 4 else ()))
    img.SetDirection(tuple(d.ravel()))
    return img


def _write(img: sitk.Image, path: Path) -> Path:
    sitk.WriteImage(img, str(path), useCompression=path.name.endswith(".gz"))
    return path


# ----------------------------------------------------------------------------- mutations
# each returns (sa image, label image, expected) with expected "ok", "error" or "either"
def _geometry(kind: str, axis: int, value: float):
    def mutate(b):
        origin, spacing, direction = b["origin"].copy(), b["spacing"].copy(), b["direction"]
        if kind == "spacing":
            spacing[axis] = value
        elif kind == "origin":
            origin[axis] = value
        else:
            direction = direction.copy()
            direction[axis, (axis + 1) % 3] += value
        sa = _image(b["arr"], origin, spacing, direction, b["dt"])
        return sa, _image(b["labels"], origin, spacing, direction), "either"
    return mutate


def _voxel(value: float, where: int):
    def mutate(b):
        arr = b["arr"].copy()
        arr.flat[where % arr.size] = value
        return _image(arr, b["origin"], b["spacing"], b["direction"], b["dt"]), None, "error"
    return mutate


def _dims(ndim: int):
    def mutate(b):
        arr = b["arr"][(0,) * (4 - ndim)] if ndim < 4 else b["arr"][:1]
        img = sitk.GetImageFromArray(arr, isVector=False)
        return img, None, "error"
    return mutate


def _dtype(dtype: str):
    def mutate(b):
        arr = b["arr"].astype(dtype)
        return _image(arr, b["origin"], b["spacing"], b["direction"], b["dt"]), None, "ok"
    return mutate


def _labels(value: int, region: int):
    def mutate(b):
        lab = b["labels"].astype(np.int32 if value > 255 or value < 0 else np.uint8)
        lab.flat[region % lab.size: region % lab.size + 7] = value
        expected = "error" if value < 0 or value > 32767 else "either"
        return None, _image(lab, b["origin"], b["spacing"], b["direction"]), expected
    return mutate


def _label_grid(kind: str):
    def mutate(b):
        lab = b["labels"].astype(np.float32)
        if kind == "fraction":
            lab[0, 0, 0] = 2.5
        elif kind == "shape":
            lab = lab[:, :-1]
        else:
            lab[:] = 0
        return None, _image(lab, b["origin"], b["spacing"], b["direction"]), "error"
    return mutate


def _vector(b):
    img = sitk.GetImageFromArray(np.stack([b["arr"][0]] * 2, axis=-1), isVector=True)
    return img, None, "error"


IMAGE_MUTATIONS = st.one_of(
    st.builds(_geometry, st.just("spacing"), st.integers(0, 2),
              st.sampled_from([0.0, -0.5, np.nan, np.inf, 1e-30, 1e30])),
    st.builds(_geometry, st.just("origin"), st.integers(0, 2), st.sampled_from([np.nan, 1e30])),
    st.builds(_geometry, st.just("direction"), st.integers(0, 2),
              st.sampled_from([1e-3, 0.3, 1.0, np.nan])),
    st.builds(_voxel, st.sampled_from([np.nan, np.inf, -np.inf]), st.integers(0, 10**6)),
    st.builds(_dims, st.integers(2, 4)),
    st.builds(_dtype, st.sampled_from(["uint8", "int16", "float64"])),
    st.builds(_labels, st.sampled_from([-3, 1, 5, 300, 40000, 65538]), st.integers(0, 10**6)),
    st.builds(_label_grid, st.sampled_from(["fraction", "shape", "empty"])),
    st.just(_vector),
)


def _bytes_mutation(path: Path, data) -> str:
    """Truncate or corrupt a written file in place; returns the expected outcome."""
    raw = bytearray(path.read_bytes())
    how = data.draw(st.sampled_from(["truncate", "flip-header", "flip-any", "empty"]))
    if how == "empty":
        path.write_bytes(b"")
        return "error"
    if how == "truncate":
        path.write_bytes(bytes(raw[: data.draw(st.integers(0, len(raw) - 1))]))
        return "either" if not path.name.endswith(".gz") else "error"
    stop = min(len(raw), 400) if how == "flip-header" else len(raw)
    for pos in data.draw(st.lists(st.integers(0, stop - 1), min_size=1, max_size=8)):
        raw[pos] ^= data.draw(st.integers(1, 255))
    path.write_bytes(bytes(raw))
    return "either"


def _spacing_header(path: Path, axis: int, value: float) -> str:
    """Write ``value`` as the spacing of ``axis`` into the file's header, in place."""
    if ".nii" in path.name:
        raw = bytearray(gzip.decompress(path.read_bytes()) if path.name.endswith(".gz")
                        else path.read_bytes())
        struct.pack_into("<f", raw, 76 + 4 * (axis + 1), value)  # pixdim[axis + 1]
        path.write_bytes(gzip.compress(bytes(raw)) if path.name.endswith(".gz") else bytes(raw))
        return "either"
    head, sep, body = path.read_bytes().partition(b"\n\n" if path.suffix == ".nrrd" else
                                                  b"ElementDataFile = LOCAL\n")
    lines = head.decode("latin1").split("\n")
    for k, line in enumerate(lines):
        if line.startswith("space directions:"):
            vecs = line.split(":", 1)[1].split()
            if axis < len(vecs) and vecs[axis] != "none":
                vals = [float(v) * value for v in vecs[axis].strip("()").split(",")]
                vecs[axis] = "(" + ",".join(repr(v) for v in vals) + ")"
            lines[k] = "space directions: " + " ".join(vecs)
        elif line.startswith("ElementSpacing ="):
            vals = line.split("=")[1].split()
            vals[min(axis, len(vals) - 1)] = repr(value)
            lines[k] = "ElementSpacing = " + " ".join(vals)
    path.write_bytes("\n".join(lines).encode("latin1") + sep + body)
    return "either"


# ----------------------------------------------------------------------------- checks
def _check_failure(rc: int, err: str, out: Path, case: str) -> None:
    lines = err.strip().splitlines()
    errors = [line for line in lines if "error:" in line]
    assert rc == 2, (case, rc, lines)
    assert len(errors) == 1 and errors[0] == lines[-1], (case, lines)
    assert not out.exists(), case
    assert not any(q.name.startswith(f".{out.name}") for q in out.parent.iterdir()), case


def _check_study(study, b: dict, expected: str, case: str) -> None:
    assert expected != "error", (case, "read without an error")
    for p in study.planes:
        assert np.all(np.isfinite(p.images)), case
        g = p.geometry
        assert np.allclose(g.direction.T @ g.direction, np.eye(3), atol=1e-6), case
        assert np.all(g.spacing > 0) and g.thickness > 0, case
    assert any(np.any(p.labels == study.myocardium_label) for p in study.planes), case
    if expected == "ok":
        arr = np.stack([p.images for p in study.planes], axis=1)
        assert np.array_equal(arr, b["arr"].astype(arr.dtype)), case
        lab = np.stack([p.labels for p in study.planes])
        assert np.array_equal(lab, b["labels"]), case


def _main(argv: list) -> tuple[int, str]:
    """Exit code and standard error of the command line."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([str(a) for a in argv])
    return rc, err.getvalue()


def _run_probe(argv: list, out: Path) -> tuple[object, int, str]:
    with mock.patch("sdm_logic.pipeline.analyze", _probe):
        try:
            rc, err = _main(argv)
        except _Loaded as loaded:
            assert not out.exists()  # the probe aborted the run: nothing may be left behind
            return loaded.args[0], 0, ""
    return None, rc, err


@FUZZ
@given(fmt=st.sampled_from(FORMATS), mutation=IMAGE_MUTATIONS, data=st.data())
def test_fuzz_image_files(base, fmt, mutation, data):
    """Header and data mutations of NIfTI, NRRD and MHA stacks and label maps."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        b = base
        try:
            sa_img, lab_img, expected = mutation(b)
            sa = _image(b["arr"], b["origin"], b["spacing"], b["direction"], b["dt"])
            lab = _image(b["labels"], b["origin"], b["spacing"], b["direction"])
            sa_path = _write(sa if sa_img is None else sa_img, tmp / f"sa.{fmt}")
            lab_path = _write(lab if lab_img is None else lab_img, tmp / f"labels.{fmt}")
        except RuntimeError:  # SimpleITK refuses to make it: a header edit below covers it
            TALLY["image: unwritable"] += 1
            return
        post = data.draw(st.sampled_from(["none", "bytes", "spacing"]))
        target = data.draw(st.sampled_from([sa_path, lab_path]))
        if post == "bytes":
            expected = _bytes_mutation(target, data)
        elif post == "spacing":
            expected = _spacing_header(target, data.draw(st.integers(0, 3)), data.draw(
                st.sampled_from([0.0, -1.0, -0.25, float("nan"), float("inf"), 1e-38])))
        out = tmp / "out"
        study, rc, err = _run_probe(["run", "--sa", sa_path, "--labels", lab_path, "--out", out],
                                    out)
        case = f"{fmt} {mutation.__qualname__} expected {expected}"
        if study is None:
            _check_failure(rc, err, out, case)
            assert expected != "ok", (case, err)
        else:
            _check_study(study, b, expected, case)
        TALLY["image: " + ("error" if study is None else "read")] += 1


def test_random_bytes_folder(tmp_path):
    """A folder of random bytes as --sa: a one-line error, nothing written."""
    rng = np.random.default_rng(3)
    folder = tmp_path / "junk"
    for k in range(5):
        (folder / f"d{k % 2}").mkdir(parents=True, exist_ok=True)
        raw = rng.bytes(int(rng.integers(0, 3000)))
        if k == 4:
            raw = b"\0" * 128 + b"DICM" + raw  # looks like DICOM, is not
        (folder / f"d{k % 2}" / f"f{k}").write_bytes(raw)
    out = tmp_path / "out"
    study, rc, err = _run_probe(["run", "--sa", folder, "--labels", folder, "--out", out], out)
    assert study is None
    _check_failure(rc, err, out, "random bytes")
    TALLY["random-bytes folder"] += 1


# ----------------------------------------------------------------------------- DICOM
@pytest.fixture(scope="module")
def dicom_study(tmp_path_factory) -> dict:
    """A tiny phantom as classic and multi-frame DICOM folders."""
    params = PhantomParameters(n_frames=3, image_size=(32, 32), pixel_spacing=0.4, n_sa=3,
                               sa_spacing=1.2, sa_thickness=1.2, supersampling=1,
                               slice_samples=1, tag_spacing=2.0)
    ph = simulate(params, seed=0)
    root = tmp_path_factory.mktemp("fuzz-dicom")
    out = {"classic": write_dicom(ph, root / "classic"),
           "enhanced": write_dicom(ph, root / "enhanced", multiframe=True)}
    for variant in ("classic", "enhanced"):
        assert _main(["dicom", out[variant], "--out", root / f"{variant}-sa"])[0] == 0
        out[f"{variant}-sa"] = sitk.GetArrayFromImage(
            sitk.ReadImage(str(root / f"{variant}-sa" / "sa.nii.gz")))
    return out


ATTRIBUTES = {
    "PixelSpacing": [None, [0, 0.4], [-1, -1], [0.4]],
    "ImagePositionPatient": [None, [0, 0], ["nan", "0", "0"]],
    "ImageOrientationPatient": [None, [1, 0, 0, 1, 0, 0], [1, 0, 0, 0, 0, 0], [2, 0, 0, 0, 2, 0]],
    "TriggerTime": [None, 5000, -30],
    "SeriesInstanceUID": [None, "1.2.3"],
    "Rows": [None, 31, 0, 64],
    "Columns": [7],
    "NumberOfFrames": [2, 0, 1000],
    "BitsAllocated": [8, 32],
    "PixelData": [None, b"\0\0"],
    "RescaleSlope": [None, 0, "1e400"],
    "SliceThickness": [None, -1],
    "PerFrameFunctionalGroupsSequence": [None],
    "SharedFunctionalGroupsSequence": [None],
}


def _edit_attribute(path: Path, name: str, value) -> bool:
    ds = pydicom.dcmread(path)
    try:
        if value is None:
            if name not in ds:
                return False
            delattr(ds, name)
        else:
            setattr(ds, name, value)
        ds.save_as(path)
    except Exception:  # pydicom refuses to write this value: not a file a user can have
        return False
    return True


def _dicom_mutation(folder: Path, data) -> str:
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    target = data.draw(st.sampled_from(files))
    how = data.draw(st.sampled_from(["attribute", "attribute", "truncate", "flip", "delete",
                                     "duplicate"]))
    if how == "attribute":
        name = data.draw(st.sampled_from(sorted(ATTRIBUTES)))
        if not _edit_attribute(target, name, data.draw(st.sampled_from(ATTRIBUTES[name]))):
            return "skip"
        return "either"
    raw = bytearray(target.read_bytes())
    if how == "truncate":
        target.write_bytes(bytes(raw[: data.draw(st.integers(0, len(raw) - 1))]))
    elif how == "flip":
        for pos in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=8)):
            raw[pos] ^= data.draw(st.integers(1, 255))
        target.write_bytes(bytes(raw))
    elif how == "delete":
        target.unlink()
    else:
        shutil.copy(target, target.parent / f"{target.name}.copy")
        return "ok"
    return "either"


@DICOM_FUZZ
@given(variant=st.sampled_from(["classic", "enhanced"]), data=st.data())
def test_fuzz_dicom_folders(dicom_study, variant, data):
    """Attribute, byte and file mutations of DICOM study folders through ``sdm dicom --out``."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = shutil.copytree(dicom_study[variant], Path(tmp) / "study")
        expected = _dicom_mutation(folder, data)
        if expected == "skip":
            TALLY["dicom: unwritable"] += 1
            return
        out = Path(tmp) / "out"
        rc, err = _main(["dicom", folder, "--out", out])
        case = f"{variant} expected {expected}: {err.strip()[-300:]}"
        if rc != 0:
            _check_failure(rc, err, out, case)
            assert expected != "ok", case
        else:
            sa = sitk.ReadImage(str(out / "sa.nii.gz"))
            arr = sitk.GetArrayFromImage(sa)
            assert arr.ndim == 4 and np.all(np.isfinite(arr)), case
            if expected == "ok":
                assert np.array_equal(arr, dicom_study[f"{variant}-sa"]), case
        TALLY[f"dicom: {'error' if rc else 'read'}"] += 1
