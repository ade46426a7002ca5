"""A synthetic left-ventricle analysis result for ``render_mesh.py --synthetic`` and the tests.

It offers what the scene code uses of ``sdm_logic.analyze``'s AnalysisResult
(``frame_grids()``, ``surfaces()``, ``curves`` as a real ``StrainCurves``) with
analytic strain fields, so the scene conversion can be checked value by value
without running the pipeline.
Positions are LPS mm; the long axis is tilted so that an LPS/RAS mix-up moves
every point.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pyvista as pv

from sdm_logic import strain as sdm_strain
from sdm_logic.strain import COMPONENTS

CENTER = np.array([31.0, -22.0, 14.0])  # LPS mm, base center
_AXIS = np.array([-0.45, 0.55, -0.70])  # LPS, base -> apex
LONG_AXIS = _AXIS / np.linalg.norm(_AXIS)


def _frame() -> np.ndarray:
    """Orthonormal columns (e1, e2, apex direction) of the LV's local frame in LPS."""
    e3 = LONG_AXIS
    e1 = np.cross(e3, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(e3, e1), e3])


def _shell(n_theta: int = 24, n_long: int = 10, n_wall: int = 3):
    """ED points (LPS), wall fraction, angle and normalized depth of a half-ellipsoid shell."""
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    lat = np.linspace(0.0, 0.45 * np.pi, n_long)  # 0 = base, towards the apex
    wall = np.linspace(0.0, 1.0, n_wall)
    w, la, th = np.meshgrid(wall, lat, theta, indexing="ij")
    a = 10.0 + 4.0 * w  # short semi-axis endo -> epi, mm
    c = 26.0 + 3.0 * w  # long semi-axis, mm
    local = np.stack(
        [a * np.cos(la) * np.cos(th), a * np.cos(la) * np.sin(th), c * np.sin(la)], axis=-1
    )
    points = CENTER + local.reshape(-1, 3) @ _frame().T
    return points, w.ravel(), th.ravel(), (la / lat[-1]).ravel(), (n_wall, n_long, n_theta)


def _cells(shape) -> np.ndarray:
    """Hexahedra of the (wall, latitude, angle) grid, periodic in angle, as tetrahedra."""
    n_wall, n_long, n_theta = shape

    def idx(w, la, t):
        return (w * n_long + la) * n_theta + (t % n_theta)

    tets = []
    for w in range(n_wall - 1):
        for la in range(n_long - 1):
            for t in range(n_theta):
                v = [idx(w, la, t), idx(w, la, t + 1), idx(w, la + 1, t + 1), idx(w, la + 1, t),
                     idx(w + 1, la, t), idx(w + 1, la, t + 1), idx(w + 1, la + 1, t + 1),
                     idx(w + 1, la + 1, t)]
                # Kuhn split along the 0-6 diagonal: conforming between neighboring hexahedra
                for a, b in ((1, 2), (2, 3), (3, 7), (7, 4), (4, 5), (5, 1)):
                    tets.append([v[0], v[a], v[b], v[6]])
    return np.array(tets)


def aha_segments(theta: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """AHA 17-segment numbers from circumferential angle (rad) and depth (0 base .. 1 apex)."""
    deg = np.degrees(theta) % 360.0
    seg = np.where(depth < 1 / 3, 1 + (deg // 60), 7 + (deg // 60))
    seg = np.where(depth >= 2 / 3, 13 + (deg // 90), seg)
    return np.where(depth > 0.97, 17, seg).astype(np.int32)


class SyntheticResult:
    """Analytic stand-in for ``sdm_logic``'s AnalysisResult (same accessors)."""

    def __init__(self, n_frames: int = 6, frame_interval: float = 0.012):
        self.frame_times = np.arange(n_frames) * frame_interval
        points, wall, theta, depth, shape = _shell()
        self.ed_points, self.wall, self.theta = points, wall, theta
        self.segments = aha_segments(theta, depth)
        self.cells = _cells(shape)
        self._shape = shape
        systole = np.sin(np.pi * np.arange(n_frames) / max(n_frames - 1, 1)) ** 2
        self.systole = systole  # (F,) 0 at ED
        modulation = 1.0 + 0.5 * np.cos(theta)
        base = {"Err": 0.35, "Ecc": -0.18, "Ell": -0.14, "Erc": 0.03, "Erl": -0.02, "Ecl": 0.05}
        self.strain = {
            c: systole[:, None] * base[c] * modulation[None, :] * (1.0 - 0.3 * wall[None, :])
            for c in COMPONENTS
        }
        radial = self.ed_points - CENTER
        radial -= (radial @ LONG_AXIS)[:, None] * LONG_AXIS
        radial /= np.linalg.norm(radial, axis=1, keepdims=True)
        self.displacement = systole[:, None, None] * (
            -1.6 * (1.0 - 0.5 * wall)[None, :, None] * radial[None]
            + 1.2 * LONG_AXIS[None, None, :]
        )

    @property
    def n_frames(self) -> int:
        return self.frame_times.size

    def _point_data(self, mesh, f: int, ids: np.ndarray | None = None) -> None:
        sel = slice(None) if ids is None else ids
        mesh.point_data["Displacement"] = self.displacement[f][sel]
        for c in COMPONENTS:
            mesh.point_data[c] = self.strain[c][f][sel]
        mesh.point_data["AHASegment"] = self.segments[sel]

    def frame_grids(self) -> list[pv.UnstructuredGrid]:
        grids = []
        for f in range(self.n_frames):
            cells = np.hstack([np.full((len(self.cells), 1), 4), self.cells]).ravel()
            grid = pv.UnstructuredGrid(
                cells, np.full(len(self.cells), pv.CellType.TETRA, np.uint8),
                self.ed_points + self.displacement[f],
            )
            self._point_data(grid, f)
            grid.field_data["SPACE"] = np.array(["LPS"])
            grids.append(grid)
        return grids

    def _surface(self, f: int, layer: int) -> pv.PolyData:
        n_wall, n_long, n_theta = self._shape
        n = n_long * n_theta
        ids = np.arange(layer * n, (layer + 1) * n)
        faces = []
        for la in range(n_long - 1):
            for t in range(n_theta):
                a, b = la * n_theta + t, la * n_theta + (t + 1) % n_theta
                faces += [3, a, b, b + n_theta, 3, a, b + n_theta, a + n_theta]
        surface = pv.PolyData(self.ed_points[ids] + self.displacement[f][ids], np.array(faces))
        self._point_data(surface, f, ids)
        return surface

    def surfaces(self) -> tuple[list[pv.PolyData], list[pv.PolyData]]:
        """Endocardial (inner layer) and epicardial (outer layer) surfaces per frame."""
        outer = self._shape[0] - 1
        return ([self._surface(f, 0) for f in range(self.n_frames)],
                [self._surface(f, outer) for f in range(self.n_frames)])

    @property
    def curves(self):
        """``sdm_logic.strain.curves`` of the analytic strain (a real ``StrainCurves``)."""
        values = np.stack([self.strain[c] for c in COMPONENTS], axis=-1)  # (F, n, 6)
        return sdm_strain.curves(SimpleNamespace(values=values, segments=self.segments),
                                 frame_times=self.frame_times)
