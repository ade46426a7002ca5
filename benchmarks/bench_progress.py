"""Progress reports of one analysis of the default phantom: ``python benchmarks/bench_progress.py``.

Runs ``sdm_logic.analyze`` with a progress callback that records the wall time
of every report and prints, per stage message, the number of reports, the
stage's duration and the longest gap between two consecutive reports (what a
panel's Cancel waits for at most, plus the callback's own time).  The tracking
stage reports only at its start until ``track_study`` reports per frame.
"""

from __future__ import annotations

import time

from sdm_logic.phantom import PhantomParameters, simulate
from sdm_logic.pipeline import SDMParameters, analyze


def main() -> None:
    study = simulate(PhantomParameters(), seed=0).study
    reports: list[tuple[float, float, str]] = []
    analyze(study, params=SDMParameters(),
            progress=lambda f, m: reports.append((time.perf_counter(), f, m)) or True)
    print(f"{'stage':45s} {'reports':>7s} {'seconds':>8s} {'max gap s':>9s}")
    for k, (t, _, message) in enumerate(reports[:-1]):
        if k and reports[k - 1][2] == message:
            continue
        same = [r[0] for r in reports[k:] if r[2] == message]
        end = next((r[0] for r in reports[k:] if r[2] != message), reports[-1][0])
        times = [*same, end]
        gap = max(b - a for a, b in zip(times, times[1:], strict=False))
        print(f"{message:45s} {len(same):7d} {end - t:8.2f} {gap:9.2f}")


if __name__ == "__main__":
    main()
