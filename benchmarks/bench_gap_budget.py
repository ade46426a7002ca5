"""Where sparse SA coverage loses radial strain: the budget from the fit to the truth.

    python benchmarks/bench_gap_budget.py [--seed 0]
        [--set n_sa=3 sa_spacing=1.8 sa_base_offset=1.2]

Simulates the phantom (mouse defaults otherwise), analyzes it with SDM-L1+L2
and prints the end-systolic Err of the mid-ventricular model points (AHA
segments 7-12) by transmural third of the true wall (endo / mid / epi) and in
all, for fields that each remove one source of error from the one above:

- the analysis as it runs (SDM-L1+L2, second fit to the tag-line crossings);
- LDM to the raw tracks (no sparse errors, no crossing correction);
- per plane, the slope of the ES radial displacement against the ED radius of its
  tracks / the apparent tag positions / the material points (tracking error, then the
  through-plane motion), and LDM with only its tracks replaced by the truth;
- LDM with the SA tracks replaced by the truth (true material positions);
- LDM to the true positions of every control point, in-plane, then in 3D;
- LDM to the true 3D positions of every model point inside an SA slice;
- no model: the truth sampled at the SA heights, interpolated linearly in
  height at a fixed LPS position (what a smooth field in global coordinates
  can do), then along the wall (same transmural depth and angle of the
  phantom's prolate wall coordinates);
- the strain estimator applied to the true positions, and the analytic truth.

Last, the paper's energy with each point's transform acting on an embedding
that appends the unit radial vector about the model's long axis to the
coordinates (``(x, e_r, 1)``, 6 columns): a thickening whose direction
rotates around the ring is then affine in the embedding and costs no
internal energy.  It prints the analysis and the 3D-controls row with it, and
the ES median position error of both analyses (in all and per fifth of the LV
length).
"""

from __future__ import annotations

import numpy as np
from phantom_args import analyzed_phantom

from sdm_logic.pipeline import _fit, control_observations
from sdm_logic.solver import SparseDeformableModel
from sdm_logic.solver.system import build_K, normalize
from sdm_logic.strain import compute, green_lagrange, to_cardiac

THIRDS = ((-np.inf, 1 / 3), (1 / 3, 2 / 3), (2 / 3, np.inf))  # transmural w, 0 endo .. 1 epi


def radial_embedding(model) -> np.ndarray:
    """``((x - c) / s, e_r, 1)`` of the model points, (n, 6); ``e_r`` in the plane normal to
    the long axis, 2 components."""
    vh, _, _ = normalize(model.points)
    ax = model.long_axis
    d = model.points - model.base_center
    perp = d - np.outer(d @ ax, ax)
    e1 = np.linalg.svd(np.eye(3) - np.outer(ax, ax))[0][:, 0]
    e2 = np.cross(ax, e1)
    er = np.stack([perp @ e1, perp @ e2], axis=1) / np.linalg.norm(perp, axis=1)[:, None]
    return np.column_stack([vh[:, :3], er, vh[:, 3]])


def model_with(result, embedding: np.ndarray | None) -> SparseDeformableModel:
    """The analysis's model, its transforms acting on ``embedding`` when given."""
    sdm = SparseDeformableModel(result.model.points, graph=result.model.graph)
    if embedding is not None:
        sdm._vh = embedding
        sdm.K = build_K(embedding, result.model.graph)
    return sdm


class Budget:
    """The phantom, its analysis and the truth at the model points."""

    def __init__(self, phantom, result) -> None:
        self.phantom, self.result = phantom, result
        self.es, pts, motion = phantom.es_frame, result.model.points, phantom.motion
        true = np.stack([motion.forward(pts, f) for f in range(result.study.n_frames)])
        self.defined = np.isfinite(true).all(axis=(0, 2))
        self.true = np.where(self.defined[None, :, None], true, result.positions)
        seg = result.strain.segments
        self.mid = (seg >= 7) & (seg <= 12) & self.defined
        self.w = motion.wall_coordinates(pts)[0]
        sa = [p.geometry for p in result.study.sa_planes]
        height = (pts - sa[0].origin) @ sa[0].normal
        self.slices = np.sort([(g.origin - sa[0].origin) @ sa[0].normal for g in sa])
        self.in_slice = np.flatnonzero(
            np.min(np.abs(height[:, None] - self.slices[None]), axis=1) < sa[0].thickness / 2)
        self.basis, self.used, _ = control_observations(result.study, result.tracks)
        tr = result.tracks
        self.valid = tr.valid[:, self.used]
        self.tracked = np.where(self.valid[:, :, None], tr.positions[:, self.used], np.nan)
        ed = tr.ed_positions[self.used]
        true_ctrl = np.stack([motion.forward(ed, f) for f in range(result.study.n_frames)])
        self.true_ctrl = np.where(np.isfinite(true_ctrl), true_ctrl, self.tracked)
        sa_names = {p.name for p in result.study.sa_planes}
        self.on_sa = np.array([result.study.planes[k].name in sa_names
                               for k in tr.plane[self.used]])

    def row(self, label: str, positions: np.ndarray | None = None, err: np.ndarray | None = None):
        """Print the ES Err of ``positions`` (F, n, 3), or of the given (n,) field ``err``."""
        if err is None:
            r = self.result
            err = compute(r.model, positions, reference=0,
                          rv_insertion=r.study.rv_insertion).values[self.es][:, 0]
        cells = [err[self.mid & (self.w >= lo) & (self.w < hi)].mean() for lo, hi in THIRDS]
        print(f"{label:62s} " + "  ".join(f"{c:+.3f}" for c in cells)
              + f"  {err[self.mid].mean():+.3f}", flush=True)

    def ldm(self, sdm, idx, targets, basis=None, valid=None) -> np.ndarray:
        """LDM fit at the analysis's ``lam``, (F, n, 3) mm."""
        return sdm.fit(idx, targets, method="ldm", lam=self.result.params.lam, basis=basis,
                       valid=valid).positions

    def analysis(self, sdm) -> np.ndarray:
        """The analysis's own fit (method, lam, crossing correction) with ``sdm``, (F, n, 3)."""
        r = self.result
        system = sdm.system(r.model.control_idx, lam=r.params.lam, basis=self.basis[self.used])
        return _fit(sdm, system, r.study, r.model, r.tracks, self.used, r.params).positions

    def es_error(self, positions: np.ndarray) -> str:
        """Median ES distance to the true positions over the model points, in all and per
        fifth of the LV length from the apex, mm."""
        d = np.linalg.norm(positions[self.es] - self.true[self.es], axis=1)[self.defined]
        zeta = self.phantom.motion.wall_coordinates(self.result.model.points)[1][self.defined]
        fifth = np.clip((zeta * 5).astype(int), 0, 4)
        return f"{np.median(d):.4f} (" + " / ".join(
            f"{np.median(d[fifth == k]):.3f}" for k in range(5)) + ")"

    def per_plane(self, sdm) -> None:
        """Per plane: the ES slope of the radial displacement against the ED radius about the
        long axis of its tracks / where the tags appear in the plane
        (:meth:`~sdm_logic.phantom.Phantom.apparent_inplane`) / the material points, and
        the LDM fit with only its tracks replaced by the material truth.  Grid-tagged planes."""
        r, tr = self.result, self.result.tracks
        ed, plane = tr.ed_positions[self.used], tr.plane[self.used]
        d = ed - r.model.apex
        perp = d - np.outer(d @ r.model.long_axis, r.model.long_axis)
        radius = np.linalg.norm(perp, axis=1)
        e_r = perp / radius[:, None]
        for k, p in enumerate(r.study.planes):
            sel = (plane == k) & self.valid[self.es]
            if not sel.any():
                continue
            seen = self.phantom.apparent_inplane(k, tr.pixels[0, self.used], self.es)
            apparent = p.geometry.index_to_physical(np.where(sel[:, None], seen, 0.0))
            sel &= np.isfinite(seen).all(axis=1)
            slopes = [np.polyfit(radius[sel], ((x - ed) * e_r).sum(axis=1)[sel], 1)[0]
                      for x in (self.tracked[self.es], apparent, self.true_ctrl[self.es])]
            mixed = np.where((plane == k)[None, :, None], self.true_ctrl, self.tracked)
            self.row(f"LDM, {p.name} tracks replaced (slope {slopes[0]:.2f} / {slopes[1]:.2f}"
                     f" / {slopes[2]:.2f})", self.ldm(sdm, r.model.control_idx, mixed,
                                                      self.basis[self.used], self.valid))

    def sampled(self, along_wall: bool) -> np.ndarray:
        """The true displacement at the SA heights, linear in height between them, (F, n, 3)."""
        motion, pts = self.phantom.motion, self.result.model.points
        q = motion.to_local(pts)
        u, _ = motion._prolate(q[:, 0], q[:, 1], q[:, 2])
        zs = np.sort([motion.to_local(p.geometry.origin)[2] for p in self.result.study.sa_planes])
        z = np.clip(q[:, 2], zs[0], zs[-1])
        k = np.clip(np.searchsorted(zs, z) - 1, 0, len(zs) - 2)
        t = ((z - zs[k]) / (zs[k + 1] - zs[k]))[None, :, None]
        out = pts[None] + (1 - t) * self._shifted(q, u, zs[k], along_wall) \
            + t * self._shifted(q, u, zs[k + 1], along_wall)
        return np.where(np.isfinite(out), out, self.true)

    def _shifted(self, q, u, z, along_wall: bool) -> np.ndarray:
        """True displacements (F, n, 3) of the points moved to local height ``z``: straight
        along the axis, or along the wall at constant prolate ``u`` and angle."""
        motion = self.phantom.motion
        rho = np.hypot(q[:, 0], q[:, 1])
        if along_wall:
            c = np.clip(-z / (motion.d * u), -1, 1)
            rho_z = motion.d * np.sqrt(u * u - 1) * np.sqrt(1 - c * c)
        else:
            rho_z = rho
        scale = rho_z / np.where(rho > 0, rho, 1)
        X = motion.to_lps(np.column_stack([q[:, 0] * scale, q[:, 1] * scale,
                                           np.broadcast_to(z, rho.shape)]))
        return np.stack([motion.forward(X, f) for f in range(self.result.study.n_frames)]) - X


def main() -> None:
    phantom, result = analyzed_phantom(__doc__.splitlines()[0], "n_sa=3 sa_spacing=1.8")
    b = Budget(phantom, result)
    ctrl, paper = result.model.control_idx, model_with(result, None)
    print(f"SA planes at {np.round(b.slices, 2).tolist()} mm; {b.mid.sum()} mid-ventricular "
          f"model points, {len(ctrl)} control points, {len(b.in_slice)} model points in a slice")
    print(f"{'ES Err of the mid-ventricular points':62s} endo    mid    epi    all")
    b.row("analysis (SDM-L1+L2, crossing correction)", result.positions)
    b.row("LDM to the raw tracks", b.ldm(paper, ctrl, b.tracked, b.basis[b.used], b.valid))
    b.per_plane(paper)
    sa_true = np.where(b.on_sa[None, :, None], b.true_ctrl, b.tracked)
    b.row("LDM, SA tracks replaced by the truth", b.ldm(paper, ctrl, sa_true, b.basis[b.used],
                                                        b.valid))
    b.row("LDM to the true control positions, in-plane",
          b.ldm(paper, ctrl, b.true[:, ctrl], b.basis[b.used]))
    b.row("LDM to the true control positions, 3D", b.ldm(paper, ctrl, b.true[:, ctrl]))
    b.row("LDM to the true 3D positions of every in-slice point",
          b.ldm(paper, b.in_slice, b.true[:, b.in_slice]))
    b.row("no model: truth at the SA heights, linear in height (LPS)", b.sampled(False))
    b.row("no model: truth at the SA heights, linear along the wall", b.sampled(True))
    b.row("strain estimator on the true positions", b.true)
    F = phantom.motion.deformation_gradient(result.model.points, b.es)
    F[~b.defined] = np.eye(3)
    b.row("analytic truth", err=to_cardiac(green_lagrange(F[None]), result.strain.frame)[0][:, 0])
    radial = model_with(result, radial_embedding(result.model))
    b.row("radial embedding: LDM to the true control positions, 3D",
          b.ldm(radial, ctrl, b.true[:, ctrl]))
    embedded = b.analysis(radial)
    b.row("radial embedding: analysis (SDM-L1+L2, crossing correction)", embedded)
    print(f"ES median position error, mm (per fifth from the apex): analysis "
          f"{b.es_error(result.positions)}, radial embedding {b.es_error(embedded)}")


if __name__ == "__main__":
    main()
