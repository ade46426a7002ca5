"""The paper's synthetic validation (Yu et al., IPMI 2013, Sec. 3.1 and Fig. 2).

A thick-walled, truncated prolate ellipsoid of mouse-LV size is filled with
points on short-axis (SA) slices: rings evenly spaced in radius between endo-
and epicardium, points evenly spaced in angle on every ring, slices evenly
spaced along the long axis (z, apex at negative z, base plane at z = 0).  All
points of 20 % of the SA slices, at equal intervals, are control points.

Every sample deforms the model by a random global transformation (applied in
this order; ranges in :class:`Perturbation`):

1. twist about the long axis, ``phi(z) = tau z`` with the total apex-to-base
   twist ``tau * length`` uniform in ``[-twist_deg, twist_deg]``;
2. scaling, radial ``U(radial_scale)`` and longitudinal ``U(long_scale)``;
3. rotation by ``U(0, rotation_deg)`` about a uniformly random axis;
4. translation, each component ``U(-translation, translation)`` mm.

The control points then get Gaussian noise (standard deviation ``sigma`` per
coordinate, mm) and a few of them, chosen at random, a gross error: a
displacement in a uniformly random direction with length
``U(outlier_range) x`` the median neighbor distance.  LDM (Eq. 3), SDM-L1
(Eq. 4) and SDM-L1+L2 (Eq. 5) reconstruct all points from the corrupted
control points; the error of a sample is the mean Euclidean distance of the
non-control points to their true positions (mm).  LDM and SDM-L1+L2 use the
stiffness ``lambda = lam``; in Eq. 4 ``lambda`` is a length, and SDM-L1 uses
``lam x gamma`` (the weight of Eq. 5 on residuals beyond ``gamma / 2``; see
:class:`ValidationSettings`), so that every error scales with the length unit.

The three experiments of Fig. 2 vary one factor at a time: (a) ``gamma`` of
SDM-L1+L2 (LDM and SDM-L1 as reference lines), (b) the noise ``sigma`` at a
fixed number of outliers, (c) the number of outliers at a fixed ``sigma``.
Within an experiment every setting sees the same samples (common random
numbers: the same motions, the same standard-normal noise scaled by
``sigma``, nested outlier sets), so differences between settings are not
sampling noise.  The default noise is ``sigma = 0.1 x`` the median neighbor
distance, the level at which the paper's default ``gamma`` (one tenth of the
median neighbor distance) is the noise level.

One factorization of the model serves every sample, setting and method: the
solver's dense control-space responses make each iteration one matrix
product over all samples at once.

Outputs (:func:`write_validation`, ``sdm validate``): ``gamma.csv``,
``noise.csv``, ``outliers.csv`` with columns ``setting, method, mean, std,
median`` (errors in mm), PNG plots in the style of Fig. 2 and ``summary.json``.
"""

from .experiments import Experiment, ValidationResult, ValidationSettings, run_validation
from .output import write_validation, write_validation_into
from .synthetic import LVShape, Perturbation, SyntheticLV, random_motions, synthetic_lv

__all__ = [
    "LVShape",
    "SyntheticLV",
    "Perturbation",
    "ValidationSettings",
    "Experiment",
    "ValidationResult",
    "synthetic_lv",
    "random_motions",
    "run_validation",
    "write_validation",
    "write_validation_into",
]
