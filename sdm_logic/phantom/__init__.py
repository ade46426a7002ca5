"""Tagged cardiac MRI digital phantom with analytic ground-truth motion and strain.

A thick-walled truncated prolate LV (mouse-sized by default) moves with an
analytic, smooth and invertible map (:class:`LVMotion`): radial thickening,
circumferential and longitudinal shortening, apex-to-base twist, and an
optional infarct territory with little or no active contraction.  The
simulator forms 1-1 SPAMM tagged cine images (grid or stripes per plane kind,
any tag angle, raised-cosine or signed magnitude-SPAMM signal) of SA and LA
planes with tag fading, a faster relaxing blood tag, static chest-wall
tissue, partial volume, point-spread blur and Rician noise (:mod:`.imaging`).
Protocols: ``PhantomParameters()`` (= ``PhantomParameters.preset("mouse")``)
and ``PhantomParameters.preset("human")``; ``params.scaled(length, time)``
multiplies every length and time.

API
---
``ph = simulate(PhantomParameters(...), seed=0, progress=None)`` returns a
:class:`Phantom`:

- ``ph.study`` - :class:`~sdm_logic.imageio.CineStudy`: SA planes ``SA0..`` base
  to apex, then ``LA1..LAm`` at ``la_angles_deg`` about the long axis
  (default ``LA1`` 4-chamber and ``LA2``); ED labels (2 myocardium,
  3 blood pool: a pixel takes the label of its center on the slice center);
  ``rv_insertion`` (anterior RV insertion on the mid-ventricular epicardium).
- ``ph.motion`` - :class:`LVMotion`: ``forward(X, frame)``, ``inverse(x, frame)``,
  ``displacement``, ``trajectories(X) -> (F, n, 3)``,
  ``deformation_gradient(X, frame) -> (..., 3, 3)``,
  ``strain(X, frame) -> (..., 6)`` (Err Ecc Ell Erc Erl Ecl, Green-Lagrange wrt
  ED in the cardiac frame of the reference configuration),
  ``cardiac_frame(X)``, ``inside_myocardium(X)``, ``inside_cavity(X)``,
  ``contractility(X)``, ``wall_coordinates(X)``, ``sample_myocardium()``,
  ``apex``, ``base_center``, ``long_axis`` (unit, apex -> base),
  ``endo_surface``/``epi_surface`` (pyvista), ``frame_times``.
- ``ph.tag_phase(plane_index, X) -> (..., K)`` - unwrapped ED tag phases of
  material points for the ``K`` tag directions of that plane (2 grid,
  1 stripes; ``ph.tags[plane_index]``).
- ``ph.tag_angles_deg(plane_index) -> (K,)`` - angles (deg, [0, 180)) of the
  tag normals in the image axes ``(i, j)`` of that plane.
- ``ph.apparent_inplane(plane_index, ij_ed (m, 2), frame) -> (m, 2)`` - where
  the tag point seen at pixel ``ij_ed`` at ED appears in the same plane at
  ``frame`` (the in-plane crossing of the material curve with the same pair of
  tag phases; NaN outside the myocardium).
- ``ph.ground_truth(points=None)`` - dict of arrays (``ground_truth.npz``).
- ``ph.es_frame`` - frame closest to end-systole.

``write_phantom(ph, out_dir, force=False)`` writes (atomically) ``sa.nii.gz``, ``la1.nii.gz`` ...
(one per LA plane), the matching ``*_labels.nii.gz``, ``ground_truth.npz`` and
``phantom.json``; ``preview_figure(ph, png)`` draws the figure of ``docs/phantom.md``.
``variant_parameters(k, seed=0, base=None)`` are the parameters of variant
``k`` of the physiological spread (``sdm demo``'s Table 1, ``--cohort``).

Guarantees (tested): ``inverse(forward(X))`` equals ``X`` to 1e-9 mm;
``det F = 1 - s(t) volume_change a`` lies in ``[1 - volume_change, 1]``
(``a`` = contractility); the complex-step deformation gradient matches central
differences.
"""

from .imaging import TagPattern
from .motion import LVMotion, activation_curve
from .output import preview_figure, write_phantom, write_phantom_into
from .parameters import PRESETS, PhantomParameters
from .simulate import Phantom, simulate
from .variants import variant_parameters

__all__ = [
    "PhantomParameters",
    "PRESETS",
    "LVMotion",
    "Phantom",
    "TagPattern",
    "simulate",
    "write_phantom",
    "write_phantom_into",
    "preview_figure",
    "activation_curve",
    "variant_parameters",
]
