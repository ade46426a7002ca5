"""Deformation gradients, Green-Lagrange strain, the cardiac frame and AHA segments.

The strain analysis of the paper (Sec. 3.2) on the motion of the meshless model.

Deformation gradient
    At every model point ``i`` the gradient ``F_i`` minimizes the weighted
    least-squares misfit over its neighborhood ``N(i)`` in the neighbor graph,

    .. math:: F_i = \\arg\\min_F \\sum_{j \\in N(i)} w_{ij}
              \\left| (x_j - x_i) - F (X_j - X_i) \\right|^2
              = B_i A_i^{-1},

    with ``A_i = sum_j w_ij dX dX^T`` and ``B_i = sum_j w_ij dx dX^T``.  The
    estimate is exact for affine motions; for smooth nonlinear motions it is
    first-order accurate in the neighbor spacing ``h`` on irregular
    neighborhoods and second-order on point-symmetric ones (lattice interior),
    because the odd moments of ``dX`` vanish there.  ``order=2`` fits
    ``dx = F dX + H(dX, dX) / 2`` instead and keeps ``F``: second-order
    accurate on irregular neighborhoods too, including the wall surfaces,
    at the price of more sensitivity to noise in the positions.

    A neighborhood whose offsets are (nearly) coplanar leaves ``A_i`` singular.
    Such points (``lambda_min(A_i) / lambda_max(A_i) < rcond``) fall back to
    their two-ring neighborhood (neighbors of neighbors, weighted with the
    graph's Gaussian ``exp(-d^2 / 2 h^2)``, ``h`` = median edge length); if that
    is still degenerate a :class:`~sdm_logic.errors.GraphError` is raised.

Strain
    Green-Lagrange ``E = (F^T F - I) / 2`` relative to the reference frame,
    expressed in the cylindrical cardiac frame of the reference configuration:
    radial ``r`` = outward, perpendicular to the long axis; longitudinal
    ``l`` = along the long axis toward the base;
    circumferential ``c = l x r``.  Components in :data:`COMPONENTS` order;
    shears are tensor components (``Erc = r^T E c``), not engineering shears.

AHA 17 segments (Cerqueira et al., Circulation 105:539, 2002)
    Axial coordinate ``s = (X - apex) . l / L`` with ``L = (base_center - apex) . l``
    (0 at the apex, 1 at the base plane).  Points with ``s < apex_cap`` form the
    apical cap, segment 17 (the myocardium beyond the end of the cavity; the
    model convenience :func:`compute` takes ``apex_cap`` from the most apical
    endocardial surface point, where the cavity closes).  The rest, from
    ``apex_cap`` to the base, is cut into three equal parts: apical, mid, basal.
    Points beyond the base plane count as basal, beyond the apex as apex, so
    every point gets a label (0 is reserved for "no segment").

    The sector angle ``theta`` is measured about the long axis from the
    anterior RV insertion point, positive from anterior toward the septum:
    a right-handed rotation about ``-l``, i.e. *clockwise when viewed from the
    base* looking toward the apex (counter-clockwise when viewed from the apex,
    as in short-axis images and the bullseye plot).  In LPS with the long
    axis toward the base this is the standard orientation: anterior -> septum
    -> inferior -> lateral.  Basal and mid rings have six 60-degree sectors
    starting at the insertion point: ``[0, 60)`` anteroseptal (2 / 8),
    ``[60, 120)`` inferoseptal (3 / 9), then inferior, inferolateral,
    anterolateral, and ``[300, 360)`` anterior (1 / 7).  The apical ring has
    four 90-degree sectors with the septal one centered on the septum
    (``theta = 60``): ``[15, 105)`` septal 14, then inferior 15, lateral 16,
    and ``[-75, 15)`` anterior 13.  Without an insertion point the default puts
    it 30 degrees from patient-anterior (LPS ``-y`` projected perpendicular to
    the long axis) toward the septum, so that segment 1 is centered on
    patient-anterior.
"""

from .aha import aha_segments
from .analysis import Strain, compute
from .curves import PEAK_SENSE, StrainCurves, curves
from .gradient import COMPONENTS, cardiac_frame, deformation_gradients, green_lagrange, to_cardiac

__all__ = [
    "COMPONENTS",
    "PEAK_SENSE",
    "Strain",
    "StrainCurves",
    "aha_segments",
    "cardiac_frame",
    "compute",
    "curves",
    "deformation_gradients",
    "green_lagrange",
    "to_cardiac",
]
