"""Coordinate conventions between the MRML scene (RAS) and ``sdm_logic`` (LPS).

Slicer keeps every node in memory in RAS (right, anterior, superior) world
coordinates; files and ``sdm_logic`` use LPS (left, posterior, superior).  The
two differ by a rotation of 180 degrees about the superior axis: ``x`` and ``y``
change sign.  Because that rotation has determinant +1, triangle orientation and
the handedness of frames are preserved.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonMath import vtkMatrix4x4

from sdm_logic.errors import GeometryError

__all__ = [
    "LPS_FROM_RAS",
    "flip_points",
    "matrix_to_numpy",
    "numpy_to_matrix",
    "node_to_world",
    "mesh_lps_to_ras",
]

LPS_FROM_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Homogeneous matrix taking RAS to LPS; it is its own inverse."""


def flip_points(points: np.ndarray) -> np.ndarray:
    """Convert points or vectors between RAS and LPS.

    Parameters
    ----------
    points : ndarray of shape (..., 3)
        Positions (mm) or vectors in one of the two spaces.

    Returns
    -------
    ndarray of shape (..., 3)
        The same positions in the other space (``x`` and ``y`` negated).
    """
    out = np.array(points, dtype=float, copy=True)
    out[..., :2] *= -1.0
    return out


def matrix_to_numpy(matrix: vtkMatrix4x4) -> np.ndarray:
    """Copy a ``vtkMatrix4x4`` into an ndarray of shape (4, 4)."""
    return np.array([[matrix.GetElement(r, c) for c in range(4)] for r in range(4)])


def numpy_to_matrix(array: np.ndarray) -> vtkMatrix4x4:
    """Copy an ndarray of shape (4, 4) into a new ``vtkMatrix4x4``."""
    matrix = vtkMatrix4x4()
    for r in range(4):
        for c in range(4):
            matrix.SetElement(r, c, float(array[r, c]))
    return matrix


def node_to_world(node) -> np.ndarray:
    """Homogeneous transform (4, 4) from a transformable node's local RAS to world RAS.

    Identity when the node has no parent transform.

    Raises
    ------
    GeometryError
        If the parent transform is not linear (warped images cannot be analyzed
        as planes): harden or remove it first.
    """
    parent = node.GetParentTransformNode() if hasattr(node, "GetParentTransformNode") else None
    if parent is None:
        return np.eye(4)
    if not parent.IsTransformToWorldLinear():
        raise GeometryError(
            f"node '{node.GetName()}' is under the non-linear transform '{parent.GetName()}'; "
            "harden the transform (Data module, right-click > Harden transform) or remove it"
        )
    matrix = vtkMatrix4x4()
    parent.GetMatrixTransformToWorld(matrix)
    return matrix_to_numpy(matrix)


def mesh_lps_to_ras(mesh):
    """Deep copy of a VTK point set with points and spatial arrays taken from LPS to RAS.

    Point and cell data with 3 components are treated as vectors (``x, y``
    negated) and with 9 components as row-major 3x3 tensors ``T -> S T S`` with
    ``S = diag(-1, -1, 1)``; other arrays (strain components in the cardiac
    frame, segment numbers) are frame-invariant and copied unchanged.  A field
    data array ``SPACE`` is removed: Slicer's model storage node writes its own.

    Parameters
    ----------
    mesh : vtkPointSet
        ``vtkPolyData`` or ``vtkUnstructuredGrid`` in LPS (mm).

    Returns
    -------
    vtkPointSet
        A new mesh of the same class in RAS, safe to put in a model node.
    """
    out = mesh.NewInstance()
    out.DeepCopy(mesh)
    if out.GetPoints() is not None and out.GetNumberOfPoints():
        pts = numpy_support.vtk_to_numpy(out.GetPoints().GetData())
        pts[:, :2] *= -1.0
        out.GetPoints().Modified()
    sign = np.array([-1.0, -1.0, 1.0])
    tensor_sign = np.outer(sign, sign).ravel()
    for data in (out.GetPointData(), out.GetCellData()):
        for k in range(data.GetNumberOfArrays()):
            array = data.GetArray(k)
            if array is None:
                continue
            values = numpy_support.vtk_to_numpy(array)
            if array.GetNumberOfComponents() == 3:
                values[:, :2] *= -1
            elif array.GetNumberOfComponents() == 9:
                values *= tensor_sign.astype(values.dtype)
            array.Modified()
    field = out.GetFieldData()
    if field is not None and field.GetAbstractArray("SPACE") is not None:
        field.RemoveArray("SPACE")
    return out
