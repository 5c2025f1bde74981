"""Shared fixtures: a private table cache for the session, and the built-in models."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "microhand", deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("microhand")


@pytest.fixture(scope="session", autouse=True)
def _table_cache(tmp_path_factory):
    """Every test session computes its tables into its own cache folder."""
    old = os.environ.get("MICROMANIP_CACHE")
    os.environ["MICROMANIP_CACHE"] = str(tmp_path_factory.mktemp("micromanip-cache"))
    yield
    if old is None:
        os.environ.pop("MICROMANIP_CACHE", None)
    else:
        os.environ["MICROMANIP_CACHE"] = old


@pytest.fixture(scope="session")
def models():
    """Built-in models at their default sample counts (tables shared in-process)."""
    from micromanip_env import HandModel

    return {name: HandModel(name, progress=False) for name in ("square120", "a", "b", "c")}


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
