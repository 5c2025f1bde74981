"""A fixed-size encoding of a part's shape, so one policy can act on any part.

:func:`shape_encoding` resamples the contour at ``K`` points (default :data:`SHAPE_POINTS` =
32) equally spaced by arc length, ``s_k = (k + ½)·L/K`` from vertex 0 counter-clockwise (the
same convention as the ``l`` contact samples, ``s_j = (j + ½)·L/l``), and lists, in the object
frame (centroid origin, the frame of the observation's finger centres):

==============  =====================================================  ========  =====
entries         value                                                  range     unit
==============  =====================================================  ========  =====
``4k, 4k+1``    point ``k``: ``x/ρ, y/ρ``                              [−1, 1]   ρ
``4k+2, 4k+3``  outward unit normal at point ``k``: ``n_x, n_y``       [−1, 1]   1
``4K``          ``ρ / 500 µm`` (the part's size)                       [0, 2]    1
``4K + 1``      ``dθ``: the rotation of one lattice step, rad          [0, π]    rad
==============  =====================================================  ========  =====

``ρ`` is the largest centroid–contour distance, so every point lies in the unit disc. A point
landing exactly on a vertex takes the normal of the edge that starts there. The encoding
depends on the part only (it is constant over an episode), so a policy sees which part it
holds; with ``K = 32`` the 100–500 µm generated parts are resolved to ``L/32`` (10–60 µm).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import PlanarObject

__all__ = ["SHAPE_POINTS", "SIZE_SCALE", "shape_bounds", "shape_encoding", "shape_size"]

#: contour points of the encoding
SHAPE_POINTS = 32
#: the size entry is ``ρ / SIZE_SCALE``, µm
SIZE_SCALE = 500.0


def shape_size(points: int = SHAPE_POINTS) -> int:
    """Length of the encoding of ``points`` contour points."""
    return 4 * points + 2


def shape_bounds(points: int = SHAPE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of the encoding (float32)."""
    high = np.ones(shape_size(points), dtype=np.float32)
    high[-2] = 2.0
    high[-1] = np.float32(math.pi)
    low = -high
    low[-2:] = 0.0
    return low, high


def shape_encoding(obj: PlanarObject, dtheta: float, points: int = SHAPE_POINTS) -> np.ndarray:
    """The encoding of ``obj`` (float32 ``(4·points + 2,)``, see the module docstring).

    :param obj: the part.
    :param dtheta: its lattice step ``ds/r``, rad.
    :param points: contour points ``K`` (≥ 3).
    """
    if isinstance(points, bool) or not isinstance(points, int) or points < 3:
        raise ValueError(f"points must be an integer ≥ 3, got {points!r}")
    rho = obj.characteristic_length
    s = (np.arange(points) + 0.5) * obj.perimeter / points
    xy, normals, _, _ = obj.contour_point(s)
    out = np.empty(shape_size(points), dtype=np.float32)
    body = np.column_stack([xy / rho, normals]).ravel()
    out[: 4 * points] = np.clip(body, -1.0, 1.0)
    out[-2] = min(rho / SIZE_SCALE, 2.0)
    out[-1] = min(float(dtheta), math.pi)
    return out
