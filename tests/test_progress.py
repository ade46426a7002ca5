"""Progress reports and cancellation inside the long steps: model fit (CPD), factorization.

A fake progress callback records the reports and cancels mid-stage; the step
must stop at once (no report after the cancel) and the exception must reach
the caller.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import pyvista as pv

from sdm_logic.cpd import register_nonrigid
from sdm_logic.errors import CancelledError
from sdm_logic.solver import multifrontal
from sdm_logic.solver.multifrontal import NestedDissectionCholesky

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_cpd import _warp  # noqa: E402
from test_multifrontal import block_spd  # noqa: E402


class Canceller:
    """Records ``(fraction, message)`` reports; cancels at report number ``at``."""

    def __init__(self, at: int | None = None, *, when=None):
        self.reports: list[tuple] = []
        self.at, self.when = at, when

    def __call__(self, *report):
        self.reports.append(report)
        hit = (self.at is not None and len(self.reports) == self.at) or (
            self.when is not None and self.when(*report))
        if hit:
            raise CancelledError(f"cancelled at report {len(self.reports)}")
        return True


def test_nonrigid_cpd_reports_every_iteration_and_stops_when_cancelled():
    Y = np.asarray(pv.Icosphere(radius=1.0, nsub=2).points) * [5.0, 5.0, 8.0]
    X = _warp(Y, 0.3)
    seen = Canceller()
    res = register_nonrigid(X, Y, beta=12.0, lam=2.0, rank=40, max_iter=40, tol=1e-10,
                            callback=seen)
    iterations = [r[0] for r in seen.reports]
    assert iterations.count(0) == 4  # set-up: the kernel, then the 3 products of its low rank
    assert iterations[4:] == list(range(1, res.n_iter + 1))
    stop = Canceller(at=3)
    with pytest.raises(CancelledError):
        register_nonrigid(X, Y, beta=12.0, lam=2.0, rank=40, max_iter=40, tol=1e-10,
                          callback=stop)
    assert len(stop.reports) == 3


def test_factorization_reports_by_front_and_stops_when_cancelled(monkeypatch):
    monkeypatch.setattr(multifrontal, "PROGRESS_INTERVAL", 0.0)  # every front reports
    pts = np.random.default_rng(0).random((400, 3))
    A = block_spd(pts, 4, seed=0)
    seen = Canceller()
    factor = NestedDissectionCholesky(A, pts, progress=seen)
    fractions = [r[0] for r in seen.reports]
    assert len(fractions) == len(factor._fronts) and fractions == sorted(fractions)
    assert 0.0 <= fractions[0] and fractions[-1] < 1.0
    stop = Canceller(at=len(fractions) // 2)
    with pytest.raises(CancelledError):
        NestedDissectionCholesky(A, pts, progress=stop)
    assert len(stop.reports) == len(fractions) // 2


def test_throttle_spaces_reports(monkeypatch):
    clock = iter(np.arange(0.0, 10.0, 0.1))
    monkeypatch.setattr(multifrontal.time, "monotonic", lambda: float(next(clock)))
    seen = []
    tick = multifrontal.Throttle(seen.append)  # made at t = 0
    for k in range(20):  # t = 0.1 .. 2.0
        tick(k / 20)
    assert len(seen) == 6  # every 0.25 s: at 0.3, 0.6, 0.9, 1.2, 1.5, 1.8 (clock steps 0.1)


@pytest.fixture(scope="module")
def small_study():
    from sdm_logic.phantom import PhantomParameters, simulate

    params = PhantomParameters(n_frames=2, n_sa=4, image_size=(96, 96), supersampling=1,
                               slice_samples=1)
    return simulate(params, seed=0).study


def test_analysis_cancelled_inside_the_model_build(small_study):
    from sdm_logic.pipeline import SDMParameters, analyze

    inside = Canceller(when=lambda fraction, message: 0.5 < fraction < 0.6)
    with pytest.raises(CancelledError):
        analyze(small_study, params=SDMParameters(method="ldm"), progress=inside)
    fraction, message = inside.reports[-1]
    assert message == "building the meshless model" and 0.5 < fraction < 0.6
    assert [m for _, m in inside.reports].count("building the meshless model") >= 2
