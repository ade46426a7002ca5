"""Parameters of the digital phantom and their validation.

Defaults describe a mouse tagged-MRI study at 7 T (see the README section on
the phantom for the literature basis of each value).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import GeometryError, ParameterError

__all__ = ["PhantomParameters"]


def _unit(v, name: str) -> np.ndarray:
    a = np.asarray(v, float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise ParameterError(f"{name} must be a finite nonzero 3-vector (LPS), got {v!r}")
    return a / np.linalg.norm(a)


@dataclass(frozen=True)
class PhantomParameters:
    """All settings of :func:`~sdm_logic.phantom.simulate` (mm, s, degrees).

    Geometry (end-diastole, ED)
        ``epi_radius`` outer equatorial radius (outer SA diameter = 2x);
        ``wall_thickness`` equatorial wall; ``apex_wall_thickness`` wall at the
        apex; ``long_axis_length`` epicardial apex to base plane.
    Orientation (LPS)
        ``heart_center`` midpoint of apex and base centre; ``long_axis``
        direction apex -> base; the anterior direction is the LPS anterior
        (-y) projected perpendicular to the long axis and the anterior RV
        insertion lies ``rv_insertion_deg`` from it toward the septum.
    Motion (values at end-systole, ES)
        ``endo_shortening`` circumferential shortening of the equatorial
        endocardium (fraction); ``longitudinal_shortening`` apex-base
        shortening (fraction); ``volume_change`` systolic decrease of
        myocardial volume, so ``det F`` lies in ``[1 - volume_change, 1]``;
        ``apex_rotation_deg`` / ``base_rotation_deg`` rotations viewed from
        the apex, counterclockwise positive (twist = apex - base);
        ``systole_fraction`` time to ES over the R-R interval;
        ``relaxation_fraction`` duration of relaxation over the R-R interval.
    Infarct (off by default)
        ``infarct`` switch; ``infarct_severity`` fraction of active
        contraction lost in the core (1 = none left); the territory is
        centred ``infarct_center_deg`` from the anterior RV insertion toward
        the free wall (60 = anterior/anterolateral boundary) with half-width
        ``infarct_halfwidth_deg``, between ``infarct_lower`` and
        ``infarct_upper`` (fractions of the long axis from the apex, at
        mid-wall); border zones ``infarct_border_deg`` and
        ``infarct_border`` (fraction of the long axis) blend smoothly.
    Acquisition
        ``cycle_length`` R-R interval (s), ``n_frames``; ``image_size``
        (rows, cols), ``pixel_spacing``; ``n_sa`` short-axis slices from the
        base (first slice ``sa_base_offset`` below the ED base) to the apex,
        ``sa_spacing`` apart, ``sa_thickness`` thick; two long-axis planes
        (4-chamber, then a plane ``la_angle_deg`` away) ``la_thickness``
        thick.
    Image formation
        ``tag_spacing`` (1-1 SPAMM grid period), ``tag_angle_deg`` rotation of
        the two tag directions from the image axes, ``tag_fading`` effective
        T1 time constant of tag fading (s), ``blood_washout`` time constant
        of the tag washout in the blood pool (s), ``snr`` untagged myocardial
        signal over the noise standard deviation per channel, ``psf_sigma``
        Gaussian point-spread (pixels), ``supersampling`` samples per pixel
        side, ``slice_samples`` samples through the slice, signal levels
        ``myocardium_signal``, ``blood_signal``, ``chest_signal`` (static
        tissue), ``lung_signal`` and ``chest_gap`` (static tissue begins this
        far outside the ED epicardium).
    """

    epi_radius: float = 2.75
    wall_thickness: float = 1.0
    apex_wall_thickness: float = 0.6
    long_axis_length: float = 6.0
    heart_center: tuple[float, float, float] = (2.0, -1.5, 10.0)
    long_axis: tuple[float, float, float] = (-0.6, 0.45, 0.66)
    rv_insertion_deg: float = 30.0
    endo_shortening: float = 0.35
    longitudinal_shortening: float = 0.11
    volume_change: float = 0.07
    apex_rotation_deg: float = 10.0
    base_rotation_deg: float = -5.0
    systole_fraction: float = 0.4
    relaxation_fraction: float = 0.45
    infarct: bool = False
    infarct_severity: float = 1.0
    infarct_center_deg: float = 60.0
    infarct_halfwidth_deg: float = 60.0
    infarct_border_deg: float = 30.0
    infarct_lower: float = 0.2
    infarct_upper: float = 0.65
    infarct_border: float = 0.1
    cycle_length: float = 0.12
    n_frames: int = 20
    image_size: tuple[int, int] = (128, 128)
    pixel_spacing: float = 0.1
    n_sa: int = 6
    sa_spacing: float = 0.8
    sa_thickness: float = 0.8
    sa_base_offset: float = 0.9
    la_thickness: float = 0.8
    la_angle_deg: float = 75.0
    tag_spacing: float = 0.7
    tag_angle_deg: float = 0.0
    tag_fading: float = 0.15
    blood_washout: float = 0.008
    snr: float = 15.0
    psf_sigma: float = 0.5
    supersampling: int = 3
    slice_samples: int = 5
    myocardium_signal: float = 1.0
    blood_signal: float = 1.2
    chest_signal: float = 0.75
    lung_signal: float = 0.08
    chest_gap: float = 0.35

    def __post_init__(self) -> None:
        self._check_numbers()
        self._check_geometry()
        self._check_motion()

    # ------------------------------------------------------------------ checks
    def _check_numbers(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, float | int) and not isinstance(value, bool):
                if not math.isfinite(value):
                    raise ParameterError(f"PhantomParameters.{name} must be finite, got {value}")
        positive = (
            "epi_radius wall_thickness apex_wall_thickness long_axis_length cycle_length "
            "pixel_spacing sa_spacing sa_thickness la_thickness tag_spacing tag_fading "
            "blood_washout snr myocardium_signal"
        ).split()
        for name in positive:
            if not getattr(self, name) > 0:
                raise ParameterError(
                    f"PhantomParameters.{name} must be positive, got {getattr(self, name)}"
                )
        for name in ("blood_signal", "chest_signal", "lung_signal", "psf_sigma", "chest_gap"):
            if getattr(self, name) < 0:
                raise ParameterError(f"PhantomParameters.{name} must be >= 0")
        if self.n_frames < 2:
            raise ParameterError(f"PhantomParameters.n_frames must be >= 2, got {self.n_frames}")
        rows, cols = self.image_size
        if min(rows, cols) < 16:
            raise ParameterError(
                f"PhantomParameters.image_size must be >= 16 x 16, got {rows, cols}"
            )
        if self.n_sa < 1:
            raise ParameterError("PhantomParameters.n_sa must be >= 1 short-axis slice")
        if self.supersampling < 1 or self.slice_samples < 1:
            raise ParameterError("PhantomParameters.supersampling and slice_samples must be >= 1")
        if self.tag_spacing < 2 * self.pixel_spacing:
            raise ParameterError(
                f"PhantomParameters.tag_spacing {self.tag_spacing} mm is below 2 pixels "
                f"({2 * self.pixel_spacing} mm): tags cannot be resolved; increase tag_spacing "
                "or reduce pixel_spacing"
            )

    def _check_geometry(self) -> None:
        if self.wall_thickness >= self.epi_radius:
            raise ParameterError("PhantomParameters.wall_thickness must be below epi_radius")
        if not self.apex_wall_thickness < self.wall_thickness:
            raise ParameterError(
                "PhantomParameters.apex_wall_thickness must be below wall_thickness "
                "(a confocal prolate wall is thinnest at the apex)"
            )
        if self.long_axis_length <= self.apex_semi_axis * 1.05:
            raise ParameterError(
                f"PhantomParameters.long_axis_length {self.long_axis_length} mm must exceed the "
                f"apex-to-equator distance {self.apex_semi_axis:.3g} mm (the base must lie above "
                "the equator); increase long_axis_length or apex_wall_thickness"
            )
        if self.long_axis_length >= 2 * self.apex_semi_axis:
            raise ParameterError("PhantomParameters.long_axis_length must be below 2 semi-axes")
        _unit(self.long_axis, "PhantomParameters.long_axis")
        if np.asarray(self.heart_center, float).shape != (3,):
            raise ParameterError("PhantomParameters.heart_center must be a 3-vector, mm LPS")
        if not 0 < self.la_angle_deg < 180:
            raise ParameterError("PhantomParameters.la_angle_deg must be in (0, 180)")
        z_apex, z_base = -self.apex_semi_axis, self.long_axis_length - self.apex_semi_axis
        for k in range(self.n_sa):
            z = z_base - self.sa_base_offset - k * self.sa_spacing
            if not z_apex + 0.1 < z < z_base - 0.1:
                raise GeometryError(
                    f"short-axis slice {k} lies {z_base - z:.3g} mm below the ED base, outside "
                    f"the heart (long axis {self.long_axis_length} mm): reduce n_sa, sa_spacing "
                    "or sa_base_offset"
                )
        half_fov = 0.5 * self.pixel_spacing * (min(self.image_size) - 1)
        need = max(self.epi_radius, 0.5 * self.long_axis_length) + 0.3
        if half_fov < need:
            raise GeometryError(
                f"field of view {2 * half_fov:.3g} mm cannot hold the heart ({2 * need:.3g} mm): "
                "increase image_size or pixel_spacing"
            )

    def _check_motion(self) -> None:
        for name in ("endo_shortening", "longitudinal_shortening", "volume_change"):
            if not 0 <= getattr(self, name) < 0.5:
                raise ParameterError(f"PhantomParameters.{name} must be in [0, 0.5)")
        if not 0.05 <= self.systole_fraction <= 0.8:
            raise ParameterError("PhantomParameters.systole_fraction must be in [0.05, 0.8]")
        if not 0.05 <= self.relaxation_fraction <= 1 - self.systole_fraction:
            raise ParameterError(
                "PhantomParameters.relaxation_fraction must be in [0.05, 1 - systole_fraction]"
            )
        if not 0 <= self.infarct_severity <= 1:
            raise ParameterError("PhantomParameters.infarct_severity must be in [0, 1]")
        hw, bw = self.infarct_halfwidth_deg, self.infarct_border_deg
        if not (0 < bw and bw / 2 < hw and hw + bw / 2 <= 180):
            raise ParameterError(
                "PhantomParameters.infarct_halfwidth_deg/infarct_border_deg need "
                "0 < border/2 < halfwidth and halfwidth + border/2 <= 180"
            )
        apex_cap = self.apex_wall_thickness / (2 * self.long_axis_length)
        lo, hi, b = self.infarct_lower, self.infarct_upper, self.infarct_border
        if not (b > 0 and lo - b / 2 > apex_cap + 0.02 and lo < hi and hi + b / 2 <= 1.5):
            raise ParameterError(
                "PhantomParameters.infarct_lower/upper/border: need border > 0, lower < upper "
                f"and lower - border/2 above the apical cap ({apex_cap + 0.02:.3f} of the long "
                "axis; the territory is angular and cannot include the apex pole)"
            )

    # ------------------------------------------------------- derived geometry
    @property
    def endo_radius(self) -> float:
        """Inner equatorial radius at ED, mm."""
        return self.epi_radius - self.wall_thickness

    @property
    def focal_length(self) -> float:
        """Focal distance ``d`` of the confocal prolate spheroids, mm."""
        a2, b2 = self.epi_radius**2, self.endo_radius**2
        p = ((a2 - b2) / self.apex_wall_thickness + self.apex_wall_thickness) / 2
        return math.sqrt(p * p - a2)

    @property
    def apex_semi_axis(self) -> float:
        """Long semi-axis of the epicardial spheroid, mm (apex to equator)."""
        return math.hypot(self.epi_radius, self.focal_length)

    @property
    def frame_times(self) -> np.ndarray:
        """Frame times ``k * cycle_length / n_frames``, s, shape (n_frames,)."""
        return np.arange(self.n_frames) * (self.cycle_length / self.n_frames)

    def to_dict(self) -> dict:
        """Plain-JSON dictionary of all parameters."""
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> PhantomParameters:
        """Inverse of :meth:`to_dict` (e.g. ``phantom.json["parameters"]``)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ParameterError(f"unknown phantom parameters {sorted(unknown)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})
