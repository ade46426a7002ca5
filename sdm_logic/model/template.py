"""The standard LV template: truncated prolate spheroids for endo- and epicardium.

The paper registers "a standard LV surface model" to the contours; SDM
generates its template analytically.  In the template frame (dimensionless,
epicardial equatorial radius 1, ``z`` along the long axis from apex to base,
origin at the center of the spheroids):

* epicardium: spheroid with semi-axes ``(1, 1, 2.0)``, apex at ``z = -2.0``;
* endocardium: spheroid with semi-axes ``(0.64, 0.64, 1.75)``: lateral wall
  0.36, apical wall 0.25 (thinner apex);
* the anatomical base is the plane ``z = 0.5`` (the base narrows slightly above
  the equator), so apex-to-base length / outer radius = 2.5, between typical
  mouse (~2.2) and human (~3) hearts.

The template is fitted cut at its base plane; the fitted transformation is
then applied to surfaces that continue further up, to ``z = 0.5 + extension``,
so that the output surfaces cover the data's base plane, where the model cuts
them, even where the fit ends slightly below it.
Vertices come from a subdivided icosahedron (near-uniform density) scaled to the
spheroid; normals point away from the cavity (into the wall for the
endocardium).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError

if TYPE_CHECKING:
    import pyvista as pv

__all__ = ["LVTemplate"]


@dataclass(frozen=True)
class LVTemplate:
    """Truncated prolate-spheroid LV template (module docstring).

    Attributes
    ----------
    epi_axes, endo_axes : tuple of float
        Equatorial and long semi-axes of the epi- and endocardial spheroids.
    base : float
        ``z`` of the anatomical base plane.
    extension : float
        How far above ``base`` the surfaces continue (cut off after fitting);
        the registered template can end up to about a third of a unit below the
        data's base plane.
    """

    epi_axes: tuple[float, float] = (1.0, 2.0)
    endo_axes: tuple[float, float] = (0.64, 1.75)
    base: float = 0.5
    extension: float = 0.8

    def __post_init__(self) -> None:
        (ao, co), (ai, ci) = self.epi_axes, self.endo_axes
        if not (0 < ai < ao and 0 < ci < co):
            raise ParameterError("LVTemplate: the endocardium must lie inside the epicardium")
        if not -ci < self.base < ci or self.extension < 0:
            raise ParameterError("LVTemplate: the base plane must cut both spheroids")

    @property
    def apex(self) -> np.ndarray:
        """Epicardial apex, ndarray of shape (3,)."""
        return np.array([0.0, 0.0, -self.epi_axes[1]])

    @property
    def length(self) -> float:
        """Epicardial apex to base plane."""
        return self.base + self.epi_axes[1]

    def surfaces(
        self, subdivisions: int = 3, *, extended: bool = True
    ) -> tuple[pv.PolyData, pv.PolyData]:
        """Endo- and epicardial template surfaces (triangles, open base).

        Parameters
        ----------
        subdivisions : int, default 3
            Icosphere subdivision level (3: ~500 vertices per surface, 5: ~8000).
        extended : bool, default True
            Cut at ``base + extension`` (True) or at the base plane (False).

        Returns
        -------
        endo, epi : pyvista.PolyData
        """
        import pyvista as pv

        if not 1 <= subdivisions <= 7:
            raise ParameterError(f"subdivisions must be in [1, 7], got {subdivisions}")
        top = self.base + (self.extension if extended else 0.0)
        out = []
        for a, c in (self.endo_axes, self.epi_axes):
            sphere = pv.Icosphere(radius=1.0, nsub=subdivisions)
            sphere.points = np.asarray(sphere.points) * np.array([a, a, c])
            cut = sphere.clip(normal=(0, 0, 1), origin=(0, 0, top), invert=True)
            out.append(cut.triangulate().clean())
        return out[0], out[1]
