"""Shared fixtures: a private home folder and table cache for the session, a private Minari
folder per module, headless SDL, and the built-in models."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from home_folder import RAY_HOME_ENTRIES, changes, listing

settings.register_profile(
    "microhand", deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("microhand")

# Test modules are imported (collected) before any fixture runs, and matplotlib and ezdxf fix
# their cache folders when they are imported: point both away from the home folder now.
_IMPORT_CACHES = tempfile.mkdtemp(prefix="microhand-test-caches-")
atexit.register(shutil.rmtree, _IMPORT_CACHES, ignore_errors=True)
os.environ.setdefault("MPLCONFIGDIR", os.path.join(_IMPORT_CACHES, "matplotlib"))
os.environ.setdefault("XDG_CACHE_HOME", os.path.join(_IMPORT_CACHES, "xdg-cache"))


@pytest.fixture(scope="session", autouse=True)
def _private_home(tmp_path_factory):
    """The session runs with ``HOME`` in an empty folder of its own, and fails at its end if
    anything was written there (a Ray token, ``ray_results``, a cache) or into the Ray entries
    of the user's own home (``~/.ray``, ``~/ray_results``)."""
    user_home = Path.home()
    user_before = listing(user_home, RAY_HOME_ENTRIES, depth=2)
    home = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        # font caches: matplotlib's (~/.cache/matplotlib, ~/.config/matplotlib), ezdxf's (~/.cache/ezdxf)
        mp.setenv("MPLCONFIGDIR", str(tmp_path_factory.mktemp("matplotlib")))
        mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg-cache")))
        yield home
    written = changes({}, listing(home)) + [f"{line} in {user_home}" for line in
                                           changes(user_before, listing(user_home, RAY_HOME_ENTRIES, depth=2))]
    assert not written, "the test session wrote into the home folder:\n" + "\n".join(written)


@pytest.fixture(scope="session", autouse=True)
def _table_cache(_private_home, tmp_path_factory):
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
