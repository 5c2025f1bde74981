"""Random simple polygons (numpy generator and hypothesis strategy), random planar objects and
small hand models."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from micromanip_env import HandModel, HandParams, PlanarObject


def random_polygon(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """A random star-shaped (hence simple) CCW polygon of size ~100–500 µm."""
    n = int(rng.integers(3, 11)) if n is None else n
    while True:
        angles = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.r_[angles, angles[0] + 2 * np.pi])
        if gaps.min() > 0.15 and gaps.max() < np.pi - 0.05:
            break
    radii = rng.uniform(60, 250, n)
    return np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])


@st.composite
def star_polygons(draw, min_vertices: int = 3, max_vertices: int = 10):
    """hypothesis strategy over :func:`random_polygon`."""
    n = draw(st.integers(min_vertices, max_vertices))
    seed = draw(st.integers(0, 2**32 - 1))
    return random_polygon(np.random.default_rng(seed), n)


def random_planar_object(rng: np.random.Generator) -> PlanarObject:
    """A random star-shaped polygon of 4–7 vertices, about 150–350 µm across."""
    n = int(rng.integers(4, 8))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    angles += np.linspace(0, 0.5, n)  # keep vertices apart
    radii = rng.uniform(80, 180, n)
    verts = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
    return PlanarObject.from_vertices(verts, name=f"random{rng.integers(1 << 30)}")


def small_model(obj: PlanarObject | str, n_samples: int, params: HandParams | None = None) -> HandModel:
    """A model with few samples, its tables computed in this process (no disk cache), quietly."""
    return HandModel(obj, params, n_samples=n_samples, cache=False, progress=False)
