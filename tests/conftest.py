"""Shared fixtures: a private table cache for the session, a private Minari folder per module,
headless SDL, and the built-in models."""

from __future__ import annotations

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
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MICROMANIP_CACHE", str(tmp_path_factory.mktemp("micromanip-cache")))
        yield


@pytest.fixture(scope="module")
def minari_root(tmp_path_factory):
    """The module's datasets go to a private ``MINARI_DATASETS_PATH``."""
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root))
        yield root


@pytest.fixture
def headless(monkeypatch, tmp_path):
    """SDL without a display, so the ``human`` mode opens an off-screen window."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))


@pytest.fixture(scope="session")
def models():
    """Built-in models at their default sample counts (tables shared in-process)."""
    from micromanip_env import HandModel

    return {name: HandModel(name, progress=False) for name in ("square120", "a", "b", "c")}


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
