"""Parameters of the digital phantom and their validation.

Defaults describe a mouse tagged-MRI study at 7 T (see ``docs/phantom.md`` for
the literature basis of each value).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Literal

import numpy as np

from ..errors import GeometryError, ParameterError

__all__ = ["PhantomParameters", "PRESETS", "TAG_MODELS", "TAG_LAYOUTS"]

TAG_MODELS = ("raised_cosine", "spamm")
"""Signal models of the tags (:mod:`sdm_logic.phantom.imaging`)."""

TAG_LAYOUTS = ("grid", "stripe")
"""Tag layouts of a plane kind: two orthogonal tag sets or one."""

LENGTH_FIELDS = (
    "epi_radius wall_thickness apex_wall_thickness long_axis_length heart_center pixel_spacing "
    "sa_spacing sa_thickness sa_base_offset la_thickness tag_spacing chest_gap"
).split()
"""Parameters in mm (scaled by :meth:`PhantomParameters.scaled`)."""

TIME_FIELDS = ("cycle_length", "tag_fading", "blood_washout", "tag_delay")
"""Parameters in s (scaled by :meth:`PhantomParameters.scaled`)."""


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
        ``heart_center`` midpoint of apex and base center; ``long_axis``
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
        centered ``infarct_center_deg`` from the anterior RV insertion toward
        the free wall (60 = anterior/anterolateral boundary) with half-width
        ``infarct_halfwidth_deg``, between ``infarct_lower`` and
        ``infarct_upper`` (fractions of the long axis from the apex, at
        mid-wall); border zones ``infarct_border_deg`` and
        ``infarct_border`` (fraction of the long axis) blend smoothly.
    Acquisition
        ``cycle_length`` R-R interval (s), ``n_frames``; ``image_size``
        (rows, cols), ``pixel_spacing``; ``n_sa`` short-axis slices from the
        base (first slice ``sa_base_offset`` below the ED base) to the apex,
        ``sa_spacing`` apart, ``sa_thickness`` thick (slices above the base
        or below the apex image no myocardium and are allowed up to a quarter
        of the long axis beyond the heart, as long as one slice cuts it);
        long-axis planes ``la_thickness`` thick through the long axis at the
        angles ``la_angles_deg`` (0 to 4 values, degrees about the long axis
        from the septal 4-chamber view toward the anterior wall, i.e. the
        right-handed rotation about the apex -> base axis; default
        ``(0, la_angle_deg)``: the 4-chamber view and one ``la_angle_deg`` away).
    Image formation
        ``tag_spacing`` (1-1 SPAMM period: dark tag lines this far apart),
        ``tag_angle_deg`` rotation of the tag directions from the image axes
        (all planes); ``sa_tag_angle_deg`` / ``la_tag_angle_deg`` override it
        for the SA / LA planes (None = ``tag_angle_deg``); ``sa_tags`` /
        ``la_tags`` ``"grid"`` (two orthogonal tag sets) or ``"stripe"`` (one
        set: in SA planes the first grid direction; in LA planes the wave
        vector is the long axis, i.e. tag planes normal to the long axis, and
        ``la_tag_angle_deg`` is not used); ``tag_model`` ``"raised_cosine"``
        (saturation pattern recovering to 1) or ``"spamm"`` (signed 1-1 SPAMM
        magnetisation, magnitude image; :mod:`~sdm_logic.phantom.imaging`);
        ``second_tag_spacing`` period of the second grid set (None =
        ``tag_spacing``; stripes use ``tag_spacing``); ``tag_fading``
        effective T1 time constant of tag fading (s), ``blood_washout`` time
        constant of the tag washout in the blood pool (s), ``tag_delay`` time
        from the tagging pulses to the ED frame (s; fading and washout have
        then already begun, so the blood shows a tag offset at ED), ``snr`` untagged myocardial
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
    la_angles_deg: tuple[float, ...] | None = None
    sa_tag_angle_deg: float | None = None
    la_tag_angle_deg: float | None = None
    sa_tags: Literal["grid", "stripe"] = "grid"
    la_tags: Literal["grid", "stripe"] = "grid"
    tag_model: Literal["raised_cosine", "spamm"] = "raised_cosine"
    second_tag_spacing: float | None = None
    tag_delay: float = 0.0

    def __post_init__(self) -> None:
        self._check_numbers()
        self._check_tags()
        self._check_geometry()
        self._check_motion()

    # ----------------------------------------------------------- presets
    @classmethod
    def preset(cls, name: Literal["mouse", "human"], **changes) -> PhantomParameters:
        """Parameters of a named protocol (:data:`PRESETS`), with ``changes`` applied.

        ``"mouse"`` is the default (7 T research scanner); ``"human"`` an adult
        LV on a clinical 1.5 T scanner: 1.3 mm pixels, 7 mm SPAMM grid tags,
        10 SA slices of 8 mm from base to apex, 2/3/4-chamber LA views 60
        degrees apart, 25 frames over 900 ms, T1 fading 1 s, SNR 15.
        """
        if name not in PRESETS:
            raise ParameterError(f"unknown phantom preset {name!r}; choose one of {list(PRESETS)}")
        return cls.from_dict({**PRESETS[name], **changes})

    def scaled(self, length: float = 1.0, time: float = 1.0) -> PhantomParameters:
        """The same study with every length x ``length`` and every time x ``time``.

        Lengths (:data:`LENGTH_FIELDS`, mm: geometry, ``heart_center``, pixel
        spacing, slices, tags, ``chest_gap``; ``second_tag_spacing`` if set)
        and times (:data:`TIME_FIELDS`, s) are multiplied; angles, fractions,
        counts, image size and signal levels are kept, so the images are the
        same arrays and the motion is the same map scaled about the LPS origin.
        """
        if not (length > 0 and time > 0 and math.isfinite(length) and math.isfinite(time)):
            raise ParameterError(f"scaled: length and time must be positive, got {length}, {time}")
        new = {
            name: (tuple(length * v for v in getattr(self, name))
                   if name == "heart_center" else length * getattr(self, name))
            for name in LENGTH_FIELDS
        }
        if self.second_tag_spacing is not None:
            new["second_tag_spacing"] = length * self.second_tag_spacing
        new.update({name: time * getattr(self, name) for name in TIME_FIELDS})
        return replace(self, **new)

    # ------------------------------------------------------- derived tags
    @property
    def la_view_angles(self) -> tuple[float, ...]:
        """Angles (deg) of the LA planes about the long axis from the 4-chamber view."""
        if self.la_angles_deg is None:
            return (0.0, self.la_angle_deg)
        return tuple(float(a) for a in self.la_angles_deg)

    def tag_angle(self, kind: Literal["SA", "LA"]) -> float:
        """Tag angle (deg) from the image axes of the planes of ``kind``."""
        own = self.sa_tag_angle_deg if kind == "SA" else self.la_tag_angle_deg
        return self.tag_angle_deg if own is None else own

    def tag_layout(self, kind: Literal["SA", "LA"]) -> str:
        """``"grid"`` or ``"stripe"`` for the planes of ``kind``."""
        return self.sa_tags if kind == "SA" else self.la_tags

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
        for name in ("blood_signal", "chest_signal", "lung_signal", "psf_sigma", "chest_gap",
                     "tag_delay"):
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

    def _check_tags(self) -> None:
        for name, allowed in (("sa_tags", TAG_LAYOUTS), ("la_tags", TAG_LAYOUTS),
                              ("tag_model", TAG_MODELS)):
            if getattr(self, name) not in allowed:
                raise ParameterError(
                    f"PhantomParameters.{name} must be one of {list(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        for name in ("sa_tag_angle_deg", "la_tag_angle_deg"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, float | int) and math.isfinite(value)):
                raise ParameterError(f"PhantomParameters.{name} must be a finite angle or None")
        second = self.second_tag_spacing
        if second is not None and not (math.isfinite(second) and second >= 2 * self.pixel_spacing):
            raise ParameterError(
                f"PhantomParameters.second_tag_spacing {second} mm is below 2 pixels "
                f"({2 * self.pixel_spacing} mm) or not finite: tags cannot be resolved; increase "
                "it or pass None (= tag_spacing)"
            )
        if self.la_angles_deg is None:
            return
        a = np.asarray(self.la_angles_deg, float).reshape(-1)
        if len(a) > 4 or not np.all(np.isfinite(a)):
            raise ParameterError(
                f"PhantomParameters.la_angles_deg must be 0 to 4 finite angles (deg), "
                f"got {self.la_angles_deg!r}"
            )
        d = np.abs((a[:, None] - a[None, :] + 90.0) % 180.0 - 90.0)  # planes repeat every 180
        if np.any(d[np.triu_indices(len(a), 1)] < 1.0):
            raise ParameterError(
                f"PhantomParameters.la_angles_deg {self.la_angles_deg!r}: two LA planes less "
                "than 1 degree apart (mod 180) are the same plane; drop one"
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
        self._check_slices()
        half_fov = 0.5 * self.pixel_spacing * (min(self.image_size) - 1)
        need = max(self.epi_radius, 0.5 * self.long_axis_length) + 0.3 * self.wall_thickness
        if half_fov < need:
            raise GeometryError(
                f"field of view {2 * half_fov:.3g} mm cannot hold the heart ({2 * need:.3g} mm): "
                "increase image_size or pixel_spacing"
            )

    def _check_slices(self) -> None:
        """SA slices may miss the heart by up to a quarter long axis; one must cut it."""
        z_apex, z_base = -self.apex_semi_axis, self.long_axis_length - self.apex_semi_axis
        z = z_base - self.sa_base_offset - self.sa_spacing * np.arange(self.n_sa)
        reach = 0.25 * self.long_axis_length
        beyond = np.maximum(z - z_base, z_apex - z)
        k = int(np.argmax(beyond))
        if beyond[k] > reach or not np.any(beyond < 0):
            where = "above the ED base" if z[k] > z_base else "below the ED apex"
            raise GeometryError(
                f"short-axis slice {k} lies {beyond[k]:.3g} mm {where}, outside the heart "
                f"(long axis {self.long_axis_length} mm; at most {reach:.3g} mm beyond it and "
                "one slice must cut it): reduce n_sa, sa_spacing or sa_base_offset"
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


PRESETS: dict[str, dict] = {
    "mouse": {},
    "human": {
        # adult LV: epicardial diameter 56 mm, wall 10 mm (4 mm at the apex), 90 mm base to apex
        "epi_radius": 28.0,
        "wall_thickness": 10.0,
        "apex_wall_thickness": 4.0,
        "long_axis_length": 90.0,
        "heart_center": (20.0, -15.0, 100.0),
        "cycle_length": 0.9,
        "n_frames": 25,
        "image_size": (160, 160),
        "pixel_spacing": 1.3,
        # 10 contiguous 8 mm slices from 6 mm below the base to 12 mm above the apex
        "n_sa": 10,
        "sa_spacing": 8.0,
        "sa_thickness": 8.0,
        "sa_base_offset": 6.0,
        "la_thickness": 8.0,
        "la_angles_deg": (0.0, 60.0, 120.0),  # 4-chamber, 2-chamber, 3-chamber
        "tag_spacing": 7.0,
        "tag_model": "spamm",
        "tag_fading": 1.0,
        "blood_washout": 0.06,
        "tag_delay": 0.01,  # tagging pulses 10 ms before the ED frame: blood offset 0.16 at ED
        "snr": 15.0,
        # 0.65 mm in-plane and 1.33 mm through-slice samples (tag / 11, wall / 7.5): noise-free
        # images within 0.013 (99th percentile, 0.2 noise sigma) of 4 x 4 x 16 samples
        "supersampling": 2,
        "slice_samples": 6,
        "chest_gap": 3.5,
    },
}
"""Named protocols for :meth:`PhantomParameters.preset` (changes from the mouse defaults)."""
