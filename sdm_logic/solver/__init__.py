"""Sparse deformable models: LDM (Eq. 3), SDM-L1 (Eq. 4), SDM-L1+L2 (Eq. 5), group sparsity.

See :class:`SparseDeformableModel`.
"""

from .core import METHODS, Fit, Method, SparseDeformableModel
from .system import NormalSystem

__all__ = ["SparseDeformableModel", "Fit", "Method", "METHODS", "NormalSystem"]
