"""Validation of arguments at the package boundary, one helper per kind of check.

Every helper returns the value it accepts in the type the caller computes with
and raises an :class:`~sdm_logic.errors.SDMError` whose one-line message names
the argument (``name``) and what it must be.  Checks that only one function
needs (with a message that says how that function's input went wrong) stay with
that function.
"""

from __future__ import annotations

import numbers
from collections.abc import Collection
from typing import Any

import numpy as np

from .errors import InputError, ParameterError

__all__ = [
    "check_choice",
    "check_dense_spacing",
    "check_flag",
    "check_integer",
    "check_nonnegative",
    "check_number",
    "check_points",
    "check_positive",
    "check_shape",
]


def check_points(arr: Any, name: str = "points", *, dim: int | None = 3) -> np.ndarray:
    """A point array as float64, refused when malformed or not finite.

    Parameters
    ----------
    arr : array_like of shape (n, dim)
        Point positions (mm for ``dim=3``).
    name : str
        Argument name for the message.
    dim : int or None
        Required number of coordinates; None accepts any ``D >= 1`` but needs
        at least one point.

    Returns
    -------
    ndarray of shape (n, dim)

    Raises
    ------
    InputError
        Wrong shape, NaN or inf.
    """
    a = np.asarray(arr, dtype=float)
    if dim is None:
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
            raise InputError(f"{name} must be an (n, D) array of points, got shape {a.shape}")
    elif a.ndim != 2 or a.shape[1] != dim:
        raise InputError(f"{name} must be an (n, {dim}) array of positions in mm, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} contains NaN or inf; remove or fix those points")
    return a


def check_shape(arr: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``arr`` as an array, refused unless its shape is exactly ``shape`` (InputError)."""
    a = np.asarray(arr)
    if a.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def check_number(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    strict: bool = False,
    unit: str = "",
    optional: bool = False,
) -> float | None:
    """A finite real number in ``[low, high]`` (``(low, high]`` when ``strict``).

    Parameters
    ----------
    value : object
        The value given.
    name : str
        Argument name for the message.
    low, high : float, optional
        Bounds; None = unbounded on that side.
    strict : bool
        Exclude ``low`` itself.
    unit : str
        Unit named in the message (``"mm"``).
    optional : bool
        Accept None (returned as is).

    Returns
    -------
    float or None

    Raises
    ------
    ParameterError
        Not a real number (booleans and strings are not), not finite or out of range.
    """
    if value is None and optional:
        return None
    real = isinstance(value, numbers.Real) and not isinstance(value, bool)
    ok = real and bool(np.isfinite(value))
    ok = ok and (low is None or value > low or (not strict and value == low))
    ok = ok and (high is None or value <= high)
    if not ok:
        raise ParameterError(
            f"{name} must be {_range_text(low, high, strict, unit)}"
            f"{' or None' if optional else ''}, got {value!r}"
        )
    return float(value)


def _range_text(low, high, strict, unit) -> str:
    unit = f" {unit}" if unit else ""
    if low is not None and high is not None:
        return f"a finite number in {'(' if strict else '['}{low:g}, {high:g}]{unit}"
    if low is not None:
        return f"a finite number {'>' if strict else '>='} {low:g}{unit}"
    if high is not None:
        return f"a finite number <= {high:g}{unit}"
    return f"a finite number{unit}"


def check_positive(
    value: Any, name: str, *, unit: str = "", optional: bool = False
) -> float | None:
    """A finite number > 0 (see :func:`check_number`)."""
    return check_number(value, name, low=0.0, strict=True, unit=unit, optional=optional)


def check_nonnegative(
    value: Any, name: str, *, unit: str = "", optional: bool = False
) -> float | None:
    """A finite number >= 0 (see :func:`check_number`)."""
    return check_number(value, name, low=0.0, unit=unit, optional=optional)


def check_choice(value: Any, choices: Collection, name: str) -> Any:
    """``value`` if it is one of ``choices``, else ParameterError listing them."""
    if isinstance(value, str | int | float | bool | None) and value in choices:
        return value
    raise ParameterError(f"{name} must be one of {tuple(choices)}, got {value!r}")


def check_dense_spacing(value: Any) -> float | str | None:
    """The grid step of dense pixel tracks: mm > 0, ``"auto"`` or None (ParameterError)."""
    if value is None or (isinstance(value, str) and value == "auto"):
        return value
    real = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if not (real and np.isfinite(value) and value > 0):
        raise ParameterError(f"dense_spacing must be > 0 mm, 'auto' or None, got {value!r}")
    return value


def check_integer(value: Any, name: str, *, low: int) -> int:
    """An integer >= ``low`` (booleans are not), else ParameterError."""
    if not (isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= low):
        raise ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def check_flag(value: Any, name: str) -> bool:
    """A boolean (Python or numpy), else ParameterError."""
    if not isinstance(value, bool | np.bool_):
        raise ParameterError(f"{name} must be True or False, got {value!r}")
    return bool(value)
