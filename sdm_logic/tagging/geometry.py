"""Tag geometry of each plane: what the user says, else what the ED spectrum shows.

A plane's tags are a :class:`~sdm_logic.tagging.lattice.TagLattice`: one or two
tag sets, each a wave vector.  :class:`TagOptions` says what is known of them
(spacing in mm, angles in degrees, grid or stripes); anything not said is
detected from the plane's ED image (:func:`~sdm_logic.tagging.lattice.detect_lattice`).

Angles are those of the tag normals (the wave vectors, across the tag lines),
in degrees from the image's own ``i`` axis (columns, left to right on screen)
toward its ``j`` axis (rows, top to bottom), in millimeters (not pixels).  A
tag line at 0 degrees is therefore vertical on screen; tags at 0 and 90 degrees
form a grid along the image axes.  An angle and the one 180 degrees away are
the same tag set.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, TrackingError
from ..imageio import CineStudy, PlaneGeometry
from .lattice import MIN_SPACING_PX, PARALLEL_DEG, TagLattice, canonical, detect_lattice

__all__ = ["TagOptions", "TagSpec", "options_for", "parse_tag_options", "plane_lattice",
           "small_plane", "study_lattices"]

PATTERNS = ("auto", "grid", "stripe")


@dataclass(frozen=True)
class TagOptions:
    """What is known of one plane's tags; None/"auto" fields are detected.

    Attributes
    ----------
    spacing : float or tuple of float, optional
        Tag spacing, mm: one value for every set or one per set.
    angles : tuple of float, optional
        Tag normal angles, degrees in the image axes (module docstring): two
        for a grid, one for stripes.
    pattern : {"auto", "grid", "stripe"}
        Tag pattern; implied by ``angles`` when they are given.
    """

    spacing: float | tuple[float, ...] | None = None
    angles: tuple[float, ...] | None = None
    pattern: str = "auto"

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise ParameterError(f"tag pattern must be one of {PATTERNS}, got {self.pattern!r}")
        if self.spacing is not None:
            sp = np.atleast_1d(np.asarray(self.spacing, float))
            if sp.ndim != 1 or not 1 <= sp.size <= 2 or not np.all(np.isfinite(sp) & (sp > 0)):
                raise ParameterError(
                    f"tag spacing must be one or two positive values (mm), got {self.spacing!r}"
                )
        if self.angles is not None:
            a = np.atleast_1d(np.asarray(self.angles, float))
            if a.ndim != 1 or not 1 <= a.size <= 2 or not np.all(np.isfinite(a)):
                raise ParameterError(
                    f"tag angles must be one (stripes) or two (grid) finite values in degrees, "
                    f"got {self.angles!r}"
                )
            implied = "grid" if a.size == 2 else "stripe"
            if self.pattern not in ("auto", implied):
                raise ParameterError(
                    f"{a.size} tag angle(s) describe {implied} tags, not {self.pattern}"
                )
            if a.size == 2:
                apart = abs((a[1] - a[0] + 90) % 180 - 90)
                if apart < PARALLEL_DEG:
                    raise ParameterError(
                        f"tag angles {a[0]:g} and {a[1]:g} degrees are {apart:.1f} degrees apart: "
                        f"nearly parallel sets (need >= {PARALLEL_DEG:.0f}) are no grid"
                    )

    @property
    def expected_pattern(self) -> str:
        """The pattern stated or implied by the angles."""
        if self.angles is not None:
            return "grid" if np.atleast_1d(self.angles).size == 2 else "stripe"
        return self.pattern


TagSpec = TagOptions | Mapping[str, TagOptions] | None
"""Tag options of a study: one for every plane, or by plane name (``"SA3"``) or kind
(``"SA"``, ``"LA"``), the most specific key winning; ``"*"`` is every other plane."""


def options_for(spec: TagSpec, name: str, kind: str) -> TagOptions:
    """The tag options of plane ``name`` of kind ``kind`` under ``spec``."""
    if spec is None:
        return TagOptions()
    if isinstance(spec, TagOptions):
        return spec
    for key in (name, kind, "*"):
        if key in spec:
            return spec[key]
    return TagOptions()


def _check_keys(spec: TagSpec, study: CineStudy) -> None:
    if spec is None or isinstance(spec, TagOptions):
        return
    known = {p.name for p in study.planes} | {p.kind for p in study.planes} | {"*"}
    unknown = sorted(set(spec) - known)
    if unknown:
        raise ParameterError(
            f"tag options for {unknown}: no such plane or kind in study {study.name} "
            f"(planes {[p.name for p in study.planes]}, kinds SA/LA, '*' = all others)"
        )
    bad = [k for k, v in spec.items() if not isinstance(v, TagOptions)]
    if bad:
        raise ParameterError(f"tag options for {bad} must be TagOptions objects")


def plane_lattice(
    image: np.ndarray,
    mask: np.ndarray | None,
    geometry: PlaneGeometry,
    options: TagOptions | None = None,
    *,
    name: str = "plane",
) -> TagLattice:
    """The tag lattice of one plane from its options and its ED image.

    Parameters
    ----------
    image : ndarray of shape (rows, cols)
        ED tagged image.
    mask : ndarray of shape (rows, cols), bool, optional
        ED myocardium (ranks spectral peaks, see ``detect_lattice``).
    geometry : PlaneGeometry
        Pixel spacing (mm) of the plane.
    options : TagOptions, optional
        What is known; the rest is detected.
    name : str
        Plane name for messages.

    Returns
    -------
    TagLattice
        Wave vectors in rad/pixel.

    Raises
    ------
    TrackingError
        Tags not found, finer than 3 pixels, nearly parallel, or not the pattern given.
    """
    opt = options or TagOptions()
    px = np.asarray(geometry.spacing, float)
    if opt.angles is not None and opt.spacing is not None:
        theta = np.deg2rad(np.atleast_1d(np.asarray(opt.angles, float)))
        kphys = np.stack([np.cos(theta), np.sin(theta)], 1)
        kphys = kphys * (2 * np.pi / _per_set(opt.spacing, len(theta)))[:, None]
        lattice = TagLattice(canonical(kphys * px), np.full(len(theta), np.nan), source="given")
    else:
        lattice = detect_lattice(image, mask, pattern=opt.expected_pattern, name=name)
        lattice = _override(lattice, opt, px)
    _check_lattice(lattice, px, name)
    k = lattice.wavevectors
    order = np.argsort(np.arctan2(k[:, 1], k[:, 0]))
    return TagLattice(k[order], lattice.ratios[order], lattice.harmonics, lattice.source)


def _per_set(spacing, n: int) -> np.ndarray:
    sp = np.atleast_1d(np.asarray(spacing, float))
    if sp.size not in (1, n):
        raise ParameterError(f"{sp.size} tag spacings given for {n} tag set(s)")
    return np.broadcast_to(sp, (n,)).astype(float)


def _override(lattice: TagLattice, opt: TagOptions, px: np.ndarray) -> TagLattice:
    """Detected lattice with the user's spacing or angles put in."""
    if opt.spacing is None and opt.angles is None:
        return lattice
    kphys = lattice.wavevectors / px
    mag = np.hypot(*kphys.T)
    theta = np.arctan2(kphys[:, 1], kphys[:, 0])
    if opt.angles is not None:
        given = np.deg2rad(np.atleast_1d(np.asarray(opt.angles, float)))
        # pair each given angle with the detected set nearest to it (as lines)
        diff = np.abs((theta[:, None] - given[None] + np.pi / 2) % np.pi - np.pi / 2)
        mag = mag[np.argmin(diff, axis=0)]
        theta = given
    if opt.spacing is not None:
        mag = 2 * np.pi / _per_set(opt.spacing, len(theta))
    kphys = mag[:, None] * np.stack([np.cos(theta), np.sin(theta)], 1)
    return TagLattice(canonical(kphys * px), lattice.ratios, lattice.harmonics, "mixed")


def _check_lattice(lattice: TagLattice, px: np.ndarray, name: str) -> None:
    sp = lattice.spacing_px()
    if np.any(sp < MIN_SPACING_PX):
        raise TrackingError(
            f"{name}: tag spacing {sp.min():.2f} px ({sp.min() * px.min():.3f} mm) is below the "
            f"{MIN_SPACING_PX:.0f}-pixel minimum these images can support; check the tag "
            "spacing (mm) or use images with finer pixels"
        )
    k = lattice.wavevectors
    if len(k) == 2 and abs(np.linalg.det(k)) < np.sin(np.deg2rad(PARALLEL_DEG)) * np.prod(
        np.hypot(*k.T)
    ):
        raise TrackingError(f"{name}: the two tag sets are (nearly) parallel; need a grid")


SMALL_PLANE_CELLS = 4.0
"""A plane whose ED myocardium covers fewer tag cells (tag spacing squared) than this is small:
an apical cap or a slice grazing the base, whose tags may not be measurable."""


def small_plane(mask: np.ndarray, spacing_px: float) -> bool:
    """Whether an ED myocardium mask covers fewer than :data:`SMALL_PLANE_CELLS` tag cells."""
    return bool(np.count_nonzero(mask) < SMALL_PLANE_CELLS * spacing_px**2)


def study_lattices(study: CineStudy, tags: TagSpec = None) -> dict[str, TagLattice]:
    """Tag lattices of every plane with myocardium in its ED label map, by plane name.

    A small plane (:func:`small_plane`, at the median tag spacing of the planes
    whose tags were found) whose tags cannot be found is left out: it has too
    little myocardium to show them.  Any other failure is an error.

    Raises
    ------
    TrackingError
        A plane that is not small has no measurable tags, or no plane has.
    """
    _check_keys(tags, study)
    out, failed = {}, []
    for p in study.planes:
        if p.labels is None:
            continue
        mask = p.labels == study.myocardium_label
        if not mask.any():
            continue
        try:
            out[p.name] = plane_lattice(
                p.images[0], mask, p.geometry, options_for(tags, p.name, p.kind), name=p.name
            )
        except TrackingError as error:
            failed.append((mask, error))
    if failed:
        if not out:
            raise failed[0][1]
        spacing = float(np.median([lat.spacing_px().mean() for lat in out.values()]))
        for mask, error in failed:
            if not small_plane(mask, spacing):
                raise error
    return out


def parse_tag_options(
    spacing: list[str] | None, angles: list[str] | None
) -> TagSpec:
    """Tag options from the CLI's ``--tag-spacing`` and ``--tag-angles`` words.

    Each word is ``VALUE`` (every plane) or ``NAME:VALUE`` with NAME a plane
    (``SA3``, ``LA1``) or a kind (``SA``, ``LA``).  A spacing VALUE is ``MM`` or
    ``MM,MM`` (one per set); an angles VALUE is ``DEG,DEG`` (grid), ``DEG``
    (stripes), or ``grid`` / ``stripe`` / ``auto`` (pattern only).

    Examples
    --------
    ``--tag-angles SA:45,-45 LA1:0,90 LA2:stripe --tag-spacing 7``
    """
    fields: dict[str, dict] = {}
    for words, parse in ((spacing, _parse_spacing), (angles, _parse_angles)):
        for word in words or []:
            key, _, value = word.rpartition(":")
            fields.setdefault(key or "*", {}).update(parse(value, word))
    if not fields:
        return None
    common = fields.get("*", {})
    if set(fields) == {"*"}:
        return TagOptions(**common)
    return {k: TagOptions(**(common | v)) for k, v in fields.items()}


def _floats(value: str, word: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in value.split(","))
    except ValueError:
        msg = f"cannot read {word!r}: expected numbers separated by commas"
        raise ParameterError(msg) from None


def _parse_spacing(value: str, word: str) -> dict:
    sp = _floats(value, word)
    return {"spacing": sp[0] if len(sp) == 1 else sp}


def _parse_angles(value: str, word: str) -> dict:
    if value in PATTERNS:
        return {"pattern": value}
    return {"angles": _floats(value, word)}
