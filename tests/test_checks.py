"""Tests of sdm_logic._checks: the boundary validation helpers and their messages."""

from __future__ import annotations

import numpy as np
import pytest

from sdm_logic._checks import (
    check_choice,
    check_dense_spacing,
    check_flag,
    check_integer,
    check_nonnegative,
    check_number,
    check_points,
    check_positive,
    check_shape,
)
from sdm_logic.errors import InputError, ParameterError


def _one_line(info) -> str:
    text = str(info.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize("value", [1, 2.5, np.float32(0.5), np.int64(3)])
def test_numbers_are_accepted_as_float(value):
    got = check_positive(value, "x")
    assert type(got) is float and got == float(value)


@pytest.mark.parametrize("value", [0, -1.0, np.nan, np.inf, True, "1", None, [1.0], np.ones(1)])
def test_positive_refuses_anything_else_naming_the_argument(value):
    with pytest.raises(ParameterError, match=r"^lam must be a finite number > 0 mm, got") as info:
        check_positive(value, "lam", unit="mm")
    _one_line(info)


def test_bounds_optional_and_messages():
    assert check_nonnegative(0, "gamma") == 0.0
    assert check_nonnegative(None, "gamma", optional=True) is None
    with pytest.raises(ParameterError, match="gamma must be a finite number >= 0 mm or None"):
        check_nonnegative(-1e-9, "gamma", unit="mm", optional=True)
    assert check_number(2.0, "s", low=0.1, high=2.0) == 2.0
    assert check_number(0.1, "s", low=0.1, high=2.0) == 0.1
    for bad in (0.099, 2.001):
        with pytest.raises(ParameterError, match=r"s must be a finite number in \[0.1, 2\]"):
            check_number(bad, "s", low=0.1, high=2.0)
    with pytest.raises(ParameterError, match=r"in \(0, 1\]"):
        check_number(0.0, "f", low=0.0, high=1.0, strict=True)


def test_points():
    pts = check_points([[0, 1, 2], [3, 4, 5]])
    assert pts.dtype == float and pts.shape == (2, 3)
    assert check_points(np.zeros((0, 3))).shape == (0, 3)
    assert check_points(np.ones((4, 2)), "X", dim=None).shape == (4, 2)
    with pytest.raises(InputError, match=r"^targets must be an \(n, 3\) array"):
        check_points(np.ones((4, 2)), "targets")
    with pytest.raises(InputError, match=r"^X must be an \(n, D\) array"):
        check_points(np.ones((0, 2)), "X", dim=None)
    bad = np.ones((3, 3))
    bad[1, 1] = np.inf
    for dim in (3, None):
        with pytest.raises(InputError, match="^p contains NaN or inf") as info:
            check_points(bad, "p", dim=dim)
        _one_line(info)


def test_shape_choice_integer_flag():
    a = check_shape([[1, 2]], (1, 2), "observed")
    assert isinstance(a, np.ndarray)
    with pytest.raises(InputError, match=r"observed must have shape \(2, 3\), got \(1, 2\)"):
        check_shape([[1, 2]], (2, 3), "observed")
    assert check_choice("l1", ("ldm", "l1"), "method") == "l1"
    for bad in ("l3", ["l1"], None):
        with pytest.raises(ParameterError, match=r"method must be one of \('ldm', 'l1'\)"):
            check_choice(bad, ("ldm", "l1"), "method")
    assert check_integer(np.int32(2), "passes", low=1) == 2
    for bad in (0, 1.0, True, "2"):
        with pytest.raises(ParameterError, match="passes must be an integer >= 1"):
            check_integer(bad, "passes", low=1)
    assert check_flag(np.bool_(False), "masked") is False
    with pytest.raises(ParameterError, match="masked must be True or False"):
        check_flag(1, "masked")


@pytest.mark.parametrize("value", [0.3, 2, "auto", None])
def test_dense_spacing_accepts_mm_auto_none(value):
    assert check_dense_spacing(value) == value


@pytest.mark.parametrize("value", [0, -0.3, np.nan, np.inf, "fine", "Auto", True, [0.3]])
def test_dense_spacing_refuses_the_rest_with_one_message(value):
    with pytest.raises(ParameterError) as info:
        check_dense_spacing(value)
    assert _one_line(info) == f"dense_spacing must be > 0 mm, 'auto' or None, got {value!r}"
