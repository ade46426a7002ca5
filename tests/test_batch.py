"""Tests of cohort tables, ``sdm batch`` on dask.distributed and the cohort aggregation."""

from __future__ import annotations

import csv
import functools
import gzip
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from sdm_logic import batch
from sdm_logic.batch import (
    PEAK_COLUMNS,
    CohortEntry,
    cohort_groups,
    collect_peaks,
    plot_cohort,
    read_cohort,
    read_cohort_strain,
    run_batch,
)
from sdm_logic.batch.aggregate import study_folder, write_cohort_strain
from sdm_logic.batch.run import is_complete, plan_batch, remove_partial_outputs
from sdm_logic.cli import main
from sdm_logic.errors import DependencyError, InputError, OutputError, ParameterError
from sdm_logic.phantom import PhantomParameters
from sdm_logic.pipeline import SDMParameters
from sdm_logic.strain import COMPONENTS, aha_segments

distributed = pytest.importorskip("distributed")

#: The reduced phantom of these tests: fewer frames, everything else the mouse study.
SMALL = PhantomParameters(n_frames=8)


# ----------------------------------------------------------------------------- helpers
def _write_table(path: Path, rows: list[dict], header=None) -> Path:
    header = header or list(rows[0])
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    return path


def _fake_summary(folder: Path, params: SDMParameters, peak: float) -> None:
    """A summary.json in the layout of ``results.summary_of`` (what aggregation reads)."""
    labels = ["global", "mid", *map(str, range(1, 18))]
    peaks = {
        lab: {c: {"peak": peak * (k + 1) if lab != "17" else None, "frame": 3,
                  "time_to_peak_s": 0.045} for k, c in enumerate(COMPONENTS)}
        for lab in labels
    }
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"parameters": params.to_dict(),
                                                     "peaks": peaks}))


def _read_curves(path: Path) -> np.ndarray:
    with open(path, newline="") as fh:
        return np.array([float(r["value"]) for r in csv.DictReader(fh)])


def _corrupt_copies(src: CohortEntry, root: Path) -> list[dict]:
    """Rows of three broken copies of a study: truncated .nii.gz, garbage .nii, missing file."""
    rows = []
    for name, make in (
        ("truncated", lambda p: p.write_bytes(src.sa.read_bytes()[: src.sa.stat().st_size // 3])),
        ("garbage", lambda p: p.write_bytes(b"not an image\n" * 100)),
        ("missing", None),
    ):
        folder = root / name
        folder.mkdir()
        sa = folder / ("sa.nii" if name == "garbage" else "sa.nii.gz")
        if make is not None:
            make(sa)
        rows.append({"study": name, "group": "normal", "sa": str(sa),
                     "sa_labels": str(src.sa_labels), "la": "", "la_labels": ""})
    return rows


# ----------------------------------------------------------------------------- tables
def test_cohort_groups_spread_infarcts_evenly():
    assert cohort_groups(4, 0.5) == ["normal", "infarct", "normal", "infarct"]
    assert cohort_groups(8, 0.5).count("infarct") == 4
    assert cohort_groups(3, 0.0) == ["normal"] * 3
    assert cohort_groups(3, 1.0) == ["infarct"] * 3
    with pytest.raises(ParameterError, match="--cohort"):
        cohort_groups(0, 0.5)
    with pytest.raises(ParameterError, match="--infarct-fraction"):
        cohort_groups(4, 1.5)


def test_read_cohort_paths_relative_to_the_table(tmp_path):
    (tmp_path / "sub").mkdir()
    table = _write_table(tmp_path / "sub" / "cohort.csv", [
        {"study": "a", "group": "normal", "sa": "a/sa.nii.gz", "sa_labels": "/abs/lab.nii.gz",
         "la": "a/la1.nii.gz; a/la2.nii.gz", "la_labels": "a/l1.nii.gz;a/l2.nii.gz",
         "rv_insertion": "1.5 -2 3e-1"},
        {"study": "b.2", "group": "infarct", "sa": "b/sa.nii.gz", "sa_labels": "b/lab.nii.gz",
         "la": "", "la_labels": "", "rv_insertion": ""},
    ])
    a, b = read_cohort(table)
    assert a.sa == tmp_path / "sub" / "a" / "sa.nii.gz"
    assert a.sa_labels == Path("/abs/lab.nii.gz")
    assert a.la == (tmp_path / "sub/a/la1.nii.gz", tmp_path / "sub/a/la2.nii.gz")
    assert a.rv_insertion == (1.5, -2.0, 0.3)
    assert (b.la, b.rv_insertion, b.group) == ((), None, "infarct")
    assert a.run_arguments()[-2:] == ["--rv-insertion", "1.5,-2.0,0.3"]


@pytest.mark.parametrize(
    ("rows", "header", "match"),
    [
        ([{"study": "a", "sa": "x", "sa_labels": "y"}], None, r"missing column.*group"),
        ([], ["study", "group", "sa", "sa_labels"], "has no studies"),
        ([{"study": "a", "group": "n", "sa": "x", "sa_labels": "y"}] * 2, None, "appears twice"),
        ([{"study": "../up", "group": "n", "sa": "x", "sa_labels": "y"}], None, "study id"),
        ([{"study": "a", "group": "", "sa": "x", "sa_labels": "y"}], None, "row 2: empty group"),
        ([{"study": "a", "group": "n", "sa": "x", "sa_labels": "y", "rv_insertion": "1 2"}],
         None, "rv_insertion"),
        ([{"study": "a", "group": "n", "sa": "x", "sa_labels": "y", "la": "p;q",
           "la_labels": "r"}], None, "2 long-axis images but 1 label maps"),
    ],
    ids=["no-group", "empty", "duplicate", "unsafe-id", "empty-cell", "bad-rv", "la-mismatch"],
)
def test_read_cohort_rejects_bad_tables(tmp_path, rows, header, match):
    table = _write_table(tmp_path / "cohort.csv", rows, header)
    with pytest.raises(InputError, match=match):
        read_cohort(table)


def test_read_cohort_missing_table(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_cohort(tmp_path / "nope.csv")


def test_phantom_cohort_cli_argument_errors(tmp_path, capsys):
    assert main(["phantom", "--out", str(tmp_path / "x"), "--infarct-fraction", "0.5"]) == 2
    assert "--infarct-fraction needs --cohort" in capsys.readouterr().err
    assert main(["phantom", "--out", str(tmp_path / "x"), "--cohort", "0"]) == 2
    assert "--cohort must be" in capsys.readouterr().err


# ----------------------------------------------------------------------------- resumability
def test_plan_skips_complete_and_removes_leftovers(tmp_path):
    params = SDMParameters()
    entries = [CohortEntry(s, "normal", tmp_path / "sa", tmp_path / "lab") for s in "abc"]
    _fake_summary(study_folder(tmp_path, "a"), params, -0.1)
    (study_folder(tmp_path, "b")).mkdir()  # not written by us: no summary.json
    leftover = tmp_path / "studies" / ".c.tmp-1234"  # what a killed worker leaves
    (leftover / "mesh").mkdir(parents=True)
    todo, skipped = plan_batch(entries, tmp_path, params)
    assert [e.study for e in todo] == ["b", "c"] and skipped == ["a"]
    assert is_complete(study_folder(tmp_path, "a")) and not is_complete(study_folder(tmp_path, "b"))
    assert remove_partial_outputs(tmp_path, ["b", "c"]) == [leftover]
    assert not leftover.exists() and study_folder(tmp_path, "a").is_dir()
    with pytest.raises(OutputError, match="other --out|another --out"):
        plan_batch(entries, tmp_path, SDMParameters(method="ldm"))


# ----------------------------------------------------------------------------- aggregation
def test_aggregation_of_result_rows(tmp_path):
    params = SDMParameters()
    entries = [CohortEntry("n1", "normal", tmp_path, tmp_path),
               CohortEntry("i1", "infarct", tmp_path, tmp_path),
               CohortEntry("gone", "infarct", tmp_path, tmp_path)]  # no output: not aggregated
    _fake_summary(study_folder(tmp_path, "n1"), params, -0.15)
    _fake_summary(study_folder(tmp_path, "i1"), params, -0.05)
    rows = collect_peaks(tmp_path, entries)
    assert len(rows) == 2 * 19 * 6
    assert {r["study"] for r in rows} == {"n1", "i1"}
    ecc = {(r["study"], r["segment"]): r["peak"] for r in rows if r["component"] == "Ecc"}
    assert ecc["n1", "7"] == pytest.approx(-0.30, abs=1e-15)
    assert ecc["i1", "global"] == pytest.approx(-0.10, abs=1e-15)
    assert np.isnan(ecc["i1", "17"])
    path = write_cohort_strain(tmp_path / "cohort_strain.csv", rows)
    back = read_cohort_strain(path)
    assert list(back[0]) == list(PEAK_COLUMNS)
    for a, b in zip(rows, back, strict=True):
        assert a["peak"] == b["peak"] or (np.isnan(a["peak"]) and np.isnan(b["peak"]))
    png = plot_cohort(tmp_path / "cohort.png", rows)
    assert png.stat().st_size > 10_000


# ----------------------------------------------------------------------------- dask side
def test_missing_dask_says_how_to_install(tmp_path, monkeypatch):
    entries = [CohortEntry("a", "normal", tmp_path / "sa", tmp_path / "lab")]
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(DependencyError, match=r"pip install 'sdm-logic\[batch\]'"):
        run_batch(entries, tmp_path / "out")


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    entries = [CohortEntry("a", "normal", tmp_path / "sa", tmp_path / "lab")]
    with pytest.raises(InputError, match="--scheduler tcp://127.0.0.1:9: cannot connect"):
        run_batch(entries, tmp_path / "out", scheduler="tcp://127.0.0.1:9", timeout=1.0)


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes on loopback, as ``sdm batch`` starts them."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        scheduler_port=0, dashboard_address=None,
    ) as c:
        yield c


def test_broken_studies_land_in_failures_csv(tmp_path, capsys, cluster):
    """Corrupt, garbage and missing inputs: one failures.csv row each, nothing written."""
    source = tmp_path / "source"
    source.mkdir()
    sa = source / "sa.nii.gz"
    with gzip.open(sa, "wb") as fh:
        fh.write(os.urandom(400_000))  # a whole gzip stream, to be truncated
    src = CohortEntry("src", "normal", sa, source / "lab.nii.gz")
    table = _write_table(tmp_path / "cohort.csv", _corrupt_copies(src, tmp_path))
    out = tmp_path / "out"
    assert main(["batch", str(table), "--out", str(out), "--scheduler",
                 cluster.scheduler_address]) == 1
    with open(out / "failures.csv", newline="") as fh:
        fails = {r["study"]: r for r in csv.DictReader(fh)}
    assert set(fails) == {"truncated", "garbage", "missing"}
    assert all(r["error_type"] == "InputError" for r in fails.values())
    assert "corrupt or truncated gzip file" in fails["truncated"]["message"]
    assert str(tmp_path / "truncated" / "sa.nii.gz") in fails["truncated"]["message"]
    assert str(tmp_path / "garbage" / "sa.nii") in fails["garbage"]["message"]
    assert "does not exist" in fails["missing"]["message"]
    assert all("\n" not in r["message"] for r in fails.values())
    assert not any((out / "studies").iterdir())
    assert "3 failed" in capsys.readouterr().out


# ----------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """``sdm phantom --cohort 2 --infarct-fraction 0.5`` on the reduced phantom."""
    out = tmp_path_factory.mktemp("cohort") / "phantoms"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(batch, "write_cohort", functools.partial(batch.write_cohort, base=SMALL))
        assert main(["phantom", "--cohort", "2", "--infarct-fraction", "0.5", "--seed", "3",
                     "--out", str(out)]) == 0
    return out / "cohort.csv"


def _executing(client) -> dict[str, int]:
    """Worker address -> number of tasks it is executing right now."""
    return client.run(lambda dask_worker: len(dask_worker.state.executing))


@pytest.fixture(scope="module")
def killed_run(cohort, cluster, tmp_path_factory):
    """The cohort plus a corrupt study, batch-run while one worker is killed mid-study."""
    import psutil

    root = tmp_path_factory.mktemp("batch")
    entries = read_cohort(cohort)
    with open(cohort, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for key in ("sa", "sa_labels", "la", "la_labels"):
            r[key] = ";".join(str(cohort.parent / p) for p in r[key].split(";"))
    bad = _corrupt_copies(entries[0], root)[0]
    table = _write_table(root / "cohort.csv", [*rows, {**bad, "rv_insertion": ""}])
    out = root / "out"
    box = {}  # the CLI, so that parameters are those of `sdm run` (same option defaults)
    runner = threading.Thread(target=lambda: box.update(code=main(
        ["batch", str(table), "--out", str(out), "--scheduler", cluster.scheduler_address])))
    with distributed.Client(cluster) as client:
        runner.start()
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and sum(_executing(client).values()) < 2:
            time.sleep(0.2)
        time.sleep(2.0)  # well inside the analysis (> 10 s per study)
        busy = [a for a, n in _executing(client).items() if n]
        assert busy, "no study was running"
        victim = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        complete_at_kill = [is_complete(study_folder(out, e.study)) for e in entries]
        psutil.Process(victim).kill()
        runner.join(timeout=600)
    assert not runner.is_alive()
    return {"code": box["code"], "out": out, "entries": entries,
            "complete_at_kill": complete_at_kill, "victim": victim}


@pytest.mark.slow
def test_killed_worker_still_yields_a_complete_cohort(killed_run):
    out = killed_run["out"]
    assert not any(killed_run["complete_at_kill"])  # the kill hit the cohort mid-run
    assert not psutil_alive(killed_run["victim"])
    assert killed_run["code"] == 1  # the corrupt study failed, nothing else
    with open(out / "failures.csv", newline="") as fh:
        assert [r["study"] for r in csv.DictReader(fh)] == ["truncated"]
    leftovers = [p.name for p in (out / "studies").iterdir() if p.name.startswith(".")]
    assert leftovers == []
    for e in killed_run["entries"]:
        folder = study_folder(out, e.study)
        assert is_complete(folder)
        frames = sorted((folder / "mesh").glob("frame_*.vtu"))
        assert len(frames) == SMALL.n_frames
        for f in frames:
            assert "Ecc" in pv.read(f).point_data


def psutil_alive(pid: int) -> bool:
    import psutil

    return psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE


@pytest.mark.slow
def test_corrupt_study_isolated_with_clear_message(killed_run):
    with open(killed_run["out"] / "failures.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["study"] == "truncated" and row["error_type"] == "InputError"
    assert "truncated" in row["message"] and "sa.nii.gz" in row["message"]


@pytest.mark.slow
def test_batch_equals_serial_sdm_run(killed_run, tmp_path):
    """Acceptance 1: ``sdm run`` numbers to 1e-9 (infarct study; the benchmark checks all)."""
    for e in [e for e in killed_run["entries"] if e.group == "infarct"]:
        serial = tmp_path / e.study
        assert main(["run", *e.run_arguments(), "--out", str(serial)]) == 0
        ours = study_folder(killed_run["out"], e.study)
        a, b = _read_curves(serial / "strain_curves.csv"), _read_curves(ours / "strain_curves.csv")
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
        assert np.nanmax(np.abs(a - b)) <= 1e-9
        pa = json.loads((serial / "summary.json").read_text())["peaks"]
        pb = json.loads((ours / "summary.json").read_text())["peaks"]
        for seg in pa:
            for comp in COMPONENTS:
                x, y = pa[seg][comp]["peak"], pb[seg][comp]["peak"]
                assert (x is None and y is None) or abs(x - y) <= 1e-9
        for fa, fb in zip(sorted((serial / "mesh").glob("*.vtu")),
                          sorted((ours / "mesh").glob("*.vtu")), strict=True):
            ga, gb = pv.read(fa), pv.read(fb)
            assert np.max(np.abs(ga.points - gb.points)) <= 1e-9
            for name in COMPONENTS:
                assert np.max(np.abs(ga.point_data[name] - gb.point_data[name])) <= 1e-9


def _infarct_segments(study_dir: Path) -> tuple[list[str], list[str]]:
    """AHA segments of the infarct core (mean contractility < 0.5) and remote ones (> 0.95)."""
    gt = np.load(study_dir / "ground_truth.npz")
    seg = aha_segments(gt["points"], gt["apex"], gt["base_center"], gt["long_axis"],
                       rv_insertion=gt["rv_insertion"])
    mean = {s: gt["contractility"][seg == s].mean() for s in range(1, 17)}
    return ([str(s) for s, c in mean.items() if c < 0.5],
            [str(s) for s, c in mean.items() if c > 0.95])


@pytest.mark.slow
def test_infarct_segments_have_reduced_peak_ecc(killed_run, cohort):
    """Acceptance 2: the biology, from the batch's own cohort_strain.csv."""
    out = killed_run["out"]
    rows = read_cohort_strain(out / "cohort_strain.csv")
    group = {e.study: e.group for e in killed_run["entries"]}
    (inf,) = [s for s, g in group.items() if g == "infarct"]
    (nor,) = [s for s, g in group.items() if g == "normal"]
    core, remote = _infarct_segments(cohort.parent / inf)
    assert len(core) >= 2
    ecc = {(r["study"], r["segment"]): r["peak"] for r in rows if r["component"] == "Ecc"}
    ratio = {s: ecc[inf, s] / ecc[nor, s] for s in core + remote}
    assert all(ecc[nor, s] < -0.08 for s in core)  # normal shortening (truth about -0.15)
    # truth: the core does not shorten at all; the model's smoothness blurs it toward the border
    assert np.mean([ratio[s] for s in core]) < 0.5, ratio
    assert all(ratio[s] < 0.7 for s in core), ratio
    assert np.mean([ratio[s] for s in remote]) > 0.7, ratio
    assert (out / "cohort.png").stat().st_size > 10_000


@pytest.mark.slow
def test_rerun_skips_complete_studies(killed_run, capsys):
    out = killed_run["out"]
    stamps = {e.study: (study_folder(out, e.study) / "summary.json").stat().st_mtime_ns
              for e in killed_run["entries"]}
    table = out.parent / "cohort.csv"
    assert main(["batch", str(table), "--out", str(out), "--workers", "1"]) == 1
    assert "0 analyzed, 2 already complete, 1 failed" in capsys.readouterr().out
    for study, stamp in stamps.items():
        assert (study_folder(out, study) / "summary.json").stat().st_mtime_ns == stamp
    with open(out / "failures.csv", newline="") as fh:
        assert [r["study"] for r in csv.DictReader(fh)] == ["truncated"]
    assert main(["batch", str(table), "--out", str(out), "--method", "ldm"]) == 2
    assert "computed with parameters" in capsys.readouterr().err
