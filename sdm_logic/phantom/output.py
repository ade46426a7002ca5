"""Writing a phantom to disk (NIfTI stacks, labels, ground truth) and its preview figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import InputError, OutputError
from ..folders import atomic_output_dir
from ..imageio import write_labels, write_stack
from .simulate import Phantom

__all__ = ["write_phantom", "write_phantom_into", "preview_figure"]


def write_phantom(
    phantom: Phantom, out_dir: str | Path, *, force: bool = False
) -> dict[str, Path]:
    """Write the study as a user would bring it, plus the ground truth, atomically.

    The folder is filled under a temporary name next to ``out_dir`` and
    renamed (:func:`~sdm_logic.folders.atomic_output_dir`): a failure leaves
    no half-written folder.

    Parameters
    ----------
    phantom : Phantom
        From :func:`~sdm_logic.phantom.simulate`.
    out_dir : str or Path
        New or empty folder.
    force : bool, default False
        Replace a non-empty ``out_dir``.

    Returns
    -------
    paths : dict of str to Path
        Final paths of the files of :func:`write_phantom_into`.

    Raises
    ------
    OutputError
        If ``out_dir`` is a file, not empty (without ``force``), or cannot be written.
    """
    dest = Path(out_dir).absolute()
    with atomic_output_dir(dest, force=force) as tmp:
        paths = write_phantom_into(tmp, phantom)
    return {key: dest / path.name for key, path in paths.items()}


def write_phantom_into(folder: str | Path, phantom: Phantom) -> dict[str, Path]:
    """Write the files of a phantom into an existing folder.

    Files: ``sa.nii.gz`` (4D x, y, slice, time; slices base to apex),
    ``la1.nii.gz`` ... ``la{m}.nii.gz`` (one slice each, one per LA plane;
    none without LA planes), ``sa_labels.nii.gz``, ``la1_labels.nii.gz`` ...
    (ED, 2 = myocardium, 3 = blood pool), ``ground_truth.npz`` (:meth:`Phantom.ground_truth`) and
    ``phantom.json`` (parameters, seed, geometry summary, per plane the tag
    angles in the image axes and the tag spacings).

    Parameters
    ----------
    folder : str or Path
        Existing folder (e.g. from :func:`~sdm_logic.folders.atomic_output_dir`).
    phantom : Phantom

    Returns
    -------
    paths : dict of str to Path
        Keys ``sa``, ``sa_labels``, ``la{k}`` and ``la{k}_labels`` per LA
        plane, ``ground_truth``, ``parameters``.

    Raises
    ------
    OutputError
        If a file cannot be written.
    """
    out = Path(folder)
    study = phantom.study
    groups = {"sa": study.sa_planes}
    for k, plane in enumerate(study.la_planes, start=1):
        groups[f"la{k}"] = [plane]
    paths: dict[str, Path] = {}
    try:
        for key, planes in groups.items():
            paths[key] = out / f"{key}.nii.gz"
            write_stack(paths[key], planes, study.frame_times)
            paths[f"{key}_labels"] = out / f"{key}_labels.nii.gz"
            write_labels(paths[f"{key}_labels"], planes)
        paths["ground_truth"] = out / "ground_truth.npz"
        np.savez_compressed(paths["ground_truth"], **phantom.ground_truth())
        paths["parameters"] = out / "phantom.json"
        m = phantom.motion
        info = {
            "parameters": phantom.params.to_dict(),
            "seed": phantom.seed,
            "frame_times_s": m.frame_times.tolist(),
            "es_frame": phantom.es_frame,
            "apex_lps_mm": m.apex.tolist(),
            "base_center_lps_mm": m.base_center.tolist(),
            "long_axis_lps": m.long_axis.tolist(),
            "rv_insertion_lps_mm": study.rv_insertion.tolist(),
            "planes": [p.name for p in study.planes],
            "tags": {
                p.name: {
                    "angles_deg": phantom.tag_angles_deg(k).tolist(),
                    "spacings_mm": phantom.tags[k].spacings.tolist(),
                    "model": phantom.tags[k].model,
                }
                for k, p in enumerate(study.planes)
            },
            "files": {k: v.name for k, v in paths.items()},
        }
        paths["parameters"].write_text(json.dumps(info, indent=2))
    except OSError as exc:
        raise OutputError(f"{out}: cannot write the phantom ({exc.strerror})") from None
    return paths


def preview_figure(
    phantom: Phantom, path: str | Path, *, sa_index: int | None = None, la_index: int = 0
) -> Path:
    """Save a PNG of one SA and one LA plane at ED, end-systole and the last frame.

    Parameters
    ----------
    phantom : Phantom
        The simulated study.
    path : str or Path
        Output PNG.
    sa_index : int, optional
        Index among the SA planes; default the middle slice.
    la_index : int, default 0
        Index among the LA planes (the LA row is left out if there is none).

    Returns
    -------
    Path
        The written file.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    study = phantom.study
    sa = study.sa_planes[len(study.sa_planes) // 2 if sa_index is None else sa_index]
    if study.la_planes and not 0 <= la_index < len(study.la_planes):
        raise InputError(f"la_index must be in [0, {len(study.la_planes)}), got {la_index}")
    shown = (sa, *study.la_planes[la_index : la_index + 1])  # SA only without LA planes
    frames = [0, phantom.es_frame, study.n_frames - 1]
    titles = ["ED", "end-systole", "last frame"]
    # window on the myocardium (the bright blood pool saturates) and crop to the heart
    myo = [pl.images[np.ix_(frames)][:, pl.labels == study.myocardium_label] for pl in shown]
    vmax = float(np.percentile(np.concatenate([v.ravel() for v in myo]), 99.5))
    fov = sa.geometry.spacing[0] * min(sa.images.shape[1:])
    bar_mm = 10.0 ** np.floor(np.log10(fov / 10))  # 1 mm for the mouse, 10 mm for the human
    fig, axes = plt.subplots(
        len(shown), 3, figsize=(9.6, 3.3 * len(shown)), constrained_layout=True, squeeze=False
    )
    for row, plane in enumerate(shown):
        jj, ii = np.nonzero(plane.labels > 0)
        half = int(0.75 * max(np.ptp(jj), np.ptp(ii))) + 1
        cj, ci = (jj.min() + jj.max()) // 2, (ii.min() + ii.max()) // 2
        rows = slice(max(cj - half, 0), cj + half + 1)
        cols = slice(max(ci - half, 0), ci + half + 1)
        for col, (f, title) in enumerate(zip(frames, titles, strict=True)):
            ax = axes[row, col]
            ax.imshow(
                plane.images[f][rows, cols], cmap="gray", vmin=0, vmax=vmax, interpolation="nearest"
            )
            if col == 0:
                ax.contour(
                    plane.labels[rows, cols] == study.myocardium_label,
                    levels=[0.5],
                    colors="tab:orange",
                    linewidths=0.6,
                )
            ax.set_title(
                f"{plane.name} {title} ({1000 * study.frame_times[f]:.0f} ms)", fontsize=10
            )
            bar = bar_mm / plane.geometry.spacing[0]
            ax.plot([2, 2 + bar], [2 * half - 2] * 2, color="w", lw=2)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(
        f"SDM digital phantom: tagged LV (orange: ED myocardium label; bar: {bar_mm:g} mm)",
        fontsize=11,
    )
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
