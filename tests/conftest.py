"""Shared fixtures for the SDM test suite."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator: every test draw is reproducible."""
    return np.random.default_rng(20130628)
