"""Wall time and peak memory of ``sdm run`` on the human phantom (issue 14 item 5: < 60 s, < 4 GB).

``python benchmarks/bench_human_speed.py [--runs 3] [--work DIR] [--other CHECKOUT]``

Writes the human phantom (``sdm phantom --preset human``: 10 SA + 3 LA planes x
25 frames, 1.3 mm pixels) once, then runs ``sdm run`` on it ``--runs`` times
under ``/usr/bin/time -v`` (when present) and prints per run the stages of
``summary.json`` ``timing_s``, "other" (wall minus the stages: reading, writing
the outputs and figures, imports), the wall time and the peak memory, then the
medians.  ``--other`` names a second checkout (e.g. the commit before a
change): its runs interleave with this one's (this, other, this, ...), so that
a shared machine's load hits both alike, and the ratios of the medians
(this / other) are printed per stage.  Each checkout's ``sdm_logic`` is
imported from its own folder.  ``cpu_s`` is the CPU time (user + system) of a run
with its worker processes and ``peak_GB`` the largest single process's peak memory
(both from ``time -v``); ``tree_rss_GB`` and ``tree_pss_GB`` are the peaks of the
summed memory of the whole process tree (worker processes included), sampled every
0.2 s with psutil.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STAGES = ("tracking", "model", "factorization", "motion", "strain")
CLI = "import sys; from sdm_logic.cli import main; sys.exit(main())"


def _sdm(checkout: Path, *args: str, timed: bool = False) -> tuple[float, float, dict]:
    """Run ``sdm ARGS`` with ``checkout``'s package: wall s, the largest process's peak
    memory GB (NaN if not ``timed``), the process tree's peaks (:func:`_tree_peak`)."""
    cmd = [sys.executable, "-c", CLI, *args]
    if timed and Path("/usr/bin/time").exists():
        cmd = ["/usr/bin/time", "-v", *cmd]
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, cwd=checkout, env=env, stdout=subprocess.DEVNULL,
                                stderr=err, text=True)
        tree = _tree_peak(proc) if timed else {}
        if proc.wait():
            err.seek(0)
            raise subprocess.CalledProcessError(proc.returncode, cmd, stderr=err.read())
        wall = time.perf_counter() - t0
        err.seek(0)
        stderr = err.read()
    fields = dict(line.strip().rsplit(": ", 1) for line in stderr.splitlines()
                  if line.startswith("\t") and ": " in line)
    tree["cpu_s"] = sum(float(fields.get(f"{k} time (seconds)", "nan")) for k in ("User", "System"))
    rss = fields.get("Maximum resident set size (kbytes)")
    return wall, float(rss) / 2**20 if rss else float("nan"), tree


def _tree_peak(proc: subprocess.Popen, every: float = 0.2) -> dict[str, float]:
    """Sample the process tree of ``proc`` until it ends: the peaks of its summed RSS (an
    upper bound: pages a forked child shares with its parent count twice) and its summed
    PSS (shared pages split among their processes), GB; NaN without psutil."""
    try:
        import psutil
    except ImportError:
        return {"tree_rss_GB": float("nan"), "tree_pss_GB": float("nan")}
    peak = {"tree_rss_GB": 0.0, "tree_pss_GB": 0.0}
    root = psutil.Process(proc.pid)
    while proc.poll() is None:
        rss = pss = 0
        try:
            members = [root, *root.children(recursive=True)]
        except psutil.Error:
            break
        for member in members:
            try:
                info = member.memory_full_info()
            except psutil.Error:
                continue
            rss, pss = rss + info.rss, pss + getattr(info, "pss", info.rss)
        peak["tree_rss_GB"] = max(peak["tree_rss_GB"], rss / 2**30)
        peak["tree_pss_GB"] = max(peak["tree_pss_GB"], pss / 2**30)
        time.sleep(every)
    return peak


def _run(checkout: Path, phantom: Path, out: Path) -> dict[str, float]:
    """One timed ``sdm run`` of the phantom into ``out``: stage seconds, wall, other, GB."""
    la = [str(phantom / f"la{k}.nii.gz") for k in (1, 2, 3)]
    la_labels = [str(phantom / f"la{k}_labels.nii.gz") for k in (1, 2, 3)]
    wall, gb, tree = _sdm(
        checkout, "run", "--sa", str(phantom / "sa.nii.gz"),
        "--labels", str(phantom / "sa_labels.nii.gz"), "--la", *la, "--la-labels", *la_labels,
        "--out", str(out), "--force", timed=True,
    )
    timing = json.loads((out / "summary.json").read_text())["timing_s"]
    row = {s: float(timing.get(s, 0.0)) for s in STAGES}
    row["other"] = wall - sum(row.values())
    row["wall"], row["peak_GB"] = wall, gb
    row.update(tree)
    return row


def _print(label: str, rows: list[dict[str, float]]) -> dict[str, float]:
    keys = [*STAGES, "other", "wall", "cpu_s", "peak_GB", "tree_rss_GB", "tree_pss_GB"]
    print(f"\n{label}: " + " ".join(f"{k:>13s}" for k in keys))
    for k, row in enumerate(rows):
        print(f"  run {k + 1:<2d}" + " " * (len(label) - 6) + " ".join(
            f"{row[key]:13.2f}" for key in keys))
    med = {key: float(np.median([r[key] for r in rows])) for key in keys}
    print("  median" + " " * (len(label) - 4) + " ".join(f"{med[key]:13.2f}" for key in keys))
    return med


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--work", type=Path, default=None,
                        help="folder for the phantom and the outputs (default: a temporary one)")
    parser.add_argument("--other", type=Path, default=None,
                        help="a second checkout, run interleaved with this one")
    args = parser.parse_args()
    here = Path(__file__).resolve().parents[1]
    work = args.work or Path(tempfile.mkdtemp(prefix="sdm-speed-"))
    phantom = work / "H"
    if not (phantom / "sa.nii.gz").exists():
        _sdm(here, "phantom", "--preset", "human", "--out", str(phantom))
    checkouts = {"this": here} | ({"other": args.other.resolve()} if args.other else {})
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in checkouts}
    for k in range(args.runs):
        for name, checkout in checkouts.items():
            load = os.getloadavg()[0]
            rows[name].append(_run(checkout, phantom, work / f"out_{name}_{k}"))
            print(f"{name} run {k + 1}: wall {rows[name][-1]['wall']:.1f} s "
                  f"(load average {load:.1f} at its start)", flush=True)
    medians = {name: _print(name, r) for name, r in rows.items()}
    if "other" in medians:
        print("\nratio this / other of the medians:")
        for key in (*STAGES, "other", "wall", "cpu_s"):
            print(f"  {key:13s} {medians['this'][key] / max(medians['other'][key], 1e-9):.2f}")


if __name__ == "__main__":
    main()
