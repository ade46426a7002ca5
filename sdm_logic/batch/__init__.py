"""Cohort analysis at scale: phantom cohorts, ``sdm batch`` on ``dask.distributed``, aggregation.

- :mod:`.cohort` - the ``cohort.csv`` table (:func:`read_cohort`) and phantom
  cohorts with infarcts (:func:`write_cohort`).
- :mod:`.run` - :func:`run_batch`: one :func:`~sdm_logic.pipeline.analyze` per
  study as a Dask task, atomic per-study outputs, ``failures.csv``, resumable.
- :mod:`.aggregate` - ``cohort_strain.csv`` and ``cohort.png``.

``dask[distributed]`` is an optional dependency (``pip install 'sdm-logic[batch]'``);
only :func:`run_batch` needs it.
"""

from .aggregate import PEAK_COLUMNS, collect_peaks, plot_cohort, read_cohort_strain
from .cohort import COHORT_COLUMNS, CohortEntry, cohort_groups, read_cohort, write_cohort
from .run import FAILURE_COLUMNS, BatchReport, StudyOutcome, run_batch

__all__ = [
    "COHORT_COLUMNS",
    "CohortEntry",
    "read_cohort",
    "write_cohort",
    "cohort_groups",
    "FAILURE_COLUMNS",
    "StudyOutcome",
    "BatchReport",
    "run_batch",
    "PEAK_COLUMNS",
    "collect_peaks",
    "read_cohort_strain",
    "plot_cohort",
]
