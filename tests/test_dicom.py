"""DICOM study discovery (sdm_logic.dicom) and the phantom's DICOM writer (phantom.dicom)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pydicom
import pytest
import SimpleITK as sitk

from sdm_logic.cli import main
from sdm_logic.dicom import find_study, read_la_views, read_sa, scan_folder
from sdm_logic.errors import GeometryError, InputError, SDMError
from sdm_logic.imageio import load_study
from sdm_logic.phantom import PhantomParameters, simulate, write_phantom
from sdm_logic.phantom.dicom import DECOY_DESCRIPTION, dicom_values, quantize, write_dicom

#: A small phantom: 4 frames of 64 x 64 pixels, 4 SA slices (about 1 s to simulate).
SMALL = PhantomParameters(n_frames=4, image_size=(64, 64), pixel_spacing=0.2, n_sa=4,
                          sa_spacing=1.2, sa_thickness=1.2, supersampling=2, slice_samples=3,
                          tag_spacing=1.0)


@pytest.fixture(scope="module")
def phantom():
    return simulate(SMALL, seed=0)


@pytest.fixture(scope="module")
def study(tmp_path_factory, phantom):
    """The phantom as NIfTI (with the DICOM pixel values), classic and multi-frame DICOM."""
    root = tmp_path_factory.mktemp("dicom")
    paths = write_phantom(dicom_values(phantom), root / "nifti")
    paths["dicom"] = write_dicom(phantom, root / "dicom")
    paths["enhanced"] = write_dicom(phantom, root / "enhanced", multiframe=True)
    return paths


def _run(argv) -> int:
    return main([str(a) for a in argv])


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error:" in line]
    assert len(errors) == 1 and errors[0] == err[-1], err
    return errors[0]


def _copy(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    return dest


def _edit(path: Path, **attrs) -> None:
    """Set (value) or delete (None) attributes of one DICOM file."""
    ds = pydicom.dcmread(path)
    for key, value in attrs.items():
        if value is None:
            delattr(ds, key)
        else:
            setattr(ds, key, value)
    ds.save_as(path)


def _series_files(folder: Path, number: int) -> list[Path]:
    return sorted((folder / f"S{number:03d}").iterdir())


# ----------------------------------------------------------------------------- discovery
@pytest.mark.parametrize("variant", ["dicom", "enhanced"])
def test_series_classified(study, phantom, variant):
    """LA views, one tagged series per SA slice, the untagged decoy parallel to the SA stack."""
    s = find_study(study[variant])
    n_la, n_sa = len(phantom.study.la_planes), len(phantom.study.sa_planes)
    kinds = [(x.kind, x.tagged, len(x.slices)) for x in s.series]
    assert kinds == [("LA", True, 1)] * n_la + [("SA", True, 1)] * n_sa + [("SA", False, n_sa)]
    assert s.series[-1].description == DECOY_DESCRIPTION
    assert [x.number for x in s.sa] == list(range(n_la + 1, n_la + n_sa + 1))
    assert [x.number for x in s.la] == [1, 2]
    assert np.allclose(s.sa_normal, phantom.study.sa_planes[0].geometry.normal, atol=1e-9)


def test_any_names_any_depth_and_foreign_files(tmp_path, study):
    """Files renamed at random into nested folders, plus non-DICOM and image-less files."""
    src = sorted(p for p in study["dicom"].rglob("*") if p.is_file())
    rng = np.random.default_rng(0)
    for k in rng.permutation(len(src)):
        dest = tmp_path / f"d{k % 3}" / f"x{k % 2}" / f"{rng.integers(1 << 40):x}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src[k], dest)
    (tmp_path / "README.txt").write_text("exported by the scanner\n")
    (tmp_path / "DICOMDIR_like").write_bytes(b"\0" * 128 + b"DICM" + b"\0" * 64)  # no image
    ref = find_study(study["dicom"])
    s = find_study(tmp_path)
    assert [x.uid for x in s.sa] == [x.uid for x in ref.sa]
    assert sum(len(x.images) for x in s.series) == len(src)


# ----------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("variant", ["dicom", "enhanced"])
def test_sdm_dicom_round_trip(tmp_path, study, phantom, variant, capsys):
    """``sdm dicom --out`` gives back the NIfTI geometry and the same pixel data."""
    out = tmp_path / "inputs"
    assert _run(["dicom", study[variant], "--out", out]) == 0
    table = capsys.readouterr().out
    assert DECOY_DESCRIPTION in table and " la2" in table
    for key in ("sa", "la1", "la2"):
        mine, ref = sitk.ReadImage(str(out / f"{key}.nii.gz")), sitk.ReadImage(str(study[key]))
        assert mine.GetSize() == ref.GetSize()
        for a, b in ((mine.GetOrigin(), ref.GetOrigin()), (mine.GetSpacing(), ref.GetSpacing())):
            assert np.allclose(a[:3], b[:3], atol=1e-4, rtol=0)
        d_mine = np.reshape(mine.GetDirection(), (4, 4))[:3, :3]
        d_ref = np.reshape(ref.GetDirection(), (4, 4))[:3, :3]
        assert np.allclose(d_mine, d_ref, atol=1e-4)
        assert np.allclose(mine.GetSpacing()[3], ref.GetSpacing()[3], rtol=1e-6)
        # both files hold float32(stored * slope + intercept): identical arrays
        assert np.array_equal(sitk.GetArrayFromImage(mine), sitk.GetArrayFromImage(ref))
    info = json.loads((out / "series.json").read_text())
    roles = [r["role"] for r in info["series"]]
    assert roles == ["la1", "la2"] + ["sa"] * len(phantom.study.sa_planes) + ["-"]


def test_quantization_error_bound(study, phantom):
    """Read-back values are within slope / 2 of the simulated images, per series."""
    planes, _ = read_sa(find_study(study["dicom"]))
    for mine, ref in zip(planes, phantom.study.sa_planes, strict=True):
        _, slope, _ = quantize(ref.images)
        err = np.abs(mine.images.astype(np.float64) - ref.images)
        assert err.max() <= slope / 2 + 1e-6 * np.abs(ref.images).max()
        assert err.max() > 0  # it is a quantization, not a copy


def test_quantize_is_exact_on_its_grid():
    """Values already on the 16-bit grid come back exactly; the extremes stay in range."""
    stored = np.array([0, 1, 2, 1000, 65535], np.uint16)
    images = 0.5 + 0.25 * stored
    back, slope, intercept = quantize(images)
    assert back.min() >= 1 and back.max() <= 65534  # one level of slack at each end
    assert np.allclose(back * slope + intercept, images, atol=slope / 2, rtol=0)
    assert np.array_equal(np.diff(back.astype(int)) > 0, np.diff(images) > 0)


def test_load_study_from_dicom_folders_equals_nifti(study):
    """``--sa DIR --la DIR``: the same planes, labels, geometry and frame times as the NIfTI."""
    p = study
    labels = {"la_labels": (p["la1_labels"], p["la2_labels"])}
    nifti = load_study(p["sa"], p["sa_labels"], la=(p["la1"], p["la2"]), **labels)
    mine = load_study(p["dicom"], p["sa_labels"], la=(p["dicom"],), **labels)
    assert [q.name for q in mine.planes] == [q.name for q in nifti.planes]
    for a, b in zip(mine.planes, nifti.planes, strict=True):
        assert a.kind == b.kind
        assert np.array_equal(a.images, b.images)
        assert np.array_equal(a.labels, b.labels)
        # NIfTI stores the geometry in single precision
        assert np.allclose(a.geometry.origin, b.geometry.origin, atol=1e-5, rtol=0)
        assert np.allclose(a.geometry.direction, b.geometry.direction, atol=1e-6)
        assert np.allclose(a.geometry.spacing, b.geometry.spacing, rtol=1e-6)
        assert np.isclose(a.geometry.thickness, b.geometry.thickness, rtol=1e-6)
    assert np.allclose(mine.frame_times, nifti.frame_times, atol=1e-8)


def test_sdm_run_on_dicom_folders(tmp_path, study, monkeypatch, capsys):
    """``sdm run --sa DIR --la DIR`` hands the analysis the DICOM study (analysis stubbed)."""
    import sdm_logic.pipeline as pipeline

    seen = {}

    def stub(study_, params, progress=None):
        seen["study"] = study_
        raise InputError("stub: analysis skipped")

    monkeypatch.setattr(pipeline, "analyze", stub)
    p, out = study, tmp_path / "run"
    rc = _run(["run", "--sa", p["dicom"], "--labels", p["sa_labels"], "--la", p["enhanced"],
               "--la-labels", p["la1_labels"], p["la2_labels"], "--out", out])
    assert rc == 2 and "stub: analysis skipped" in _one_line_error(capsys)
    assert not out.exists()
    got = seen["study"]
    assert [q.name for q in got.planes] == ["SA0", "SA1", "SA2", "SA3", "LA1", "LA2"]
    assert got.myocardium_label == 2


# ----------------------------------------------------------------------------- checks
def _fewer_frames(folder: Path) -> list:
    _series_files(folder, 4)[-1].unlink()
    return []


def _late_trigger(folder: Path) -> list:
    for f in _series_files(folder, 5):
        ds = pydicom.dcmread(f)
        _edit(f, TriggerTime=float(ds.TriggerTime) + 18.0)  # 0.6 frame of 30 ms
    return []


def _no_spacing(folder: Path) -> list:
    _edit(_series_files(folder, 3)[0], PixelSpacing=None)
    return []


def _repeated_slice(folder: Path) -> list:
    """Series 4 acquired twice: a copy with its own series UID and number."""
    uid = pydicom.uid.generate_uid(entropy_srcs=["repeat"])
    dest = folder / "S040"
    dest.mkdir()
    for k, f in enumerate(_series_files(folder, 4)):
        ds = pydicom.dcmread(f)
        ds.SeriesInstanceUID, ds.SeriesNumber = uid, 40
        ds.SOPInstanceUID = pydicom.uid.generate_uid(entropy_srcs=["repeat", str(k)])
        ds.save_as(dest / f.name)
    return []


def _two_stacks(folder: Path) -> list:
    """The SA slices also exported as one multi-slice tagged series."""
    uid = pydicom.uid.generate_uid(entropy_srcs=["stack"])
    dest = folder / "S050"
    dest.mkdir()
    for number in (3, 4, 5, 6):
        for f in _series_files(folder, number):
            ds = pydicom.dcmread(f)
            ds.SeriesInstanceUID, ds.SeriesNumber = uid, 50
            ds.SOPInstanceUID = pydicom.uid.generate_uid(entropy_srcs=[str(f)])
            ds.save_as(dest / f"{number}{f.name}")
    return []


CHECKS = {
    "different frame counts": (_fewer_frames, "different numbers of frames"),
    "trigger times beyond half a frame": (_late_trigger, "more than half a frame"),
    "missing pixel spacing": (_no_spacing, "no PixelSpacing"),
    "duplicate position": (_repeated_slice, "same slice position"),
    "two candidate stacks": (_two_stacks, "candidate SA stacks"),
    "slices not parallel": (lambda f: ["--sa-series", "3,1"], "not parallel"),
    "uneven gaps": (lambda f: ["--sa-series", "3,4,6"], "uneven slice gaps"),
    "unknown series": (lambda f: ["--sa-series", "99"], "no such series"),
}


@pytest.mark.parametrize("case", list(CHECKS))
def test_checks_one_line_exit_2_nothing_written(tmp_path, study, case, capsys):
    make, message = CHECKS[case]
    folder = _copy(study["dicom"], tmp_path / "study")
    extra = make(folder)
    out = tmp_path / "never"
    assert _run(["dicom", folder, "--out", out, *extra]) == 2
    line = _one_line_error(capsys)
    assert message in line and str(folder) in line, line
    assert "--sa-series" in line or case in ("missing pixel spacing", "unknown series"), line
    assert not out.exists()
    assert not any(q.name.startswith(".never") for q in tmp_path.iterdir())


def test_sa_series_choice_resolves_duplicates(tmp_path, study):
    folder = _copy(study["dicom"], tmp_path / "study")
    _repeated_slice(folder)
    with pytest.raises(GeometryError, match="same slice position"):
        find_study(folder)
    s = find_study(folder, sa_series=["3", "40", "5", "6"])
    planes, _ = read_sa(s)
    ref, _ = read_sa(find_study(study["dicom"]))
    assert all(np.array_equal(a.images, b.images) for a, b in zip(planes, ref, strict=True))


def test_la_views_checked_against_sa_times(study):
    s = find_study(study["dicom"])
    _, times = read_sa(s)
    assert len(read_la_views(s, times)) == 2
    with pytest.raises(InputError, match="half a frame"):
        read_la_views(s, times + 0.6 * np.diff(times).mean())


def test_not_a_study(tmp_path):
    (tmp_path / "a").write_bytes(b"random bytes" * 10)
    with pytest.raises(InputError, match="no DICOM images"):
        scan_folder(tmp_path)
    with pytest.raises(InputError, match="not a folder"):
        scan_folder(tmp_path / "a")


def test_phantom_cli_dicom(tmp_path, monkeypatch):
    """``sdm phantom --dicom``: NIfTI and both DICOM folders with the same pixel data."""
    import sdm_logic.phantom as phantom_pkg

    monkeypatch.setattr(phantom_pkg, "simulate", lambda **kw: simulate(SMALL, seed=kw["seed"]))
    out = tmp_path / "ph"
    assert _run(["phantom", "--out", out, "--dicom"]) == 0
    sa = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "sa.nii.gz")))
    for folder in ("dicom", "dicom_enhanced"):
        planes, _ = read_sa(find_study(out / folder))
        assert np.array_equal(np.stack([p.images for p in planes], axis=1), sa)
    with pytest.raises(SDMError):
        write_dicom(simulate(SMALL), out / "dicom")  # exists
