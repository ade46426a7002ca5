"""One output-folder policy for every command that writes a folder (``sdm_logic.folders``).

For each command the computation is replaced by a stand-in and its writer by
one that writes a file and then fails, so the test checks only the folder
policy: a failure mid-write leaves no folder (and no hidden temporary one),
an existing non-empty folder is refused before any work without ``--force``,
and a failure with ``--force`` leaves the existing folder as it was.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sdm_logic import cli
from sdm_logic.errors import OutputError
from sdm_logic.solver import METHODS


class _Recorder:
    """Stand-ins for one command; ``folders`` are where its writer was called."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.monkeypatch = monkeypatch
        self.folders: list[Path] = []
        self.computed = 0

    def compute(self, value=None):
        def fake(*args, **kwargs):
            self.computed += 1
            return value

        return fake

    def half_write(self, *args, **kwargs):
        folder = next(Path(a) for a in args if isinstance(a, Path))
        self.folders.append(folder)
        (folder / "half.txt").write_text("partial")
        raise OutputError("disk full (test)")


def _run(rec: _Recorder, dest: Path) -> list[str]:
    mp = rec.monkeypatch
    mp.setattr("sdm_logic.imageio.load_study", rec.compute(SimpleNamespace(la_planes=[0])))
    mp.setattr("sdm_logic.pipeline.analyze", rec.compute(SimpleNamespace(tag_geometry={})))
    mp.setattr("sdm_logic.results.write_result_into", rec.half_write)
    return ["run", "--sa", "sa.nii.gz", "--labels", "labels.nii.gz", "--out", dest]


def _phantom(rec: _Recorder, dest: Path) -> list[str]:
    rec.monkeypatch.setattr("sdm_logic.phantom.simulate", rec.compute())
    rec.monkeypatch.setattr("sdm_logic.phantom.write_phantom_into", rec.half_write)
    return ["phantom", "--out", dest]


def _cohort(rec: _Recorder, dest: Path) -> list[str]:
    """Study 0 is written whole, study 1 fails half-way."""
    phantom = SimpleNamespace(study=SimpleNamespace(rv_insertion=np.zeros(3)))

    def write(folder: Path, ph) -> dict[str, Path]:
        if folder.name != "study_000":
            rec.half_write(folder.parent)
        (folder / "sa.nii.gz").write_text("image")
        return {"sa": folder / "sa.nii.gz", "sa_labels": folder / "sa.nii.gz"}

    rec.monkeypatch.setattr("sdm_logic.batch.cohort.simulate", rec.compute(phantom))
    rec.monkeypatch.setattr("sdm_logic.batch.cohort.write_phantom_into", write)
    return ["phantom", "--out", dest, "--cohort", "3"]


def _demo(rec: _Recorder, dest: Path) -> list[str]:
    scores = {m: {"mean_error_mm": 1.0} for m in METHODS}
    analyzed = (None, {"l1l2": SimpleNamespace(curves=None)}, {"scores": scores, "truth": None})
    rec.monkeypatch.setattr("sdm_logic.demo._run_variant", rec.compute(analyzed))
    rec.monkeypatch.setattr("sdm_logic.demo.write_result_into", rec.half_write)
    return ["demo", "--out", dest, "--variants", "1"]


def _validate(rec: _Recorder, dest: Path) -> list[str]:
    rec.monkeypatch.setattr("sdm_logic.validation.run_validation", rec.compute())
    rec.monkeypatch.setattr("sdm_logic.validation.write_validation_into", rec.half_write)
    return ["validate", "--out", dest, "--samples", "2"]


def _dicom(rec: _Recorder, dest: Path) -> list[str]:
    rec.monkeypatch.setattr("sdm_logic.dicom.find_study", lambda folder, sa_series: None)
    rec.monkeypatch.setattr("sdm_logic.dicom.series_table", lambda study: "")
    rec.monkeypatch.setattr("sdm_logic.dicom.write_inputs", rec.half_write)
    return ["dicom", dest.parent, "--out", dest]


COMMANDS = {"run": _run, "phantom": _phantom, "phantom --cohort": _cohort, "demo": _demo,
            "validate": _validate, "dicom": _dicom}


def _hidden(parent: Path) -> list[Path]:
    return [p for p in parent.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_failure_mid_write_leaves_no_folder(command, tmp_path, monkeypatch):
    rec = _Recorder(monkeypatch)
    dest = tmp_path / "out" / "new"
    argv = COMMANDS[command](rec, dest)
    assert cli.main([str(a) for a in argv]) == 2
    (folder,) = rec.folders  # the writer ran once, in a temporary sibling of dest
    assert folder.parent == dest.parent and folder.name.startswith(".new.tmp-")
    assert not folder.exists() and not dest.exists()
    assert not (tmp_path / "out").exists()  # nor the parent it created


@pytest.mark.parametrize("command", COMMANDS)
def test_an_existing_folder_is_refused_without_force_and_kept_on_failure(
    command, tmp_path, monkeypatch, capsys
):
    rec = _Recorder(monkeypatch)
    dest = tmp_path / "old"
    dest.mkdir()
    (dest / "keep.txt").write_text("earlier run")
    argv = [str(a) for a in COMMANDS[command](rec, dest)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "--force" in err
    assert rec.computed == 0 and not rec.folders  # refused before any work (dicom: lists first)
    assert cli.main([*argv, "--force"]) == 2  # the writer fails mid-write
    assert len(rec.folders) == 1 and not rec.folders[0].exists()
    assert sorted(p.name for p in dest.iterdir()) == ["keep.txt"]
    assert (dest / "keep.txt").read_text() == "earlier run" and not _hidden(tmp_path)


def test_a_batch_study_that_fails_mid_write_keeps_its_earlier_folder(tmp_path, monkeypatch):
    """Batch replaces a study folder (``force``), atomically: a failure keeps the old one."""
    from sdm_logic.batch.cohort import CohortEntry
    from sdm_logic.batch.run import analyze_entry
    from sdm_logic.pipeline import SDMParameters

    rec = _Recorder(monkeypatch)
    _run(rec, tmp_path)
    entry = CohortEntry("s1", "normal", tmp_path / "sa.nii.gz", tmp_path / "labels.nii.gz")
    new, old = tmp_path / "studies" / "new", tmp_path / "studies" / "old"
    old.mkdir(parents=True)
    (old / "summary.json").write_text("{}")
    for dest in (new, old):
        outcome = analyze_entry(entry, SDMParameters(), dest)
        assert not outcome.ok and outcome.error_type == "OutputError"
    assert [f.exists() for f in rec.folders] == [False, False] and not new.exists()
    assert sorted(p.name for p in (tmp_path / "studies").iterdir()) == ["old"]
    assert [p.name for p in old.iterdir()] == ["summary.json"]
