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
    return parser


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
