"""Writing a validation run: CSV tables, Fig. 2-style plots and ``summary.json``."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..folders import atomic_output_dir
from .experiments import Experiment, ValidationResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["write_validation", "write_validation_into", "plot_experiment"]

LABELS = {"ldm": "LDM (Eq. 3)", "l1": "SDM-L1 (Eq. 4)", "l1l2": "SDM-L1+L2 (Eq. 5)"}
COLORS = {"ldm": "tab:red", "l1": "tab:blue", "l1l2": "tab:green"}
FIGURES = {"gamma": "fig2a_gamma.png", "noise": "fig2b_noise.png", "outliers": "fig2c_outliers.png"}


def write_validation(
    result: ValidationResult, out: str | os.PathLike, *, force: bool = False
) -> dict[str, Path]:
    """Write a run to a folder, atomically.

    Parameters
    ----------
    result : ValidationResult
    out : path
        Output folder; built next to it under a temporary name and renamed.
    force : bool, default False
        Replace a non-empty ``out``.

    Returns
    -------
    dict of str to Path
        Final paths of the files of :func:`write_validation_into`.

    Raises
    ------
    OutputError
        If ``out`` is a file, or a non-empty folder without ``force``.
    """
    dest = Path(out).absolute()
    with atomic_output_dir(dest, force=force) as tmp:
        names = write_validation_into(tmp, result)
    return {n: dest / n for n in names}


def write_validation_into(folder: Path, result: ValidationResult) -> list[str]:
    """Write the files of a run into an existing folder.

    Parameters
    ----------
    folder : Path
        Folder to write into (e.g. from :func:`~sdm_logic.folders.atomic_output_dir`).
    result : ValidationResult

    Returns
    -------
    list of str
        File names: ``gamma.csv``, ``noise.csv``, ``outliers.csv`` (columns
        ``setting, method, mean, std, median``, errors in mm),
        ``fig2a_gamma.png``, ``fig2b_noise.png``, ``fig2c_outliers.png``,
        ``fig2.png`` (all three panels) and ``summary.json``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    names: list[str] = []
    for name, ex in result.experiments.items():
        with open(folder / f"{name}.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["setting", "method", "mean", "std", "median"])
            writer.writerows(ex.rows())
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        plot_experiment(ax, result, ex)
        fig.tight_layout()
        fig.savefig(folder / FIGURES[name], dpi=120)
        plt.close(fig)
        names += [f"{name}.csv", FIGURES[name]]
    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    for ax, ex in zip(axes, result.experiments.values(), strict=True):
        plot_experiment(ax, result, ex)
    fig.suptitle(
        f"Synthetic validation (Yu et al. 2013, Fig. 2): {result.settings.samples} samples "
        f"per setting, {result.n_points} points, {result.n_control} control points"
    )
    fig.tight_layout()
    fig.savefig(folder / "fig2.png", dpi=110)
    plt.close(fig)
    with open(folder / "summary.json", "w") as fh:
        json.dump(result.summary(), fh, indent=2)
    return [*names, "fig2.png", "summary.json"]


def plot_experiment(ax: Axes, result: ValidationResult, ex: Experiment) -> None:
    """Draw one panel of Fig. 2: mean error with a mean +- std band per method.

    Parameters
    ----------
    ax : matplotlib Axes
    result : ValidationResult
    ex : Experiment
        ``gamma`` (log x axis; LDM and SDM-L1 as reference lines), ``noise`` or ``outliers``.
    """
    s, x = result.settings, ex.values
    for method in ex.errors:
        st = ex.stats(method)
        ref = ex.name == "gamma" and method != "l1l2"
        label = LABELS[method] + (" (reference)" if ref else "")
        if method == "l1":
            label += f", $\\lambda$ = {result.l1_lam:.3f} mm"
        ax.plot(
            x, st["mean"], "--" if ref else "-o", color=COLORS[method], label=label, ms=3.5, lw=1.6
        )
        ax.fill_between(
            x,
            st["mean"] - st["std"],
            st["mean"] + st["std"],
            color=COLORS[method],
            alpha=0.15,
            lw=0,
        )
    if ex.name == "gamma":
        ax.set_xscale("log")
        same = np.isclose(result.default_sigma, result.default_gamma)
        ax.axvline(
            result.default_gamma,
            color="k",
            ls=":",
            lw=1,
            label=f"default $\\gamma$ = {result.default_gamma:.3f} mm"
            + (" = $\\sigma$" if same else ""),
        )
        if not same and result.default_sigma > 0:
            ax.axvline(
                result.default_sigma,
                color="0.5",
                ls="-.",
                lw=1,
                label=f"noise $\\sigma$ = {result.default_sigma:.3f} mm",
            )
        ax.set_xlabel("$\\gamma$ (mm)")
        ax.set_title(
            f"(a) error vs $\\gamma$ ($\\sigma$ = {result.default_sigma:.3f} mm, "
            f"{s.outliers} outliers)"
        )
    elif ex.name == "noise":
        ax.set_xlabel("Gaussian noise $\\sigma$ per coordinate (mm)")
        ax.set_title(
            f"(b) error vs noise ({s.outliers} outliers, $\\gamma$ = {result.default_gamma:.3f} mm)"
        )
    else:
        ax.set_xlabel("number of outliers (gross errors)")
        ax.set_title(
            f"(c) error vs outliers ($\\sigma$ = {result.default_sigma:.3f} mm, "
            f"$\\gamma$ = {result.default_gamma:.3f} mm)"
        )
    ax.set_ylabel("mean error of non-control points (mm)")
    ax.set_ylim(bottom=max(0.0, float(np.min(ax.get_ylim()))))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
