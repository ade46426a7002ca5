"""The simulated study and its ground truth (:func:`simulate`, :class:`Phantom`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..imageio import CineStudy
from .imaging import TagPattern, plane_geometries, render_planes, tag_pattern
from .motion import LVMotion
from .parameters import PhantomParameters

__all__ = ["Phantom", "simulate"]


@dataclass
class Phantom:
    """A simulated tagged cine study with its analytic ground truth.

    Attributes
    ----------
    params : PhantomParameters
        Settings it was made with.
    study : CineStudy
        SA planes (base to apex), then ``LA1..LAm`` (``params.la_view_angles``;
        default ``LA1`` 4-chamber and ``LA2``); ED labels (empty myocardium in
        SA slices beyond the heart) and ``rv_insertion`` set; ``metadata["phantom"]`` holds the
        parameters and seed.
    motion : LVMotion
        Analytic motion, strain and ED geometry.
    tags : list of TagPattern
        Tag pattern of each plane (same order as ``study.planes``): two
        directions for a grid, one for stripes.
    seed : int
        Seed of the noise.
    """

    params: PhantomParameters
    study: CineStudy
    motion: LVMotion
    tags: list[TagPattern]
    seed: int

    @property
    def es_frame(self) -> int:
        """Index of the frame closest to end-systole."""
        t_es = self.params.systole_fraction * self.params.cycle_length
        return int(np.argmin(np.abs(self.motion.frame_times - t_es)))

    def _plane(self, plane_index: int, *, grid: bool = False):
        if not isinstance(plane_index, int | np.integer) or not 0 <= plane_index < len(self.tags):
            raise InputError(
                f"plane_index must be in [0, {len(self.tags)}) (index into study.planes), "
                f"got {plane_index!r}"
            )
        tag = self.tags[plane_index]
        if grid and tag.n_sets != 2:
            raise InputError(
                f"plane {self.study.planes[plane_index].name} has stripe tags: tag points "
                "(crossings of two tag sets) exist only in grid-tagged planes"
            )
        return self.study.planes[plane_index].geometry, tag

    def tag_intersections(self, plane_index: int, mask: np.ndarray | None = None) -> np.ndarray:
        """True ED pixel positions ``(P, 2)`` as ``(i, j)`` of the dark tag crossings.

        Only crossings whose nearest pixel lies in ``mask`` (default: the ED
        myocardium of the plane) are returned: the points a tracker should find.
        Grid-tagged planes only (:class:`InputError` for stripes).
        """
        geo, tag = self._plane(plane_index, grid=True)
        plane = self.study.planes[plane_index]
        if mask is None:
            mask = plane.labels == self.study.myocardium_label
        k = 2 * np.pi / tag.spacings
        a = k[:, None] * (tag.directions @ (geo.basis * geo.spacing))
        b = k * (tag.directions @ (geo.origin - tag.origin))
        rows, cols = mask.shape
        corners = np.array([[0, 0], [cols, 0], [0, rows], [cols, rows]], float) @ a.T + b
        lo, hi = np.floor(corners.min(0) / (2 * np.pi)), np.ceil(corners.max(0) / (2 * np.pi))
        n1, n2 = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        phases = np.stack([n1.ravel(), n2.ravel()]) * 2 * np.pi
        ij = np.linalg.solve(a, phases - b[:, None]).T
        r = np.round(ij).astype(int)
        ok = (r[:, 0] >= 0) & (r[:, 0] < cols) & (r[:, 1] >= 0) & (r[:, 1] < rows)
        ij, r = ij[ok], r[ok]
        return ij[mask[r[:, 1], r[:, 0]]]

    def tag_angles_deg(self, plane_index: int) -> np.ndarray:
        """Angles ``(K,)`` (deg in [0, 180), to 1e-9) of the tag normals in the image axes.

        Measured from the image ``i`` axis (columns) toward ``j`` (rows), as a
        tag detector sees the wave vectors ``(cos a, sin a)`` in ``(i, j)``.
        """
        geo, tag = self._plane(plane_index)
        d = tag.directions @ geo.basis  # (K, 2): (i, j) components
        return np.round(np.rad2deg(np.arctan2(d[:, 1], d[:, 0])), 9) % 180.0  # no 180 - 1e-15

    def tag_phase(self, plane_index: int, X: np.ndarray) -> np.ndarray:
        """Unwrapped ED tag phases ``(..., K)`` (rad) of material points ``X (..., 3)``.

        The ``K`` (2 grid, 1 stripes) components belong to the tag directions of plane
        ``plane_index`` (``tags[plane_index].directions``).
        """
        return self._plane(plane_index)[1].phase(X)

    def apparent_inplane(
        self, plane_index: int, ij_ed: np.ndarray, frame: int, *, tol: float = 1e-10
    ) -> np.ndarray:
        """Where tag points of a plane appear in that plane at ``frame``.

        Definition: the tag point seen at pixel ``ij_ed`` on the slice center
        at ED carries two tag phases; at ``frame`` the material with this pair
        of phases forms a curve (the intersection of the two deformed tag
        surfaces), and the apparent position is where that curve crosses the
        center of the same (fixed) imaging plane.  For SA planes this is not
        the material point itself, which moves through the plane; it is what
        tag tracking can see.  Grid-tagged planes only (:class:`InputError`
        for stripes, whose single phase does not fix an in-plane point).

        Parameters
        ----------
        plane_index : int
            Index into ``study.planes``.
        ij_ed : ndarray of shape (m, 2)
            Continuous pixel indices ``(i, j)`` at ED.
        frame : int
            Frame index.
        tol : float, default 1e-10
            Newton convergence in pixels.

        Returns
        -------
        ij : ndarray of shape (m, 2)
            Apparent pixel positions; NaN where the ED point or the crossing is
            not in the myocardium.
        """
        geo, tag = self._plane(plane_index, grid=True)
        m = self.motion
        ij0 = np.asarray(ij_ed, float).reshape(-1, 2)
        X0 = geo.index_to_physical(ij0)
        phi0 = tag.phase(X0)
        ok = m.inside_myocardium(X0)
        ij = ij0.copy()
        ij[ok] = geo.physical_to_index(m.forward(X0[ok], frame))
        dphi_dx = (2 * np.pi / tag.spacings)[:, None] * tag.directions  # (2, 3)
        dx_dij = geo.basis * geo.spacing  # (3, 2)
        active = ok.copy()
        for _ in range(30):
            if not active.any():
                break
            X = m.inverse(geo.index_to_physical(ij[active]), frame)
            good = np.all(np.isfinite(X), axis=1)
            idx = np.nonzero(active)[0]
            ok[idx[~good]] = active[idx[~good]] = False
            idx, X = idx[good], X[good]
            r = tag.phase(X) - phi0[idx]
            J = dphi_dx @ np.linalg.inv(m.deformation_gradient(X, frame)) @ dx_dij
            step = np.linalg.solve(J, -r[..., None])[..., 0]
            ij[idx] += step
            active[idx[np.max(np.abs(step), axis=1) <= tol]] = False
        ok &= ~active
        ok[ok] = m.inside_myocardium(m.inverse(geo.index_to_physical(ij[ok]), frame))
        ij[~ok] = np.nan
        return ij

    def ground_truth(self, points: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Arrays to score against (the content of ``ground_truth.npz``).

        Parameters
        ----------
        points : ndarray of shape (n, 3), optional
            ED points, mm; default a grid of 0.3 ED wall thicknesses (0.3 mm
            for the mouse) filling the ED myocardium.

        Returns
        -------
        truth : dict
            ``points (n,3)``, ``positions (F,n,3)``, ``strain (F,n,6)`` (Err Ecc
            Ell Erc Erl Ecl), ``det_F (F,n)``, ``contractility (n,)``,
            ``frame_times (F,)``, ``apex``, ``base_center``, ``long_axis``,
            ``rv_insertion`` (3,), ``es_frame``, ``tag_directions (P,2,3)``,
            ``tag_origins (P,3)``, ``tag_spacing``, ``tag_spacings (P,2)``
            (per plane and set, mm), ``plane_names (P,)`` (``tag_directions[p, 1]``
            and ``tag_spacings[p, 1]`` are NaN in a stripe-tagged plane).
        """
        m = self.motion
        spacing = 0.3 * self.params.wall_thickness
        X = m.sample_myocardium(spacing) if points is None else np.asarray(points, float)
        n_frames = len(m.frame_times)
        grads = [m.deformation_gradient(X, f) for f in range(n_frames)]
        return {
            "points": X,
            "positions": m.trajectories(X),
            "strain": np.stack([m.strain(X, f) for f in range(n_frames)]),
            "det_F": np.stack([np.linalg.det(F) for F in grads]),
            "contractility": m.contractility(X),
            "frame_times": m.frame_times,
            "apex": m.apex,
            "base_center": m.base_center,
            "long_axis": m.long_axis,
            "rv_insertion": self.study.rv_insertion,
            "es_frame": np.array(self.es_frame),
            "tag_directions": np.stack([_two_rows(t.directions) for t in self.tags]),
            "tag_origins": np.stack([t.origin for t in self.tags]),
            "tag_spacing": np.array(self.params.tag_spacing),
            "tag_spacings": np.stack([_two_rows(t.spacings[:, None])[:, 0] for t in self.tags]),
            "plane_names": np.array([p.name for p in self.study.planes]),
        }


def _two_rows(rows: np.ndarray) -> np.ndarray:
    """Per-set rows ``(K, n)`` padded with NaN rows to ``(2, n)``."""
    return np.vstack([rows, np.full((2 - len(rows), rows.shape[1]), np.nan)])


def _rv_insertion(motion: LVMotion) -> np.ndarray:
    """Anterior RV insertion: the epicardium at local angle 0, mid-ventricle."""
    z = motion.z_apex + 0.5 * motion.params.long_axis_length
    cm = -z / (motion.d * motion.u_epi)
    rho = motion.d * np.sqrt(motion.u_epi**2 - 1) * np.sqrt(1 - cm * cm)
    return motion.to_lps(np.array([rho, 0.0, z]))


def simulate(
    params: PhantomParameters | None = None,
    *,
    seed: int = 0,
    progress: bool | Callable[[int, int], None] | None = None,
) -> Phantom:
    """Simulate a tagged cine study with analytic ground truth, in memory.

    Parameters
    ----------
    params : PhantomParameters, optional
        Defaults: a mouse study at 7 T (:class:`PhantomParameters`; see
        :meth:`PhantomParameters.preset` for the human protocol).
    seed : int, default 0
        Seed of the Rician noise (the only random draw).
    progress : bool or callable, optional
        True shows a tqdm bar; a callable receives ``(done, total)`` image counts.

    Returns
    -------
    Phantom
        Study, motion and tag patterns.
    """
    p = PhantomParameters() if params is None else params
    motion = LVMotion(p)
    geos = plane_geometries(p, motion)
    tags = [tag_pattern(p, g, kind, motion.long_axis) for g, kind, _ in geos]
    rng = np.random.default_rng(seed)
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(geos) * p.n_frames, desc="phantom", unit="image")

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

    try:
        planes = render_planes(p, motion, geos, tags, rng, progress or None)
    finally:
        if bar is not None:
            bar.close()
    study = CineStudy(
        planes,
        motion.frame_times,
        rv_insertion=_rv_insertion(motion),
        name=f"phantom-{seed}",
        metadata={"phantom": p.to_dict(), "seed": seed},
    )
    return Phantom(p, study, motion, tags, seed)
