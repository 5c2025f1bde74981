"""The lift-state bound kernel of the stable-rotation planner against plain Python twins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_search import seed_bounds


def _random_case(rng, n=400, chains=30, width=40):
    return {
        "g": rng.uniform(100, 1500, n),
        "pos": rng.integers(0, 6, n),
        "tri": rng.random(n) < 0.5,
        "tri_node": rng.integers(0, chains, n),
        "pair_node": rng.integers(0, chains, n),
        "slot": rng.integers(0, 4, n),
        "one_edge": rng.uniform(0, 200, n),
        "length": rng.integers(1, 8, n),
        "tri_table": rng.uniform(0, 500, (chains, width)).astype(np.float32),
        "pair_table": rng.uniform(0, 500, (chains, 4, width)).astype(np.float32),
    }


def _ref_gait_bound(c, i, start_k, goal_index, offset_lo, use_table):
    bound = c["one_edge"][i]
    if use_table:
        col = goal_index - (start_k - c["pos"][i]) - offset_lo
        if c["tri"][i]:
            t = c["tri_table"][c["tri_node"][i], col]
        else:
            t = c["pair_table"][c["pair_node"][i], c["slot"][i], col]
        bound = max(bound, float(t))
    return bound


@pytest.mark.parametrize("use_table", [True, False])
def test_seed_bounds_match_plain_python(use_table):
    rng = np.random.default_rng(8)
    c = _random_case(rng)
    start_k, goal_index, offset_lo, k_min, k_max, dtheta = 0, 20, 0, -30, 30, 0.2
    theta_goal, eps, rot = 3.05, 1e-12, 17.0
    full = seed_bounds(
        c["g"], c["pos"], c["tri"], c["tri_node"], c["pair_node"], c["slot"], c["one_edge"], c["length"],
        start_k, k_min, k_max, dtheta, theta_goal, eps, goal_index, offset_lo, c["tri_table"],
        c["pair_table"], use_table, rot,
    )
    for i in range(len(c["g"])):
        want_gait = _ref_gait_bound(c, i, start_k, goal_index, offset_lo, use_table)
        k0 = start_k - c["pos"][i]
        lo, hi = max(k0, k_min), min(k0 + c["length"][i] - 1, k_max)
        f = c["g"][i] + rot
        if not (lo * dtheta - eps <= theta_goal <= hi * dtheta + eps):
            f += want_gait
        if math.isfinite(f):
            f -= 1e-9 * max(1.0, abs(f))
        assert full[i] == pytest.approx(f, rel=1e-12)
