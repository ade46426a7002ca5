"""``sdm batch``: one :func:`~sdm_logic.pipeline.analyze` per study as a ``dask.distributed`` task.

Output folder layout::

    studies/<study>/     the outputs of ``sdm run`` for that study (written atomically)
    failures.csv         study, error_type, message: the studies that failed in this run
    cohort_strain.csv    study, group, segment, component, peak, time_to_peak_s
    cohort.png           per-segment peak Ecc and Err by group

A study folder exists only complete: :func:`~sdm_logic.results.write_result`
fills a hidden temporary folder and renames it at the end, after
``summary.json``, its last file.  A rerun therefore skips every study whose
folder holds a readable ``summary.json`` and analyses the others (failed or
never run); hidden leftovers of a killed worker are removed first.

A study that raises is recorded in ``failures.csv`` (error type and a one-line
message) and does not stop the others.  A worker that dies mid-study is
replaced by the scheduler, which runs the study again on a live worker (up to
``distributed.scheduler.allowed-failures`` worker deaths per task);
``retries`` re-runs a task whose execution itself errored outside the
analysis (e.g. it could not be unpickled on a worker).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DependencyError, InputError, OutputError, ParameterError
from ..pipeline import SDMParameters
from .aggregate import collect_peaks, plot_cohort, read_summary, study_folder, write_cohort_strain
from .cohort import CohortEntry, read_cohort

__all__ = [
    "FAILURE_COLUMNS",
    "StudyOutcome",
    "BatchReport",
    "run_batch",
    "analyze_entry",
    "study_folder",
    "is_complete",
    "plan_batch",
    "remove_partial_outputs",
    "connect",
]

FAILURE_COLUMNS = ("study", "error_type", "message")
INSTALL_HINT = (
    "sdm batch needs dask.distributed, an optional dependency: install it with "
    "pip install 'sdm-logic[batch]' (or pip install 'dask[distributed]')"
)


@dataclass(frozen=True)
class StudyOutcome:
    """What happened to one study: ``ok``, or the error type and a one-line message."""

    study: str
    ok: bool
    seconds: float = 0.0
    error_type: str = ""
    message: str = ""


@dataclass
class BatchReport:
    """Result of :func:`run_batch`.

    Attributes
    ----------
    out_dir : Path
    analyzed : list of str
        Studies analyzed and written in this run.
    skipped : list of str
        Studies whose complete output existed already.
    failures : list of StudyOutcome
        Studies that failed in this run (also in ``failures.csv``).
    seconds : float
        Wall time of the run, s.
    files : dict of str to Path
        ``failures``, ``cohort_strain`` and (with at least one complete study) ``figure``.
    """

    out_dir: Path
    analyzed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failures: list[StudyOutcome] = field(default_factory=list)
    seconds: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)


def is_complete(folder: str | os.PathLike) -> bool:
    """Whether a study folder is complete: a readable ``summary.json`` (its last file)."""
    return read_summary(folder) is not None


def remove_partial_outputs(out_dir: str | os.PathLike, studies: Sequence[str]) -> list[Path]:
    """Remove hidden temporary folders that a killed run left for these studies.

    Returns
    -------
    list of Path
        The removed folders (``.<study>.tmp-*`` and ``.<study>.old-*``).
    """
    parent = Path(out_dir).absolute() / "studies"
    removed = []
    for study in studies:
        for pattern in (f".{study}.tmp-*", f".{study}.old-*"):
            for leftover in parent.glob(pattern):
                shutil.rmtree(leftover, ignore_errors=True)
                removed.append(leftover)
    return removed


def _jsonable_params(params: SDMParameters) -> dict:
    return json.loads(json.dumps(params.to_dict()))


def plan_batch(
    entries: Sequence[CohortEntry], out_dir: str | os.PathLike, params: SDMParameters
) -> tuple[list[CohortEntry], list[str]]:
    """Split a cohort into studies to analyze and studies already complete.

    Returns
    -------
    todo : list of CohortEntry
        Studies without a complete output folder.
    skipped : list of str
        Studies with one.

    Raises
    ------
    OutputError
        If a complete output was computed with other parameters than ``params``
        (mixing them in one cohort table would be wrong).
    """
    wanted = _jsonable_params(params)
    todo, skipped = [], []
    for entry in entries:
        summary = read_summary(study_folder(out_dir, entry.study))
        if summary is None:
            todo.append(entry)
        elif summary.get("parameters") != wanted:
            raise OutputError(
                f"{study_folder(out_dir, entry.study)} was computed with parameters "
                f"{summary.get('parameters')}, not {wanted}; use another --out for these "
                "parameters (or delete that folder)"
            )
        else:
            skipped.append(entry.study)
    return todo, skipped


def _one_line(exc: BaseException, limit: int = 400) -> str:
    text = " ".join(str(exc).split()) or repr(exc)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def analyze_entry(
    entry: CohortEntry, params: SDMParameters, dest: str | os.PathLike
) -> StudyOutcome:
    """Read, analyze and write one study (the task that runs on a worker).

    Any exception of the study is caught and returned as a failed
    :class:`StudyOutcome`, so one bad study never stops the cohort.
    """
    from ..imageio import load_study
    from ..pipeline import analyze
    from ..results import write_result

    t0 = time.perf_counter()
    try:
        study = load_study(
            entry.sa, entry.sa_labels, la=entry.la, la_labels=entry.la_labels,
            rv_insertion=None if entry.rv_insertion is None else np.array(entry.rv_insertion),
            name=entry.study,
        )
        write_result(dest, analyze(study, params), force=True)
    except Exception as exc:  # isolate every failure of one study
        return StudyOutcome(
            entry.study, False, time.perf_counter() - t0, type(exc).__name__, _one_line(exc)
        )
    return StudyOutcome(entry.study, True, time.perf_counter() - t0)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise DependencyError(INSTALL_HINT) from None
    return distributed


@contextlib.contextmanager
def connect(scheduler: str | None = None, *, workers: int = 2, timeout: float = 10.0) -> Iterator:
    """A ``distributed.Client``: on an existing scheduler, or on a new local cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); default a
        ``LocalCluster`` on 127.0.0.1 with ``workers`` single-threaded worker processes.
    workers : int, default 2
        Worker processes of the local cluster.
    timeout : float, default 10
        Seconds to wait for the scheduler, s.
    """
    distributed = _distributed()
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                f"--scheduler {scheduler}: cannot connect ({_one_line(exc)}); start one with "
                "'dask scheduler' and workers with 'dask worker ADDRESS', or omit --scheduler "
                "for a local cluster"
            ) from None
        with client:
            yield client
        return
    if not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"--workers must be an integer >= 1, got {workers!r}")
    with (
        distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            scheduler_port=0, dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def _write_failures(path: Path, failures: Sequence[StudyOutcome]) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(FAILURE_COLUMNS)
        writer.writerows((f.study, f.error_type, f.message) for f in failures)
    os.replace(tmp, path)
    return path


def _run_tasks(client, todo, params, out_dir, retries, progress) -> list[StudyOutcome]:
    distributed = _distributed()
    tag = uuid.uuid4().hex[:8]
    futures = {
        client.submit(
            analyze_entry, entry, params, str(study_folder(out_dir, entry.study)),
            key=f"sdm-batch-{entry.study}-{tag}", retries=retries, pure=False,
        ): entry.study
        for entry in todo
    }
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(futures), desc="sdm batch", unit="study")
    outcomes = []
    try:
        for fut in distributed.as_completed(futures):
            try:
                outcome = fut.result()
            except Exception as exc:  # the task itself was lost (e.g. KilledWorker)
                outcome = StudyOutcome(futures[fut], False, 0.0, type(exc).__name__,
                                       _one_line(exc))
            outcomes.append(outcome)
            if bar is not None:
                bar.set_postfix(failed=sum(not o.ok for o in outcomes), refresh=False)
                bar.update()
    finally:
        if bar is not None:
            bar.close()
    return outcomes


def run_batch(
    cohort: str | os.PathLike | Sequence[CohortEntry],
    out_dir: str | os.PathLike,
    params: SDMParameters | None = None,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    retries: int = 2,
    timeout: float = 10.0,
    progress: bool = False,
) -> BatchReport:
    """Analyze every study of a cohort on ``dask.distributed`` and aggregate the peaks.

    Parameters
    ----------
    cohort : path or sequence of CohortEntry
        ``cohort.csv`` (:mod:`sdm_logic.batch.cohort`) or its entries.
    out_dir : path
        Output folder (module docstring); reruns into it skip complete studies.
    params : SDMParameters, optional
        Analysis parameters, the same for every study.
    scheduler : str, optional
        Address of an existing Dask scheduler; default a local cluster.
    workers : int, default 2
        Worker processes of the local cluster (ignored with ``scheduler``).
    retries : int, default 2
        Automatic retries of a task whose execution errored.
    timeout : float, default 10
        Seconds to wait for the ``scheduler``, s.
    progress : bool, default False
        Show a tqdm bar over completed studies.

    Returns
    -------
    BatchReport

    Raises
    ------
    InputError
        Bad cohort table or unreachable scheduler.
    OutputError
        ``out_dir`` holds results of other parameters, or cannot be written.
    DependencyError
        ``dask.distributed`` is not installed.
    """
    t0 = time.perf_counter()
    params = params or SDMParameters()
    entries = read_cohort(cohort) if isinstance(cohort, (str, os.PathLike)) else list(cohort)
    if not isinstance(retries, int) or retries < 0:
        raise ParameterError(f"retries must be an integer >= 0, got {retries!r}")
    out = Path(out_dir).absolute()
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; choose a folder")
    try:
        (out / "studies").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create it ({exc.strerror})") from None
    todo, skipped = plan_batch(entries, out, params)
    remove_partial_outputs(out, [e.study for e in todo])
    outcomes: list[StudyOutcome] = []
    if todo:
        with connect(scheduler, workers=workers, timeout=timeout) as client:
            outcomes = _run_tasks(client, todo, params, out, retries, progress)
        remove_partial_outputs(out, [e.study for e in todo])
    order = {e.study: k for k, e in enumerate(entries)}
    failures = sorted((o for o in outcomes if not o.ok), key=lambda o: order[o.study])
    report = BatchReport(
        out_dir=out,
        analyzed=sorted((o.study for o in outcomes if o.ok), key=order.__getitem__),
        skipped=skipped,
        failures=failures,
    )
    report.files["failures"] = _write_failures(out / "failures.csv", failures)
    rows = collect_peaks(out, entries)
    report.files["cohort_strain"] = write_cohort_strain(out / "cohort_strain.csv", rows)
    if rows:
        report.files["figure"] = plot_cohort(out / "cohort.png", rows)
    report.seconds = time.perf_counter() - t0
    return report
