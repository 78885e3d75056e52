"""Shared fixtures. MUJOCO_GL is set by ipmj itself before mujoco is imported."""

import numpy as np
import pytest

import ipmj  # noqa: F401


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
