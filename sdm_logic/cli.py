"""Command-line interface: ``sdm demo | run | phantom | dicom | validate | batch``.

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in
:func:`build_parser`.  Bad input raises :class:`~sdm_logic.errors.SDMError`,
which :func:`main` turns into a one-line message and exit code 2.  An analysis
that runs but is unreliable is not an error: ``sdm run`` and ``sdm demo`` print
the quality verdict and its reasons on stderr, and ``sdm run --strict`` exits
with 3 unless the verdict is good.
"""

from __future__ import annotations

import argparse
import sys

from .errors import SDMError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    """The ``sdm`` argument parser with all subcommands."""
    parser = argparse.ArgumentParser(
        prog="sdm", description="Sparse deformable models for tagged-MRI cardiac strain."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    # build_parser registers every subcommand here; keep one block per subcommand
    ph = sub.add_parser(
        "phantom", help="write the tagged-MRI digital phantom (NIfTI + ground truth)"
    )
    ph.add_argument("--out", required=True, help="new or empty output folder")
    ph.add_argument("--force", action="store_true", help="replace a non-empty --out")
    ph.add_argument("--preview", action="store_true", help="also write preview.png")
    ph.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    ph.add_argument("--cohort", type=int, metavar="N", help="write N studies + cohort.csv")
    ph.add_argument("--infarct-fraction", type=float, default=None, metavar="F",
                    help="with --cohort: fraction of infarct studies (default 0.5)")
    _preset_option(ph)
    ph.add_argument("--dicom", action="store_true",
                    help="also write the study as DICOM: dicom/ (MR Image) and dicom_enhanced/")
    ph.set_defaults(func=_cmd_phantom)

    run = sub.add_parser("run", help="analyze a tagged cine study from files")
    run.add_argument("--sa", required=True, help="short-axis 4D image or DICOM study folder")
    run.add_argument("--labels", required=True, help="ED label map on the SA grid (.seg.nrrd too)")
    run.add_argument("--la", nargs="+", default=[], help="long-axis 4D images or DICOM folders")
    run.add_argument("--la-labels", nargs="+", default=[], help="ED label maps of --la")
    run.add_argument("--rv-insertion", help="anterior RV insertion point x,y,z (mm, LPS)")
    run.add_argument("--out", required=True, help="new or empty output folder")
    run.add_argument(
        "--tag-spacing", nargs="+", metavar="[PLANE:]MM",
        help="tag spacing, mm, for all planes or per plane/kind (SA:7 LA1:8); default: detected",
    )
    run.add_argument(
        "--tag-angles", nargs="+", metavar="[PLANE:]DEG,DEG|DEG|stripe|grid",
        help="tag normal angles, degrees in the image axes (docs/tagging.md), for all planes "
             "or per plane/kind, e.g. SA:45,-45 LA1:0,90 LA2:stripe; default: detected",
    )
    _solver_options(run)
    _study_options(run)
    run.add_argument("--force", action="store_true", help="replace a non-empty --out")
    run.add_argument("--strict", action="store_true",
                     help="exit 3 unless the quality verdict is good (outputs are still written)")
    run.set_defaults(func=_cmd_run)

    dcm = sub.add_parser("dicom", help="list the series of a DICOM study folder, write its inputs")
    dcm.add_argument("folder", help="DICOM study folder (searched at any depth)")
    dcm.add_argument("--out", help="write sa.nii.gz, la1.nii.gz, ... and series.json here")
    dcm.add_argument("--sa-series", metavar="UID|N[,...]",
                     help="series forming the SA stack (default: the tagged SA series)")
    dcm.add_argument("--force", action="store_true", help="replace a non-empty --out")
    dcm.set_defaults(func=_cmd_dicom)

    demo = sub.add_parser("demo", help="the whole system on the built-in phantom")
    demo.add_argument("--out", default="sdm-demo", help="output folder (default sdm-demo)")
    demo.add_argument("--variants", type=int, default=5, help="phantoms for Table 1 (>= 1)")
    demo.add_argument("--seed", type=int, default=0, help="seed of noise and variants")
    demo.add_argument("--force", action="store_true", help="replace a non-empty --out")
    _preset_option(demo)
    demo.set_defaults(func=_cmd_demo)

    val = sub.add_parser("validate", help="the paper's synthetic validation (Fig. 2)")
    val.add_argument("--samples", type=int, default=None, help="samples per setting (1000)")
    val.add_argument("--seed", type=int, default=0, help="seed of every draw (default 0)")
    val.add_argument("--quick", action="store_true", help="50 samples per setting (CI, README)")
    val.add_argument("--out", default="sdm-validation", help="output folder (sdm-validation)")
    val.add_argument("--force", action="store_true", help="replace a non-empty --out")
    val.set_defaults(func=_cmd_validate)

    bat = sub.add_parser("batch", help="analyze a cohort.csv on dask.distributed")
    bat.add_argument("cohort", help="cohort table (sdm phantom --cohort writes one)")
    bat.add_argument("--out", required=True, help="output folder; a rerun skips complete studies")
    bat.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786)")
    bat.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    _solver_options(bat)
    bat.set_defaults(func=_cmd_batch)
    return parser


def _preset_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset", choices=["mouse", "human"], default=None,
        help="phantom protocol: mouse (default, 0.1 mm pixels) or human (1.3 mm, 7 mm tags)",
    )


def _preset_parameters(args: argparse.Namespace, key: str) -> dict:
    """``{key: PhantomParameters}`` of ``--preset``, or ``{}`` (the callee's defaults)."""
    from .phantom import PhantomParameters

    return {} if args.preset is None else {key: PhantomParameters.preset(args.preset)}


def _solver_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", choices=["ldm", "l1", "l1l2"], default="l1l2")
    p.add_argument(
        "--lam", type=float, default=None,
        help="stiffness weight lambda (default 10, see docs/solver.md)",
    )
    p.add_argument("--gamma", type=float, default=None, help="sparsity weight gamma, mm")
    p.add_argument("--group", action="store_true", help="group sparsity per control point")
    p.add_argument(
        "--dense-spacing", default=argparse.SUPPRESS, metavar="MM|auto|none",
        help="grid step of the dense pixel tracks, mm (default auto: 3/7 of the tag spacing; "
        "none = tag points only)",
    )


def _study_options(p: argparse.ArgumentParser) -> None:
    """``sdm run`` options of the input study: DICOM series choice and label values."""
    p.add_argument("--sa-series", metavar="UID|N[,...]",
                   help="DICOM --sa folder: series forming the SA stack (see sdm dicom)")
    p.add_argument("--myocardium-label", type=int, default=None, metavar="N",
                   help="label value of the LV myocardium in the label maps (default 2)")


def _series_keys(text: str | None) -> tuple[str, ...] | None:
    """``--sa-series``: comma-separated series UIDs or numbers."""
    if text is None:
        return None
    keys = tuple(k.strip() for k in text.split(",") if k.strip())
    if not keys:
        from .errors import ParameterError

        raise ParameterError(f"--sa-series: expected UID|number[,...], got {text!r}")
    return keys


def _study_kwargs(args: argparse.Namespace) -> dict:
    """Keyword arguments of ``load_study`` from the study options."""
    from .imageio import MYOCARDIUM

    label = MYOCARDIUM if args.myocardium_label is None else args.myocardium_label
    return {"sa_series": _series_keys(args.sa_series), "myocardium_label": label}


def _dense_spacing(text: str) -> float | str | None:
    """``--dense-spacing``: a step in mm, ``auto`` or ``none``; SDMParameters checks the range."""
    from .errors import ParameterError

    word = text.strip().lower()
    if word in ("none", "auto"):
        return None if word == "none" else "auto"
    try:
        return float(text)
    except ValueError:
        raise ParameterError(
            f"--dense-spacing: expected a step in mm, 'auto' or 'none', got {text!r}"
        ) from None


def _parameters(args: argparse.Namespace):
    """SDMParameters from the solver options; unset options keep the documented defaults."""
    from .pipeline import SDMParameters

    given = {"method": args.method, "lam": args.lam, "gamma": args.gamma, "group": args.group}
    given = {k: v for k, v in given.items() if v is not None}
    if hasattr(args, "dense_spacing"):  # absent unless given
        given["dense_spacing"] = _dense_spacing(args.dense_spacing)
    if getattr(args, "tag_spacing", None) or getattr(args, "tag_angles", None):
        from .tagging import parse_tag_options

        given["tags"] = parse_tag_options(args.tag_spacing, args.tag_angles)
    return SDMParameters(**given)


def _print_tags(tag_geometry: dict) -> None:
    """One stderr line per plane: the tags tracked (pattern, spacing, angles, peak ratios)."""
    for name, g in tag_geometry.items():
        ratios = "/".join("given" if r is None else f"{r:.0f}" for r in g["peak_ratio"])
        print(
            f"sdm run: {name}: {g['pattern']} tags ({g['source']}), spacing "
            + "/".join(f"{v:.3g}" for v in g["spacing_mm"]) + " mm, angles "
            + "/".join(f"{v:.1f}" for v in g["angle_deg"]) + f" deg, peak ratio {ratios}",
            file=sys.stderr,
        )


def _progress_bar(desc: str):
    """A tqdm bar driven by the ``progress(fraction, message)`` callback."""
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, unit="%", bar_format="{l_bar}{bar}| {postfix}")

    def progress(fraction: float, message: str) -> None:
        bar.n = round(100 * fraction)
        bar.set_postfix_str(message)

    return bar, progress


def _cmd_run(args: argparse.Namespace) -> int:
    """``sdm run``: read a study, analyze it, write the outputs atomically."""
    import numpy as np

    from .errors import InputError
    from .folders import atomic_output_dir
    from .imageio import load_study
    from .pipeline import analyze
    from .results import write_result_into

    rv = None
    if args.rv_insertion:
        try:
            rv = np.array([float(v) for v in args.rv_insertion.split(",")])
        except ValueError:
            rv = np.array([])
        if rv.shape != (3,):
            raise InputError(f"--rv-insertion must be x,y,z in mm, got {args.rv_insertion!r}")
    params = _parameters(args)
    with atomic_output_dir(args.out, force=args.force) as tmp:
        study = load_study(
            args.sa, args.labels, la=tuple(args.la), la_labels=tuple(args.la_labels),
            rv_insertion=rv, **_study_kwargs(args),
        )
        if not study.la_planes:
            print("sdm run: no --la planes: through-plane motion is only inferred", file=sys.stderr)
        bar, progress = _progress_bar("sdm run")
        try:
            result = analyze(study, params, progress=progress)
            progress(1.0, "writing outputs")
            write_result_into(tmp, result)
        finally:
            bar.close()
        _print_tags(result.tag_geometry)
    print(f"sdm run: wrote {args.out}")
    _print_quality("sdm run", result.quality)
    return 3 if args.strict and result.quality.verdict != "good" else 0


def _print_quality(prefix: str, quality) -> None:
    """The verdict and its reasons on stderr, one line each."""
    print(f"{prefix}: quality {quality.verdict}", file=sys.stderr)
    for reason in quality.reasons:
        print(f"  - {reason}", file=sys.stderr)


def _cmd_dicom(args: argparse.Namespace) -> int:
    """``sdm dicom``: the series of a study folder; with ``--out`` the analysis inputs."""
    from pathlib import Path

    from .dicom import find_study, series_table, write_inputs
    from .folders import atomic_output_dir

    study = find_study(args.folder, sa_series=_series_keys(args.sa_series))
    print(series_table(study))
    if args.out:
        with atomic_output_dir(args.out, force=args.force) as tmp:
            paths = write_inputs(study, tmp)
        for key, path in paths.items():
            print(f"{key}: {Path(args.out) / path.name}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """``sdm demo``: phantom -> tracking -> model -> three methods -> outputs and Table 1."""
    from .demo import run_demo
    from .errors import ParameterError

    if args.variants < 1:
        raise ParameterError(f"--variants must be >= 1, got {args.variants}")
    bar, progress = _progress_bar("sdm demo")
    try:
        out = run_demo(
            args.out, variants=args.variants, seed=args.seed, force=args.force, progress=progress,
            preset=args.preset or "mouse",
        )
    finally:
        bar.close()
    print(f"sdm demo: wrote {args.out}")
    _print_quality("sdm demo (default phantom, l1l2)", out["quality"])
    print("mean deformation error over the phantoms (mm): average / min / max / median")
    for method, row in out["table"].items():
        print(
            f"  {method:5s} {row['average']:.3f} / {row['min']:.3f} / {row['max']:.3f} / "
            f"{row['median']:.3f}"
        )
    return 0


def _cmd_phantom(args: argparse.Namespace) -> int:
    """``sdm phantom``: simulate the phantom of ``--preset`` and write it to ``--out``."""
    from pathlib import Path

    from .folders import atomic_output_dir
    from .phantom import preview_figure, simulate, write_phantom_into
    from .phantom.dicom import dicom_values

    if args.cohort is not None or args.infarct_fraction is not None:
        return _phantom_cohort(args)
    # refuses a non-empty --out (without --force) before simulating
    with atomic_output_dir(args.out, force=args.force) as tmp:
        ph = simulate(**_preset_parameters(args, "params"), seed=args.seed, progress=True)
        paths = _phantom_dicom(ph, tmp) if args.dicom else {}
        paths = write_phantom_into(tmp, dicom_values(ph) if args.dicom else ph) | paths
        if args.preview:
            paths["preview"] = preview_figure(ph, tmp / "preview.png")
    for key, path in paths.items():
        print(f"{key}: {Path(args.out) / Path(path).name}")
    return 0


def _phantom_dicom(ph, folder) -> dict:
    """``sdm phantom --dicom``: the study as classic and as multi-frame DICOM folders."""
    from .phantom.dicom import write_dicom

    return {"dicom": write_dicom(ph, folder / "dicom"),
            "dicom_enhanced": write_dicom(ph, folder / "dicom_enhanced", multiframe=True)}


def _phantom_cohort(args: argparse.Namespace) -> int:
    """``sdm phantom --cohort N``: N phantom studies (some infarcted) and cohort.csv."""
    from .batch import write_cohort
    from .errors import ParameterError

    if args.cohort is None:
        raise ParameterError("--infarct-fraction needs --cohort N (the number of studies)")
    if args.preview:
        raise ParameterError("--preview writes one study's figure; omit it with --cohort")
    if args.dicom:
        raise ParameterError("--dicom writes one study as DICOM; omit it with --cohort")
    fraction = 0.5 if args.infarct_fraction is None else args.infarct_fraction
    table = write_cohort(args.out, args.cohort, infarct_fraction=fraction, seed=args.seed,
                         force=args.force, progress=True, **_preset_parameters(args, "base"))
    print(f"cohort: {table}")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    """``sdm batch``: every study of a cohort table on dask.distributed, then aggregation."""
    from .batch import run_batch

    params = _parameters(args)
    report = run_batch(args.cohort, args.out, params, scheduler=args.scheduler,
                       workers=args.workers, progress=True)
    print(f"sdm batch: {len(report.analyzed)} analyzed, {len(report.skipped)} already complete, "
          f"{len(report.failures)} failed ({report.seconds:.1f} s) -> {report.out_dir}")
    for f in report.failures:
        print(f"  failed {f.study}: {f.error_type}: {f.message}", file=sys.stderr)
    return 1 if report.failures else 0


def _cmd_validate(args: argparse.Namespace) -> int:
    """``sdm validate``: the three experiments of Fig. 2 -> CSV, PNG, summary.json."""
    from .folders import atomic_output_dir
    from .validation import ValidationSettings, run_validation, write_validation_into

    samples = args.samples if args.samples is not None else (50 if args.quick else 1000)
    settings = ValidationSettings(samples=samples, seed=args.seed)
    with atomic_output_dir(args.out, force=args.force) as tmp:
        result = run_validation(settings, progress=True)
        write_validation_into(tmp, result)
    g = result.summary()["gamma"]
    print(f"sdm validate: wrote {args.out} ({result.seconds:.1f} s)")
    print(
        f"  (a) SDM-L1+L2 error minimum {g['minimum_error_mm']:.4f} mm at gamma = "
        f"{g['minimum_gamma_mm']:.4f} mm; default gamma {result.default_gamma:.4f} mm gives "
        f"{g['default_error_mm']:.4f} mm (x{g['default_to_minimum_error_ratio']:.2f}); "
        f"LDM {g['ldm_error_mm']:.4f} mm, SDM-L1 {g['l1_error_mm']:.4f} mm"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the ``sdm`` command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SDMError as exc:
        print(f"sdm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sdm {args.command}: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
