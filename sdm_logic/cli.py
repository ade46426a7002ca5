"""Command-line interface: ``sdm demo | run | phantom | validate``.

Every subcommand is a function ``_cmd_<name>(args) -> int`` registered in
:func:`build_parser`.  Bad input raises :class:`~sdm_logic.errors.SDMError`,
which :func:`main` turns into a one-line message and exit code 2.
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
    # each module registers its subcommand here; keep one block per subcommand
    ph = sub.add_parser(
        "phantom", help="write the tagged-MRI digital phantom (NIfTI + ground truth)"
    )
    ph.add_argument("--out", required=True, help="new or empty output folder")
    ph.add_argument("--preview", action="store_true", help="also write preview.png")
    ph.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    ph.set_defaults(func=_cmd_phantom)

    run = sub.add_parser("run", help="analyse a tagged cine study from files")
    run.add_argument("--sa", required=True, help="short-axis 4D image or DICOM folder")
    run.add_argument("--labels", required=True, help="ED label map on the SA grid")
    run.add_argument("--la", nargs="+", default=[], help="long-axis 4D images")
    run.add_argument("--la-labels", nargs="+", default=[], help="ED label maps of --la")
    run.add_argument("--rv-insertion", help="anterior RV insertion point x,y,z (mm, LPS)")
    run.add_argument("--out", required=True, help="new or empty output folder")
    _solver_options(run)
    run.add_argument("--force", action="store_true", help="replace a non-empty --out")
    run.set_defaults(func=_cmd_run)

    demo = sub.add_parser("demo", help="the whole system on the built-in phantom")
    demo.add_argument("--out", default="sdm-demo", help="output folder (default sdm-demo)")
    demo.add_argument("--variants", type=int, default=5, help="phantoms for Table 1 (>= 1)")
    demo.add_argument("--seed", type=int, default=0, help="seed of noise and variants")
    demo.add_argument("--force", action="store_true", help="replace a non-empty --out")
    demo.set_defaults(func=_cmd_demo)
    return parser


def _solver_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", choices=["ldm", "l1", "l1l2"], default="l1l2")
    p.add_argument("--lam", type=float, default=1.0, help="stiffness weight lambda (default 1)")
    p.add_argument("--gamma", type=float, default=None, help="sparsity weight gamma, mm")
    p.add_argument("--group", action="store_true", help="group sparsity per control point")


def _progress_bar(desc: str):
    """A tqdm bar driven by the ``progress(fraction, message)`` callback."""
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, unit="%", bar_format="{l_bar}{bar}| {postfix}")

    def progress(fraction: float, message: str) -> None:
        bar.n = round(100 * fraction)
        bar.set_postfix_str(message)

    return bar, progress


def _cmd_run(args: argparse.Namespace) -> int:
    """``sdm run``: read a study, analyse it, write the outputs atomically."""
    import numpy as np

    from .errors import InputError
    from .imageio import load_study
    from .pipeline import SDMParameters, analyze
    from .results import write_result_into
    from .vtkio import atomic_output_dir

    rv = None
    if args.rv_insertion:
        try:
            rv = np.array([float(v) for v in args.rv_insertion.split(",")])
        except ValueError:
            rv = np.array([])
        if rv.shape != (3,):
            raise InputError(f"--rv-insertion must be x,y,z in mm, got {args.rv_insertion!r}")
    params = SDMParameters(method=args.method, lam=args.lam, gamma=args.gamma, group=args.group)
    with atomic_output_dir(args.out, force=args.force) as tmp:
        study = load_study(
            args.sa, args.labels, la=tuple(args.la), la_labels=tuple(args.la_labels),
            rv_insertion=rv,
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
    print(f"sdm run: wrote {args.out}")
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
            args.out, variants=args.variants, seed=args.seed, force=args.force, progress=progress
        )
    finally:
        bar.close()
    print(f"sdm demo: wrote {args.out}")
    print("mean deformation error over the phantoms (mm): average / min / max / median")
    for method, row in out["table"].items():
        print(
            f"  {method:5s} {row['average']:.3f} / {row['min']:.3f} / {row['max']:.3f} / "
            f"{row['median']:.3f}"
        )
    return 0


def _cmd_phantom(args: argparse.Namespace) -> int:
    """``sdm phantom``: simulate the default phantom and write it to ``--out``."""
    from .phantom import preview_figure, simulate, write_phantom
    from .phantom.output import prepare_output_dir

    out = prepare_output_dir(args.out)  # fail before the simulation, not after
    ph = simulate(seed=args.seed, progress=True)
    paths = write_phantom(ph, out, overwrite=True)
    if args.preview:
        paths["preview"] = preview_figure(ph, paths["sa"].parent / "preview.png")
    for key, path in paths.items():
        print(f"{key}: {path}")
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
