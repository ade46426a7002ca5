"""The diverging strain color map shared by the scene and the README render.

Moreland's cool-warm map (K. Moreland, *Diverging Color Maps for Scientific
Visualization*, ISVC 2009), sampled at nine control points and interpolated
linearly in RGB: blue for shortening/thinning (negative strain), neutral gray
at zero, red for lengthening/thickening.  Plain numpy, so the README render
(pyvista) and the MRML color table use the very same colors.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COOL_WARM", "diverging_rgb", "symmetric_range", "COLOR_TABLE_NAME"]

COLOR_TABLE_NAME = "SDM strain (cool-warm)"
"""Name of the color table node the module creates once per scene."""

COOL_WARM = np.array(
    [
        (0.000, 0.2298, 0.2987, 0.7537),
        (0.125, 0.3837, 0.5102, 0.9178),
        (0.250, 0.5543, 0.6901, 0.9955),
        (0.375, 0.7240, 0.8149, 0.9757),
        (0.500, 0.8674, 0.8644, 0.8626),
        (0.625, 0.9595, 0.7670, 0.6741),
        (0.750, 0.9567, 0.5980, 0.4773),
        (0.875, 0.8654, 0.3711, 0.2958),
        (1.000, 0.7057, 0.0156, 0.1502),
    ]
)
"""Control points ``(position in [0, 1], r, g, b)``."""


def diverging_rgb(n: int = 256) -> np.ndarray:
    """Colors of the diverging map, ndarray of shape (n, 3) in [0, 1], low to high."""
    if n < 2:
        raise ValueError(f"n must be >= 2 colors, got {n}")
    x = np.linspace(0.0, 1.0, n)
    return np.column_stack([np.interp(x, COOL_WARM[:, 0], COOL_WARM[:, c]) for c in (1, 2, 3)])


def symmetric_range(values: np.ndarray, *, step: float = 0.05) -> float:
    """Half-width ``R`` of a color range ``[-R, R]`` centered on zero strain.

    ``R`` is the largest finite ``|value|`` rounded up to a multiple of ``step``
    (dimensionless strain), at least ``step``, so zero strain is always the
    neutral color and ranges are comparable between runs.
    """
    finite = np.abs(np.asarray(values, float))
    finite = finite[np.isfinite(finite)]
    peak = float(finite.max()) if finite.size else 0.0
    return max(step, float(np.ceil(peak / step - 1e-9)) * step)
