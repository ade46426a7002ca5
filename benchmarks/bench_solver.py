"""Solver speed and accuracy side by side with cvxpy and scipy.optimize.least_squares.

Problem: an LV-like thick-walled shell of ``n`` points, 20% control points,
targets from a smooth deformation plus Gaussian noise and 10% gross outliers,
SDM-L1+L2 (Eq. 5) at ``lam = 1`` and the default ``gamma``.  Every solution's
objective is evaluated by one independent function of its transforms ``T``.

Run ``python benchmarks/bench_solver.py [--sizes 2000 10000] [--frames 20]
[--repeats 3] [--anchor-frames K]``.  The anchors (cvxpy, least_squares) solve
one frame at a time, as they must; with ``--anchor-frames K < frames`` they
solve K frames and their sequence time is K-frame median x frames (printed as
such).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from sdm_logic import SparseDeformableModel
from sdm_logic.solver.system import build_D


def shell(rng: np.random.Generator, n: int) -> np.ndarray:
    r = np.sqrt(rng.uniform(1.5**2, 2.5**2, n))
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 6, n)
    return np.column_stack([r * np.cos(th), r * np.sin(th), z])


def deform(x: np.ndarray, s: float) -> np.ndarray:
    """Smooth non-affine motion: twist, radial contraction, shortening (s in [0, 1])."""
    r = np.hypot(x[:, 0], x[:, 1])
    th = np.arctan2(x[:, 1], x[:, 0]) + s * 0.2 * x[:, 2] / 6
    r2 = r * (1 - 0.1 * s) + 0.05 * s * (2.5 - r)
    return np.column_stack([r2 * np.cos(th), r2 * np.sin(th), x[:, 2] * (1 - 0.12 * s)])


def make_problem(n: int, frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pts = shell(rng, n)
    m = n // 5
    idx = rng.choice(n, m, replace=False)
    sdm = SparseDeformableModel(pts)
    spacing = sdm.graph.median_distance
    targets = np.stack([deform(pts[idx], s) for s in np.linspace(0.05, 1, frames)])
    targets += rng.normal(0, 0.05 * spacing, targets.shape)
    out = rng.random((frames, m)) < 0.1
    d = rng.normal(size=targets.shape)
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    targets += out[:, :, None] * 5 * spacing * d
    return sdm, idx, targets


def objective(sdm, idx, T: np.ndarray, target: np.ndarray, lam: float, gamma: float) -> float:
    """Eq. 5 with e minimized out (Huber form), T (4n, 3) in sdm's normalized coordinates."""
    r = build_D(sdm._vh, idx) @ T - target
    M = gamma / 2
    a = np.abs(r)
    huber = np.where(a <= M, r**2, 2 * M * a - M**2)
    return float(np.sum((sdm.K @ T) ** 2) + lam * huber.sum())


def identity_T(sdm) -> np.ndarray:
    """Identity transforms in normalized coordinates: T_i^T v_i = x_i."""
    vh = sdm._vh
    c = sdm.points.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((sdm.points - c) ** 2, axis=1))))
    T = np.zeros((len(vh), 4, 3))
    T[:, :3, :] = s * np.eye(3)
    T[:, 3, :] = c
    assert np.allclose(np.einsum("na,nad->nd", vh, T), sdm.points)
    return T.reshape(-1, 3)


def run_ours(sdm, idx, targets, lam, gamma, tol):
    t0 = time.perf_counter()
    system = sdm.system(idx, lam=lam, dense=None if len(targets) > 1 else False)
    t1 = time.perf_counter()
    fit = sdm.fit(idx, targets, method="l1l2", lam=lam, gamma=gamma, system=system, tol=tol)
    t2 = time.perf_counter()
    Y = np.einsum("fqd,qd->qf", (targets - sdm.points[idx])[:, system.obs_point], system.directions)
    S = Y + fit.outliers.reshape(len(targets), -1).T
    T = system.transforms(S) + identity_T(sdm)[None]
    return (t1 - t0, t2 - t1, fit.n_iter, T)


def run_cvxpy(sdm, idx, target, lam, gamma, solver):
    import cvxpy as cp

    K = sdm.K
    Dc = build_D(sdm._vh, idx)
    T = cp.Variable((K.shape[1], 3))
    prob = cp.Problem(
        cp.Minimize(cp.sum_squares(K @ T) + lam * cp.sum(cp.huber(Dc @ T - target, M=gamma / 2)))
    )
    t0 = time.perf_counter()
    prob.solve(solver=solver)
    return time.perf_counter() - t0, T.value


def run_least_squares(sdm, idx, target, lam, gamma, max_nfev):
    """scipy least_squares with loss='huber': Huber applies to every residual (K T too)."""
    from scipy.optimize import least_squares

    K = sdm.K
    Dc = build_D(sdm._vh, idx)
    n4 = K.shape[1]
    J = sp.vstack([sp.kron(K, sp.eye(3)), np.sqrt(lam) * sp.kron(Dc, sp.eye(3))]).tocsr()
    b = np.concatenate([np.zeros(K.shape[0] * 3), np.sqrt(lam) * target.ravel()])

    def fun(x):
        return J @ x - b

    t0 = time.perf_counter()
    res = least_squares(
        fun,
        identity_T(sdm).ravel(),
        jac=lambda x: J,
        loss="huber",
        f_scale=np.sqrt(lam) * gamma / 2,
        tr_solver="lsmr",
        max_nfev=max_nfev,
        method="trf",
    )
    return time.perf_counter() - t0, res.x.reshape(n4, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000, 10000])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--anchor-frames", type=int, default=None)
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument(
        "--solvers",
        nargs="+",
        default=["SCS", "CLARABEL", "OSQP"],
        help="cvxpy solvers to run (default: all installed of SCS, CLARABEL, OSQP)",
    )
    ap.add_argument("--one-frame", action="store_true", help="skip the sequence comparison")
    args = ap.parse_args()
    import cvxpy as cp

    solvers = [s for s in args.solvers if s in cp.installed_solvers()]
    lam = 1.0
    for n in args.sizes:
        sdm, idx, targets = make_problem(n, args.frames)
        gamma = sdm.default_gamma()
        print(f"\n=== n = {n} points, m = {len(idx)} controls, {args.frames} frames ===")
        cases = [("one frame", targets[-1:])]
        if not args.one_frame:
            cases.append((f"{args.frames} frames", targets))
        for label, tg in cases:
            runs = [run_ours(sdm, idx, tg, lam, gamma, args.tol) for _ in range(args.repeats)]
            fac = np.median([r[0] for r in runs])
            it = np.median([r[1] for r in runs])
            nit = runs[0][2]
            ours_obj = [
                objective(sdm, idx, runs[0][3][f], tg[f], lam, gamma) for f in range(len(tg))
            ]
            print(
                f"ours [{label}]: factor+responses {fac:.3f} s, iterations {it:.3f} s "
                f"({nit} iterations, {it / nit * 1e3:.1f} ms each), total {fac + it:.3f} s"
            )
            if label == "one frame":
                ours_one = fac + it
                anchors = {}
                for solver in solvers:
                    t, T = run_cvxpy(sdm, idx, tg[0], lam, gamma, solver)
                    obj = objective(sdm, idx, T, tg[0], lam, gamma)
                    anchors[solver] = t
                    print(
                        f"  cvxpy {solver}: {t:.2f} s, objective rel. diff "
                        f"{(obj - ours_obj[0]) / ours_obj[0]:+.2e} (positive: ours lower)"
                    )
                fastest = min(anchors, key=anchors.get)
                print(
                    f"  speed-up vs fastest cvxpy ({fastest}) on one frame: "
                    f"{anchors[fastest] / ours_one:.1f}x"
                )
                if n <= 2000:
                    t, T = run_least_squares(sdm, idx, tg[0], lam, gamma, max_nfev=200)
                    obj = objective(sdm, idx, T, tg[0], lam, gamma)
                    print(
                        f"  least_squares(loss='huber', lsmr, 200 evals): {t:.2f} s, objective "
                        f"rel. diff {(obj - ours_obj[0]) / ours_obj[0]:+.2e} (a different "
                        "problem: its Huber loss also robustifies the K T residuals)"
                    )
            else:
                k = args.anchor_frames or len(tg)
                times, rel = [], []
                for f in range(k):
                    t, T = run_cvxpy(sdm, idx, tg[f], lam, gamma, fastest)
                    times.append(t)
                    rel.append(
                        (objective(sdm, idx, T, tg[f], lam, gamma) - ours_obj[f]) / ours_obj[f]
                    )
                seq = float(np.sum(times)) if k == len(tg) else float(np.median(times)) * len(tg)
                how = "measured" if k == len(tg) else f"median of {k} frames x {len(tg)}"
                print(
                    f"  cvxpy {fastest} sequence: {seq:.1f} s ({how}); objective rel. diff "
                    f"max |{np.max(np.abs(rel)):.2e}|"
                )
                print(f"  speed-up on the sequence: {seq / (fac + it):.1f}x")


if __name__ == "__main__":
    main()
