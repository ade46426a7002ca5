"""The command line of the phantom diagnostics: a seed and phantom parameters, then the analysis."""

from __future__ import annotations

import argparse
import json

from sdm_logic.phantom import PRESETS, Phantom, PhantomParameters, simulate
from sdm_logic.pipeline import AnalysisResult, analyze


def parse_sets(items: list[str]) -> dict:
    """``NAME=VALUE`` items as phantom parameters: numbers and lists read as JSON, the rest
    as strings."""
    return {k: json.loads(v) if v[:1].isdigit() or v[:1] in "-[" else v
            for k, v in (w.split("=", 1) for w in items)}


def analyzed_phantom(description: str, example: str) -> tuple[Phantom, AnalysisResult]:
    """Parse ``--preset NAME --seed N --set NAME=VALUE ...``; the phantom and its SDM-L1+L2
    analysis.

    ``example`` shows ``--set`` in the help (e.g. ``"la_tags=stripe"``); values
    are read by :func:`parse_sets`.
    """
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--preset", choices=list(PRESETS), default="mouse",
                    help="phantom protocol the --set changes apply to")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help=f"phantom parameters (e.g. {example})")
    args = ap.parse_args()
    params = PhantomParameters.preset(args.preset, **parse_sets(args.set))
    phantom = simulate(params, seed=args.seed)
    return phantom, analyze(phantom.study)
