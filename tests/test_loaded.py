"""Reading an output folder back (``sdm_logic.loaded``), checked against the analytic result."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from sdm_logic.errors import InputError
from sdm_logic.loaded import load_result
from sdm_logic.vtkio import read_series, write_series

sys.path.insert(0, str(Path(__file__).resolve().parent))

from slicer_synthetic import COMPONENTS, SyntheticResult  # noqa: E402


def _write(folder: Path, result: SyntheticResult, *, endo_times=None) -> Path:
    endo, epi = result.surfaces()
    for sub, datasets, times in (("mesh", result.frame_grids(), result.frame_times),
                                 ("endo", endo, result.frame_times if endo_times is None
                                  else endo_times),
                                 ("epi", epi, result.frame_times)):
        (folder / sub).mkdir(parents=True)
        write_series(folder / sub, datasets, times, name="frame" if sub == "mesh" else sub)
    (folder / "summary.json").write_text(json.dumps({"study": "synthetic LV"}), encoding="utf-8")
    return folder


def test_load_result_gives_back_meshes_surfaces_and_curves(tmp_path):
    result = SyntheticResult(n_frames=5)
    loaded = load_result(_write(tmp_path / "out", result))
    assert loaded.name == "synthetic LV" and loaded.summary == {"study": "synthetic LV"}
    np.testing.assert_allclose(loaded.frame_times, result.frame_times)
    for got, want in zip(loaded.frame_grids(), result.frame_grids(), strict=True):
        np.testing.assert_allclose(got.points, want.points)
        for name in (*COMPONENTS, "Displacement", "AHASegment"):
            np.testing.assert_array_equal(got.point_data[name], want.point_data[name])
    for got, want in zip(loaded.surfaces(), result.surfaces(), strict=True):
        assert len(got) == len(want) == 5
        np.testing.assert_allclose(got[3].points, want[3].points)
    truth = result.curves  # sdm_logic.strain.curves of the analytic strain
    assert loaded.curves.labels == truth.labels
    np.testing.assert_allclose(loaded.curves.values, truth.values, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(loaded.curves.counts, truth.counts)
    np.testing.assert_array_equal(loaded.curves.peak_frame, truth.peak_frame)
    # independent of curves(): the mean Ecc of segment 4 in frame 2
    mean = result.strain["Ecc"][2, result.segments == 4].mean()
    assert loaded.curves.series("4")[2, COMPONENTS.index("Ecc")] == pytest.approx(mean)


def test_a_folder_without_summary_is_named_after_itself(tmp_path):
    folder = _write(tmp_path / "mouse 3", SyntheticResult(n_frames=3))
    (folder / "summary.json").unlink()
    assert load_result(folder).name == "mouse 3"


def test_bad_folders_are_refused_with_the_fix(tmp_path):
    with pytest.raises(InputError, match="no mesh/frame.pvd"):
        load_result(tmp_path)
    folder = _write(tmp_path / "mixed", SyntheticResult(n_frames=3), endo_times=[0.0, 0.1, 0.2])
    with pytest.raises(InputError, match="mixes two analyses"):
        load_result(folder)
    folder = _write(tmp_path / "partial", SyntheticResult(n_frames=3))
    (folder / "mesh" / "frame_001.vtu").unlink()
    with pytest.raises(InputError, match="copy the whole output folder"):
        read_series(folder / "mesh" / "frame.pvd")
    (folder / "mesh" / "frame.pvd").write_text("not xml", encoding="utf-8")
    with pytest.raises(InputError, match="not a ParaView .pvd"):
        load_result(folder)
