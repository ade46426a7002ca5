"""End-to-end tests on the phantom: accuracy, outputs, CLI errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import pyvista as pv
import SimpleITK as sitk

from sdm_logic import CancelledError
from sdm_logic.cli import main
from sdm_logic.demo import score, truth_curves
from sdm_logic.phantom import simulate, write_phantom
from sdm_logic.pipeline import SDMParameters, analyze, compare_methods
from sdm_logic.results import write_result
from sdm_logic.strain import COMPONENTS


@pytest.fixture(scope="module")
def phantom():
    return simulate(seed=0)


@pytest.fixture(scope="module")
def results(phantom):
    return compare_methods(phantom.study)


@pytest.fixture(scope="module")
def phantom_files(tmp_path_factory, phantom):
    out = tmp_path_factory.mktemp("phantom") / "study"
    return write_phantom(phantom, out)


def test_default_phantom_accuracy(phantom, results):
    """Acceptance 2 of the pipeline issue, default phantom, automatic tracking, l1l2."""
    res = results["l1l2"]
    truth = truth_curves(phantom, res)
    s = score(phantom, res, truth)
    assert s["es_median_error_mm"] < 0.06
    assert abs(s["peak_Ecc_error"]) < 0.02
    assert abs(s["peak_Ell_error"]) < 0.03
    assert abs(s["peak_Err_error"]) < 0.07


def test_l1l2_beats_ldm_and_l1(phantom, results):
    """Acceptance 3: the ordering of the paper's Table 1 on the phantom."""
    truth = truth_curves(phantom, results["l1l2"])
    err = {m: score(phantom, r, truth)["mean_error_mm"] for m, r in results.items()}
    assert err["l1l2"] < err["ldm"]
    assert err["l1l2"] < err["l1"]


def test_default_phantom_quality_is_good(results):
    """Issue 14 item 4: the default phantom, every method, is a good study (no reasons)."""
    for method, res in results.items():
        q = res.quality
        assert (q.verdict, q.reasons) == ("good", []), method
        assert q.converged and q.lost_fraction.shape == (res.study.n_frames, len(q.planes))


def test_outputs_load_with_every_array(tmp_path, results):
    res = results["l1l2"]
    out = write_result(tmp_path / "run", res)
    files = sorted((out / "mesh").glob("frame_*.vtu"))
    assert len(files) == res.study.n_frames
    ed = pv.read(files[0]).points
    for f in (0, len(files) // 2):
        grid = pv.read(files[f])
        for name in ("Displacement", *COMPONENTS, "AHASegment", "ObservedPosition",
                     "OutlierMagnitude"):
            assert name in grid.point_data, name
        assert np.allclose(grid.point_data["Displacement"], grid.points - ed, atol=1e-5)
        assert str(grid.field_data["SPACE"][0]) == "LPS"
    for name in ("strain_curves.csv", "summary.json", "strain_curves.png", "bullseye.png",
                 "render_es.png", "mesh/frame.pvd", "endo/endo.pvd", "epi/epi.pvd"):
        assert (out / name).is_file(), name


def test_viewable_is_what_load_result_reads_back(tmp_path, results):
    """results.viewable (Slicer after a run) equals the folder read back (Slicer after a load)."""
    from sdm_logic.loaded import load_result
    from sdm_logic.results import frame_grids, viewable

    res = results["l1"]
    view, back = viewable(res), load_result(write_result(tmp_path / "run", res))
    assert view.name == back.name == res.study.name and len(view.grids) == res.study.n_frames
    np.testing.assert_array_equal(view.frame_times, back.frame_times)
    np.testing.assert_allclose(view.grids[3].points, res.positions[3])
    for got, want in zip((view.grids, *view.surfaces()), (back.grids, back.endo, back.epi),
                         strict=True):
        np.testing.assert_allclose(got[-1].points, want[-1].points, atol=1e-5)
        np.testing.assert_allclose(got[-1].point_data["Ecc"], want[-1].point_data["Ecc"],
                                   atol=1e-6)
    np.testing.assert_allclose(view.curves.values, back.curves.values, atol=1e-6)
    assert frame_grids(res)[0].n_cells == len(res.model.cells)


def test_progress_and_cancel(phantom):
    seen = []

    def progress(fraction, message):
        seen.append(fraction)
        return fraction < 0.5

    with pytest.raises(CancelledError):
        analyze(phantom.study, SDMParameters(), progress=progress)
    assert seen and max(seen) >= 0.5


def _run(argv) -> int:
    return main([str(a) for a in argv])


def test_cli_run_end_to_end(tmp_path, phantom_files):
    p = phantom_files
    out = tmp_path / "out"
    rc = _run(["run", "--sa", p["sa"], "--labels", p["sa_labels"],
               "--la", p["la1"], p["la2"], "--la-labels", p["la1_labels"], p["la2_labels"],
               "--out", out])
    assert rc == 0
    assert (out / "summary.json").is_file()
    # an existing non-empty folder needs --force
    rc = _run(["run", "--sa", p["sa"], "--labels", p["sa_labels"], "--out", out])
    assert rc == 2


def _bad_inputs(tmp_path: Path, p: dict) -> dict[str, list]:
    la_lab = sitk.ReadImage(str(p["la1_labels"]))
    three_d = tmp_path / "three_d.nii.gz"
    sitk.WriteImage(sitk.ReadImage(str(p["sa"]))[:, :, :, 0], str(three_d))
    no_myo = tmp_path / "no_myo.nii.gz"
    lab = sitk.ReadImage(str(p["sa_labels"]))
    arr = sitk.GetArrayFromImage(lab)
    arr[arr == 2] = 0
    img = sitk.GetImageFromArray(arr)
    img.CopyInformation(lab)
    sitk.WriteImage(img, str(no_myo))
    nan_img = tmp_path / "nan.nii.gz"
    sa = sitk.ReadImage(str(p["sa"]))
    a = sitk.GetArrayFromImage(sa)
    a[0, 0, 0, 0] = np.nan
    nimg = sitk.GetImageFromArray(a, isVector=False)
    nimg.CopyInformation(sa)
    sitk.WriteImage(nimg, str(nan_img))
    broken = tmp_path / "broken.nii.gz"
    broken.write_bytes(b"not an image")
    wrong_grid = tmp_path / "la_labels_as_sa.nii.gz"
    sitk.WriteImage(la_lab, str(wrong_grid))
    base = ["run", "--out", tmp_path / "never"]
    return {
        "labels on another grid": base + ["--sa", p["sa"], "--labels", wrong_grid],
        "no myocardium": base + ["--sa", p["sa"], "--labels", no_myo],
        "3D image": base + ["--sa", three_d, "--labels", p["sa_labels"]],
        "NaN": base + ["--sa", nan_img, "--labels", p["sa_labels"]],
        "unreadable": base + ["--sa", broken, "--labels", p["sa_labels"]],
        "missing": base + ["--sa", tmp_path / "nope.nii.gz", "--labels", p["sa_labels"]],
        "bad dense spacing": base + ["--sa", p["sa"], "--labels", p["sa_labels"],
                                     "--dense-spacing", "-0.3"],
    }


def test_cli_bad_inputs_one_line_exit_2(tmp_path, phantom_files, capsys):
    for case, argv in _bad_inputs(tmp_path, phantom_files).items():
        rc = _run(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, case
        errors = [line for line in err if "error:" in line]
        assert len(errors) == 1 and errors[0] == err[-1], (case, err)
        assert not (tmp_path / "never").exists(), case
        assert not any(q.name.startswith(".never") for q in tmp_path.iterdir()), case
