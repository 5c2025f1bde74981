"""Random simple polygons (numpy generator and hypothesis strategy)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st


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
