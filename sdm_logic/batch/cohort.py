"""Cohort tables (``cohort.csv``): reading them, and writing phantom cohorts.

A cohort table has one row per study and the columns

``study``
    Study id: letters, digits, ``.``, ``_`` or ``-`` (it names the output folder).
``group``
    Group label, e.g. ``normal`` or ``infarct``.
``sa``, ``sa_labels``
    Short-axis 4D image and its ED label map.
``la``, ``la_labels`` (optional)
    Long-axis 4D images and their ED label maps, ``;``-separated, same order.
``rv_insertion`` (optional)
    Anterior RV insertion point ``x y z`` (mm, LPS); empty = default.

Relative paths are relative to the folder of the table.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass, fields, replace
from pathlib import Path

from ..errors import InputError, ParameterError
from ..folders import atomic_output_dir
from ..phantom import PhantomParameters, simulate, variant_parameters, write_phantom_into

__all__ = [
    "COHORT_COLUMNS", "CohortEntry", "read_cohort", "write_cohort", "cohort_groups",
]

#: Columns of ``cohort.csv`` as written; ``la``, ``la_labels`` and ``rv_insertion`` are optional.
COHORT_COLUMNS = ("study", "group", "sa", "sa_labels", "la", "la_labels", "rv_insertion")
_REQUIRED = COHORT_COLUMNS[:4]
_STUDY_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


@dataclass(frozen=True)
class CohortEntry:
    """One study of a cohort.

    Attributes
    ----------
    study : str
        Study id (names its output folder).
    group : str
        Group label.
    sa, sa_labels : Path
        Absolute paths of the SA image and its ED label map.
    la, la_labels : tuple of Path
        Absolute paths of the LA images and their label maps.
    rv_insertion : tuple of 3 float or None
        Anterior RV insertion point, mm LPS.
    """

    study: str
    group: str
    sa: Path
    sa_labels: Path
    la: tuple[Path, ...] = ()
    la_labels: tuple[Path, ...] = ()
    rv_insertion: tuple[float, float, float] | None = None

    @property
    def files(self) -> tuple[Path, ...]:
        """Every input file of the study."""
        return (self.sa, self.sa_labels, *self.la, *self.la_labels)

    def run_arguments(self) -> list[str]:
        """The ``sdm run`` arguments that analyze this study alone (without ``--out``)."""
        args = ["--sa", str(self.sa), "--labels", str(self.sa_labels)]
        if self.la:
            args += ["--la", *map(str, self.la), "--la-labels", *map(str, self.la_labels)]
        if self.rv_insertion is not None:
            args += ["--rv-insertion", ",".join(repr(v) for v in self.rv_insertion)]
        return args


def _split_paths(value: str, root: Path) -> tuple[Path, ...]:
    return tuple((root / p.strip()).absolute() for p in value.split(";") if p.strip())


def _parse_point(value: str, where: str) -> tuple[float, float, float] | None:
    if not value.strip():
        return None
    try:
        xyz = tuple(float(v) for v in value.replace(",", " ").split())
    except ValueError:
        xyz = ()
    if len(xyz) != 3 or not all(map(math.isfinite, xyz)):
        raise InputError(f"{where}: rv_insertion must be 'x y z' in mm (LPS), got {value!r}")
    return xyz


def _entry(row: dict[str, str], root: Path, where: str) -> CohortEntry:
    values = {k: (row.get(k) or "").strip() for k in COHORT_COLUMNS}
    empty = [k for k in _REQUIRED if not values[k]]
    if empty:
        raise InputError(f"{where}: empty {', '.join(empty)}; every study needs {_REQUIRED}")
    if not _STUDY_ID.fullmatch(values["study"]):
        raise InputError(
            f"{where}: study id {values['study']!r} must use only letters, digits, '.', '_' "
            "or '-' and start with a letter or digit (it names the output folder)"
        )
    la = _split_paths(values["la"], root)
    la_labels = _split_paths(values["la_labels"], root)
    if len(la) != len(la_labels):
        raise InputError(
            f"{where}: {len(la)} long-axis images but {len(la_labels)} label maps; give one "
            "';'-separated label map per long-axis image, in the same order"
        )
    return CohortEntry(
        study=values["study"],
        group=values["group"],
        sa=(root / values["sa"]).absolute(),
        sa_labels=(root / values["sa_labels"]).absolute(),
        la=la,
        la_labels=la_labels,
        rv_insertion=_parse_point(values["rv_insertion"], where),
    )


def read_cohort(path: str | os.PathLike) -> list[CohortEntry]:
    """Read a cohort table.

    Only the table itself is checked here; a missing or unreadable image is
    an error of that study alone, found when it is analyzed.

    Parameters
    ----------
    path : path
        ``cohort.csv`` (columns: module docstring).

    Returns
    -------
    list of CohortEntry
        In table order.

    Raises
    ------
    InputError
        If the file cannot be read, misses a required column, has no rows,
        an invalid or repeated study id, or a malformed cell (naming the row).
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in reader.fieldnames or []]
            reader.fieldnames = header
            rows = list(reader)
    except OSError as exc:
        raise InputError(f"cohort table {path}: cannot read it ({exc.strerror})") from None
    except (csv.Error, UnicodeDecodeError) as exc:
        raise InputError(f"cohort table {path}: not a CSV table ({exc})") from None
    missing = [c for c in _REQUIRED if c not in header]
    if missing:
        raise InputError(
            f"cohort table {path}: missing column(s) {missing}; the header needs "
            f"{', '.join(_REQUIRED)} (optional: la, la_labels, rv_insertion)"
        )
    root = path.absolute().parent
    entries = [_entry(row, root, f"{path} row {k}") for k, row in enumerate(rows, start=2)]
    if not entries:
        raise InputError(f"cohort table {path}: has no studies")
    seen: set[str] = set()
    for e in entries:
        if e.study in seen:
            raise InputError(f"cohort table {path}: study id {e.study!r} appears twice")
        seen.add(e.study)
    return entries


def cohort_groups(n: int, infarct_fraction: float) -> list[str]:
    """Group labels of a phantom cohort: ``floor(n * infarct_fraction)`` infarcts, spread evenly.

    Study ``k`` is an infarct when ``floor((k + 1) f) > floor(k f)``, so the
    two groups alternate for ``f = 0.5`` (normal, infarct, normal, ...).
    """
    if not isinstance(n, int) or n < 1:
        raise ParameterError(f"--cohort must be a number of studies >= 1, got {n!r}")
    if not 0 <= infarct_fraction <= 1:
        raise ParameterError(f"--infarct-fraction must be in [0, 1], got {infarct_fraction}")
    return [
        "infarct" if math.floor((k + 1) * infarct_fraction) > math.floor(k * infarct_fraction)
        else "normal"
        for k in range(n)
    ]


def _study_parameters(base: PhantomParameters, k: int, seed: int, infarct: bool):
    """``base`` with the physiological deviations of demo variant ``k`` and the infarct switch."""
    variant, default = variant_parameters(k, seed=seed), PhantomParameters()
    deviations = {
        f.name: getattr(variant, f.name)
        for f in fields(PhantomParameters)
        if getattr(variant, f.name) != getattr(default, f.name)
    }
    return replace(base, **deviations, infarct=infarct)


def write_cohort(
    out_dir: str | os.PathLike,
    n: int,
    *,
    infarct_fraction: float = 0.5,
    seed: int = 0,
    base: PhantomParameters | None = None,
    force: bool = False,
    progress: bool = False,
) -> Path:
    """Simulate a phantom cohort and write it with its ``cohort.csv``, atomically.

    Study ``k`` (id ``study_000`` ...) is the phantom ``base`` with the
    physiological spread of demo variant ``k`` (:func:`sdm_logic.phantom.variant_parameters`:
    shortening, twist, SNR, tag angle, long-axis tilt; study 0 is ``base``
    itself), noise seed ``seed + k``, and an infarct in the groups of
    :func:`cohort_groups`.

    Parameters
    ----------
    out_dir : path
        New or empty folder; receives ``study_###/`` (files of
        :func:`~sdm_logic.phantom.write_phantom_into`) and ``cohort.csv``.
    n : int
        Number of studies, >= 1.
    infarct_fraction : float, default 0.5
        Fraction of infarct studies, in [0, 1].
    seed : int, default 0
        Seed of the variants and of the noise.
    base : PhantomParameters, optional
        Settings shared by all studies (default the mouse phantom).
    force : bool, default False
        Replace a non-empty ``out_dir``; without it a non-empty folder is an
        :class:`~sdm_logic.errors.OutputError`.  The folder is filled under a
        temporary name and renamed (:func:`~sdm_logic.folders.atomic_output_dir`):
        a failure leaves no half-written cohort.
    progress : bool, default False
        Print one line per written study.

    Returns
    -------
    Path
        The written ``cohort.csv`` (paths in it are relative to its folder).
    """
    groups = cohort_groups(n, infarct_fraction)
    base = base or PhantomParameters()
    out = Path(out_dir).absolute()
    with atomic_output_dir(out, force=force) as tmp:
        rows = [_write_study(tmp, k, group, base, seed, shown=out if progress else None)
                for k, group in enumerate(groups)]
        with open(tmp / "cohort.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=COHORT_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return out / "cohort.csv"


def _write_study(
    folder: Path, k: int, group: str, base: PhantomParameters, seed: int, *, shown: Path | None
) -> dict[str, str]:
    """Simulate study ``k`` into ``folder/study_###``; its ``cohort.csv`` row.

    ``shown``: the final cohort folder to print the study's line with (None: quiet).
    """
    study = f"study_{k:03d}"
    ph = simulate(_study_parameters(base, k, seed, group == "infarct"), seed=seed + k)
    (folder / study).mkdir()
    paths = write_phantom_into(folder / study, ph)
    rel = {key: f"{study}/{p.name}" for key, p in paths.items()}
    la_keys = sorted(key for key in rel if re.fullmatch(r"la\d+", key))
    if shown is not None:
        print(f"sdm phantom: {study} ({group}) -> {shown / study}")
    return {
        "study": study,
        "group": group,
        "sa": rel["sa"],
        "sa_labels": rel["sa_labels"],
        "la": ";".join(rel[key] for key in la_keys),
        "la_labels": ";".join(rel[f"{key}_labels"] for key in la_keys),
        "rv_insertion": " ".join(repr(float(v)) for v in ph.study.rv_insertion),
    }
