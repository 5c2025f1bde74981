"""The gait heuristic of the stable-rotation planner: kernels against plain Python twins, the
table never above the true cost-to-go, the disk cache, and goals beyond the table."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from micromanip_env import HandModel
from micromanip_env.lattice import LatticeState
from planner import QueryBounds, StableGraspPlanner, StableRotationPlanner, _kernels
from planner.heuristic import GaitHeuristic, _reverse_csr, chain_graph

from strategies import small_model

SMALL = [("b", 20), ("a", 24), ("c", 28)]


@pytest.fixture(scope="module", params=SMALL, ids=[f"{n}-{l}" for n, l in SMALL])
def planner(request) -> StableRotationPlanner:
    name, samples = request.param
    return StableRotationPlanner(small_model(name, samples))


def reference_backward(cover_lo, cover_hi, src, dst, shift, cost, offset_lo, n_offsets) -> np.ndarray:
    """Plain heapq twin of :func:`planner._kernels.backward_gait_dijkstra` over forward edges."""
    into: dict[int, list[tuple[int, int, float]]] = {}
    for u, v, s, c in zip(src.tolist(), dst.tolist(), shift.tolist(), cost.tolist(), strict=True):
        into.setdefault(v, []).append((u, s, c))
    out = np.full((len(cover_lo), n_offsets), math.inf)
    heap = []
    for v, (lo, hi) in enumerate(zip(cover_lo.tolist(), cover_hi.tolist(), strict=True)):
        for d in range(lo, hi):
            if 0 <= d - offset_lo < n_offsets:
                out[v, d - offset_lo] = 0.0
                heap.append((0.0, v, d - offset_lo))
    heapq.heapify(heap)
    while heap:
        h, v, i = heapq.heappop(heap)
        if h > out[v, i]:
            continue
        for u, s, c in into.get(v, ()):
            j = i + s
            if 0 <= j < n_offsets and h + c < out[u, j]:
                out[u, j] = h + c
                heapq.heappush(heap, (h + c, u, j))
    return out


def test_backward_dijkstra_matches_reference(planner):
    g = chain_graph(planner.graph)
    offset_lo, n_offsets = -40, 100
    rev = _reverse_csr(len(g["lengths"]), g["src"], g["dst"], g["shift"], g["cost"])
    fast = _kernels.backward_gait_dijkstra(g["cover_lo"], g["cover_hi"], *rev, offset_lo, n_offsets)
    slow = reference_backward(g["cover_lo"], g["cover_hi"], g["src"], g["dst"], g["shift"], g["cost"], offset_lo,
                              n_offsets)
    assert np.array_equal(np.isinf(fast), np.isinf(slow))
    assert np.allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], rtol=1e-12, atol=0)
    assert np.isfinite(fast).any() and np.isinf(fast).any()


def test_pair_kernels_match_reference(planner):
    gait = planner.gait
    graph, rules = planner.graph, planner.rules
    e = graph.attach_edges
    rng = np.random.default_rng(3)
    table = gait.tri.astype(np.float64)
    for node in rng.integers(0, len(graph.pair_length), 20).tolist():
        a, b = e["start"][node], e["start"][node + 1]
        park = int(rng.integers(0, rules.attach_cost_held.shape[0]))
        delta = int(rng.integers(gait.offset_lo + 5, gait.offset_lo + gait.n_offsets - 5))
        q_lo, q_hi = 0, int(graph.pair_length[node]) - 1
        fast = _kernels.pair_lookahead(table, e["q"][a:b], e["pos"][a:b], e["chain"][a:b],
                                       rules.attach_cost_held[park], e["sample"][a:b], q_lo, q_hi, delta,
                                       gait.offset_lo)
        slow = math.inf
        for i in range(a, b):
            col = delta - (e["q"][i] - e["pos"][i]) - gait.offset_lo
            if 0 <= col < gait.n_offsets:
                slow = min(slow, rules.attach_cost_held[park, e["sample"][i]] + table[e["chain"][i], col])
        assert fast == slow
    # the 2-finger seed bound from the homes: 0 where covered, else the first attach + table
    home = rules.n_samples
    for node in rng.integers(0, len(graph.pair_length), 10).tolist():
        a, b = e["start"][node], e["start"][node + 1]
        for col in rng.integers(0, gait.n_offsets, 10).tolist():
            d = col + gait.offset_lo
            want = 0.0 if 0 <= d < graph.pair_length[node] - 1 else min(
                (rules.attach_cost_held[home, e["sample"][i]] + table[e["chain"][i], col - (e["q"][i] - e["pos"][i])]
                 for i in range(a, b) if 0 <= col - (e["q"][i] - e["pos"][i]) < gait.n_offsets), default=math.inf)
            got = float(gait.pair_seed[node, 0, col])
            assert got <= want and (math.isinf(want) == math.isinf(got))
            assert math.isinf(want) or got >= want * (1 - 1e-3)  # the float32 margin


@pytest.mark.parametrize("w_rot", (0.0, 0.01))
def test_heuristic_never_exceeds_the_cost_to_go(planner, w_rot):
    """From held 3- and 2-finger starts, the table value (plus the rotation bound) never
    exceeds the optimal cost-to-go that Dijkstra finds."""
    model, graph = planner.model, planner.graph
    gait = planner.gait
    rules = planner.rules
    dijkstra = StableRotationPlanner(model, w_rot=w_rot, heuristic=False)
    rng = np.random.default_rng(11)
    w_rho = w_rot * model.rho
    checked = 0
    for _ in range(25):
        theta_goal = float(rng.uniform(-2 * np.pi, 2 * np.pi))
        goal_index = math.floor(theta_goal / model.dtheta)
        if rng.random() < 0.5:
            contacts = tuple(int(j) for j in graph.tri_ids[rng.integers(len(graph.tri_ids))])
            node, pos = graph.tri_at(contacts)  # type: ignore[arg-type]
            k = int(rng.integers(-5, 6))
            bound = float(gait.tri[node, goal_index - (k - pos) - gait.offset_lo])
            start = LatticeState(k, contacts, (None, None, None), False, k * model.dtheta)
        else:
            pair = tuple(int(j) for j in graph.pair_ids[rng.integers(len(graph.pair_ids))])
            node, pos = graph.pair_at(pair)  # type: ignore[arg-type]
            k = int(rng.integers(-5, 6))
            park = int(rng.integers(-1, model.n_samples))
            row = rules.park_row(2, park)
            e = graph.attach_edges
            a, b = e["start"][node], e["start"][node + 1]
            table_row = gait.pair_row(node, row, pos)
            bound = float(gait.pair[table_row, goal_index - (k - pos) - gait.offset_lo]) if table_row >= 0 else \
                _kernels.pair_lookahead(gait.tri, e["q"][a:b], e["pos"][a:b], e["chain"][a:b],
                                        rules.attach_cost_held[row], e["sample"][a:b], 0,
                                        int(graph.pair_length[node]) - 1, goal_index - (k - pos), gait.offset_lo)
            start = LatticeState(k, (pair[0], pair[1], None), (None, None, park), False, k * model.dtheta)
        plan = dijkstra.plan(theta_goal, start)
        if not plan.found:
            continue
        covered = plan.cost <= w_rho * abs(theta_goal - start.theta) + 1e-9  # no gait needed
        h = (0.0 if covered else bound) + w_rho * abs(theta_goal - start.theta)
        assert h <= plan.cost + 1e-9, (start, theta_goal, h, plan.cost)
        checked += 1
    assert checked >= 10


def test_gait_table_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("MICROMANIP_CACHE", str(tmp_path))
    model = HandModel("b", n_samples=18, progress=False)  # not shared yet: writes its tables here
    first = StableRotationPlanner(model)
    first.prepare()
    assert not first.gait.from_cache
    files = list(tmp_path.glob("*-gait*.npz"))
    assert len(files) == 1
    again = StableRotationPlanner(model)
    again.prepare()
    assert again.gait.from_cache
    assert np.array_equal(again.gait.tri, first.gait.tri)
    assert np.array_equal(again.gait.pair_seed, first.gait.pair_seed)
    assert np.array_equal(again.gait.pair, first.gait.pair)
    assert np.array_equal(again.gait.pair_index, first.gait.pair_index)
    files[0].write_bytes(b"not a table")
    corrupt = StableRotationPlanner(model)
    corrupt.prepare()
    assert not corrupt.gait.from_cache and np.array_equal(corrupt.gait.tri, first.gait.tri)


def test_table_values_are_float32_lower_bounds(planner):
    gait = planner.gait
    assert gait.tri.dtype == np.float32 and gait.pair_seed.dtype == np.float32
    assert gait.tri.shape == (len(planner.graph.tri_length), gait.n_offsets)
    assert np.all(gait.tri >= 0) and np.all(gait.tri[np.isfinite(gait.tri)] < 1e6)


def test_goals_beyond_the_table_fall_back_exactly():
    """A goal past the table's range uses the one-edge lookahead heuristic: same cost."""
    model = small_model("b", 20)
    for theta_goal in (6.5 * math.pi, -6.2 * math.pi):
        fast = StableRotationPlanner(model)
        fast._gait = GaitHeuristic(fast.graph, max_goal=4 * math.pi, cache=False)  # a table of ±2 turns
        bounds = QueryBounds.of(fast.rules, theta_goal, fast.rules.initial_state())
        assert not fast.gait.covers(math.floor(theta_goal / model.dtheta), bounds.k_min, bounds.k_max)
        plans = [fast.plan(theta_goal), StableRotationPlanner(model, heuristic=False).plan(theta_goal),
                 StableGraspPlanner(model).plan(theta_goal)]
        assert len({p.found for p in plans}) == 1
        if plans[0].found:
            assert np.allclose([p.cost for p in plans], plans[0].cost, rtol=1e-9)


def test_pair_rows_are_the_one_attach_lookahead(planner):
    """Each (2-finger chain, park row, run) row of the table is, off the run's own span, the
    cheapest attach from a position of the run plus the 3-finger value it leads to (the
    lookahead kernel over the run), rounded down by the table's margin; 0 where the run itself
    holds the goal. Its run is the one :meth:`StableRotationGraph.pair_run` gives from a
    position inside it, and the compiled row lookup agrees with the plain one."""
    from planner._search_kernels import gait_pair_row

    gait, graph, rules = planner.gait, planner.graph, planner.rules
    e = graph.attach_edges
    nodes, parks = np.nonzero(gait.pair_index >= 0)
    assert len(nodes) > 0
    rng = np.random.default_rng(3)
    checked = 0
    for i in rng.choice(len(nodes), size=min(60, len(nodes)), replace=False):
        node, park = int(nodes[i]), int(parks[i])
        rows = range(int(gait.pair_index[node, park]), int(gait.pair_stop[node, park]))
        assert len(rows) >= 1
        row = int(rng.choice(rows))
        lo, hi = (int(x) for x in gait.pair_run[row])
        length = int(graph.pair_length[node])
        assert 0 <= lo <= hi <= length - 1
        for entry in range(lo, hi + 1):
            if graph.pair_run(node, park, entry, 0, length - 1) == (lo, hi):
                assert gait.pair_row(node, park, entry) == row
                assert gait_pair_row(gait.pair_index, gait.pair_stop, gait.pair_run, graph.pair_block,
                                     graph.pair_offset, graph.pair_length, node, park, entry) == row
        a, b = e["start"][node], e["start"][node + 1]
        for col in rng.integers(0, gait.n_offsets, 8):
            delta = int(col) + gait.offset_lo
            got = float(gait.pair[row, col])
            if lo <= delta <= hi - 1:
                assert got == 0.0
                continue
            want = _kernels.pair_lookahead(gait.tri, e["q"][a:b], e["pos"][a:b], e["chain"][a:b],
                                           rules.attach_cost_held[park], e["sample"][a:b], lo, hi, delta,
                                           gait.offset_lo)
            if math.isinf(want):
                assert math.isinf(got)
            else:
                assert got <= want * (1 + 1e-6) and got == pytest.approx(want, rel=1e-3)
            checked += 1
    assert checked > 50
