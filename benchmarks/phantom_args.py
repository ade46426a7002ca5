"""The command line of the phantom diagnostics: a seed and phantom parameters, then the analysis."""

from __future__ import annotations

import argparse
import json

from sdm_logic.phantom import Phantom, PhantomParameters, simulate
from sdm_logic.pipeline import AnalysisResult, compare_methods


def analyzed_phantom(description: str, example: str) -> tuple[Phantom, AnalysisResult]:
    """Parse ``--seed N --set NAME=VALUE ...``; the phantom and its SDM-L1+L2 analysis.

    ``example`` shows ``--set`` in the help (e.g. ``"la_tags=stripe"``); values
    that look like numbers or lists are read as JSON, the rest as strings.
    """
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="+", default=[], metavar="NAME=VALUE",
                    help=f"phantom parameters (e.g. {example})")
    args = ap.parse_args()
    changes = {k: json.loads(v) if v[:1].isdigit() or v[:1] in "-[" else v
               for k, v in (w.split("=", 1) for w in args.set)}
    phantom = simulate(PhantomParameters(**changes), seed=args.seed)
    return phantom, compare_methods(phantom.study, methods=("l1l2",))["l1l2"]
