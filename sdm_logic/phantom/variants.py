"""Physiological variants of a phantom: the spread of ``sdm demo`` and ``--cohort``."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .parameters import PhantomParameters

__all__ = ["variant_parameters"]


def variant_parameters(
    k: int, *, seed: int = 0, base: PhantomParameters | None = None
) -> PhantomParameters:
    """Phantom parameters of variant ``k`` (0 = ``base``, default the mouse phantom).

    Ranges (uniform): endocardial shortening 0.30-0.40, longitudinal
    shortening 0.09-0.13, apex rotation 8-12 deg, base rotation -6..-4 deg, SNR
    12-18, tag angle 0-20 deg, long axis tilted up to 10 deg.
    """
    base = PhantomParameters() if base is None else base
    if k == 0:
        return base
    rng = np.random.default_rng([seed, k])
    axis = np.asarray(base.long_axis, float)
    axis /= np.linalg.norm(axis)
    tilt = rng.normal(size=3)
    tilt -= (tilt @ axis) * axis
    tilt *= np.tan(np.deg2rad(rng.uniform(0, 10))) / np.linalg.norm(tilt)
    new_axis = (axis + tilt) / np.linalg.norm(axis + tilt)
    return replace(
        base,
        endo_shortening=float(rng.uniform(0.30, 0.40)),
        longitudinal_shortening=float(rng.uniform(0.09, 0.13)),
        apex_rotation_deg=float(rng.uniform(8, 12)),
        base_rotation_deg=float(rng.uniform(-6, -4)),
        snr=float(rng.uniform(12, 18)),
        tag_angle_deg=float(rng.uniform(0, 20)),
        long_axis=tuple(float(x) for x in new_axis),
    )
