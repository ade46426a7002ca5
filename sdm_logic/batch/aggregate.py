"""Cohort aggregation: per-study peak strains into ``cohort_strain.csv`` and ``cohort.png``."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..strain import COMPONENTS
from .cohort import CohortEntry

__all__ = ["PEAK_COLUMNS", "study_folder", "read_summary", "collect_peaks",
           "write_cohort_strain", "read_cohort_strain", "plot_cohort"]

#: Columns of ``cohort_strain.csv``.
PEAK_COLUMNS = ("study", "group", "segment", "component", "peak", "time_to_peak_s")
_SEGMENTS = tuple(str(k) for k in range(1, 18))


def study_folder(out_dir: str | os.PathLike, study: str) -> Path:
    """Output folder of one study, ``out_dir/studies/<study>``."""
    return Path(out_dir).absolute() / "studies" / study


def read_summary(folder: str | os.PathLike) -> dict | None:
    """The ``summary.json`` of a study folder, or None if it is missing or unreadable."""
    try:
        summary = json.loads((Path(folder) / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) else None


def _number(v) -> float:
    return float("nan") if v is None else float(v)


def collect_peaks(out_dir: str | os.PathLike, entries: Sequence[CohortEntry]) -> list[dict]:
    """Peak strain rows of every study with a complete output.

    Peaks come from each study's ``summary.json`` (``peaks``: the peaks of
    ``result.curves``, :class:`~sdm_logic.strain.StrainCurves`), so studies
    analyzed in earlier runs count too.

    Parameters
    ----------
    out_dir : path
        Output folder of :func:`~sdm_logic.batch.run_batch`.
    entries : sequence of CohortEntry
        The cohort, in table order.

    Returns
    -------
    list of dict
        Keys :data:`PEAK_COLUMNS`; ``segment`` is ``global``, ``mid`` or
        ``1`` .. ``17``; ``peak`` dimensionless (NaN for an empty segment);
        ``time_to_peak_s`` s from the first frame.
    """
    rows = []
    for entry in entries:
        summary = read_summary(study_folder(out_dir, entry.study))
        if summary is None:
            continue
        for segment, comps in summary["peaks"].items():
            for comp in COMPONENTS:
                rows.append({
                    "study": entry.study,
                    "group": entry.group,
                    "segment": segment,
                    "component": comp,
                    "peak": _number(comps[comp]["peak"]),
                    "time_to_peak_s": _number(comps[comp]["time_to_peak_s"]),
                })
    return rows


def write_cohort_strain(path: str | os.PathLike, rows: Sequence[dict]) -> Path:
    """Write peak rows as ``cohort_strain.csv`` (columns :data:`PEAK_COLUMNS`, full precision)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=PEAK_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    os.replace(tmp, path)
    return path


def read_cohort_strain(path: str | os.PathLike) -> list[dict]:
    """Read ``cohort_strain.csv`` back (``peak`` and ``time_to_peak_s`` as float)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row["peak"] = float(row["peak"])
        row["time_to_peak_s"] = float(row["time_to_peak_s"])
    return rows


def _values(rows: Sequence[dict], group: str, segment: str, component: str) -> np.ndarray:
    v = [r["peak"] for r in rows
         if r["group"] == group and r["segment"] == segment and r["component"] == component]
    v = np.asarray(v, dtype=float)
    return v[np.isfinite(v)]


def plot_cohort(
    path: str | os.PathLike,
    rows: Sequence[dict],
    *,
    components: tuple[str, ...] = ("Ecc", "Err"),
    seed: int = 0,
) -> Path:
    """Per-segment peak strain by group: one panel per component, box plot plus points.

    Parameters
    ----------
    path : path
        Output ``.png``.
    rows : sequence of dict
        From :func:`collect_peaks`.
    components : tuple of str, default ("Ecc", "Err")
        Components to draw, one panel each.
    seed : int, default 0
        Seed of the horizontal jitter of the points.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(seed)
    groups = sorted({r["group"] for r in rows}, key=lambda g: (g != "normal", g))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    width = 0.8 / max(len(groups), 1)
    fig, axes = plt.subplots(len(components), 1, figsize=(12, 3.4 * len(components)),
                             constrained_layout=True, squeeze=False)
    for ax, comp in zip(axes[:, 0], components, strict=True):
        for g, group in enumerate(groups):
            color = colors[g % len(colors)]
            offset = (g - (len(groups) - 1) / 2) * width
            data, pos = [], []
            for s, segment in enumerate(_SEGMENTS):
                v = _values(rows, group, segment, comp)
                if v.size:
                    data.append(v)
                    pos.append(s + 1 + offset)
                    jitter = rng.uniform(-0.25, 0.25, v.size) * width
                    ax.plot(s + 1 + offset + jitter, v, "o", ms=3.5, color=color, alpha=0.8,
                            label=None)
            if data:
                ax.boxplot(data, positions=pos, widths=0.85 * width, showfliers=False,
                           patch_artist=True, manage_ticks=False,
                           boxprops={"facecolor": color, "alpha": 0.3, "edgecolor": color},
                           medianprops={"color": color}, whiskerprops={"color": color},
                           capprops={"color": color})
            n = len({r["study"] for r in rows if r["group"] == group})
            ax.plot([], [], "s", color=color, alpha=0.6, label=f"{group} (n={n})")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xticks(range(1, 18), _SEGMENTS)
        ax.set_xlim(0.4, 17.6)
        ax.set_xlabel("AHA segment")
        ax.set_ylabel(f"peak {comp}")
        ax.legend(loc="best", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Cohort: per-segment peak strain by group (Green-Lagrange, wrt end-diastole)")
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
