"""The compiled stable-rotation search against its plain Python reference
(``tests/reference_search.py``, run by ``ReferencePlanner``), and its lift-state kernels
against plain Python twins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_search import ReferencePlanner

from micromanip_env import HandModel
from micromanip_env.lattice import LatticeRules
from planner import StableRotationPlanner
from planner import _search_kernels as kernels
from planner.held import gait_offsets, seed_orders
from planner.plan import labelled_actions

SMALL = [("b", 20), ("a", 24), ("c", 28), ("square120", 16)]


@pytest.fixture(scope="module", params=SMALL, ids=[f"{n}-{l}" for n, l in SMALL])
def model(request) -> HandModel:
    name, samples = request.param
    return HandModel(name, n_samples=samples, cache=False, progress=False)


@pytest.mark.parametrize("w_rot", (0.0, 0.01))
def test_same_plans_as_the_python_reference(model, w_rot):
    """Same cost for A* and Dijkstra (the resting phase may pick another lift state of the same
    cost: the compiled search releases them in a precomputed order of their ``f`` bounds)."""
    rng = np.random.default_rng(int(w_rot * 1000) + model.n_samples)
    goals = [*rng.uniform(-3.5 * np.pi, 3.5 * np.pi, 14), 0.0, 2 * model.dtheta, 7.0 * np.pi]
    costs_compared = 0
    for heuristic in (True, False):
        fast = StableRotationPlanner(model, w_rot=w_rot, heuristic=heuristic)
        slow = ReferencePlanner(model, w_rot=w_rot, heuristic=heuristic)
        for theta_goal in goals:
            a, b = fast.plan(float(theta_goal)), slow.plan(float(theta_goal))
            assert a.found == b.found, (theta_goal, a.reason, b.reason)
            if a.found:
                assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9), (theta_goal, a.cost, b.cost)
                costs_compared += 1
            else:
                assert a.reason == b.reason
    assert costs_compared == 2 * len(goals)  # every goal here has a plan, with and without the heuristic


def test_held_starts_agree_with_the_python_reference(model):
    """From held starts (no resting phase) the open list runs in the same order: same actions."""
    rng = np.random.default_rng(4)
    fast, slow = StableRotationPlanner(model), ReferencePlanner(model)
    checked = 0
    for _ in range(6):
        plan = fast.plan(float(rng.uniform(np.pi, 2 * np.pi)))
        if not plan.found:
            continue
        for state in plan.states[len(plan.states) // 2:-1]:
            theta_goal = float(rng.uniform(-2 * np.pi, 2 * np.pi))
            a, b = fast.plan(theta_goal, state), slow.plan(theta_goal, state)
            assert a.found == b.found
            if a.found:
                assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9)
                assert a.actions == b.actions
                assert a.stats["expansions"] == b.stats["expansions"] and a.stats["nodes"] == b.stats["nodes"]
                checked += 1
    assert checked >= 5


def test_a_fresh_resting_tree_grows_between_kernel_runs():
    """The first query meets the resting tree's frontier: the tree grows and the kernel runs
    again, with the reference's cost; after ``prepare`` nearby goals need no growth (with the
    part-only paths: the paths around the other fingers take the search over lower bounds)."""
    model = HandModel("b", n_samples=20, cache=False, progress=False)
    fresh = StableRotationPlanner(model, detours=False)
    plan = fresh.plan(1.5 * np.pi)
    assert plan.found and plan.stats["kernel_runs"] >= 2 and plan.stats["resting_expansions"] > 0
    want = ReferencePlanner(model, detours=False).plan(1.5 * np.pi)
    assert math.isclose(plan.cost, want.cost, rel_tol=1e-9)
    warm = StableRotationPlanner(model, detours=False)
    warm.prepare(warm_up=(2 * np.pi, -2 * np.pi))
    for theta_goal in (1.9 * np.pi, -1.7 * np.pi, 0.6 * np.pi):
        again = warm.plan(theta_goal)
        assert again.stats["kernel_runs"] == 1 and again.stats["resting_expansions"] == 0


def test_budgets():
    model = HandModel("b", n_samples=20, cache=False, progress=False)
    plan = StableRotationPlanner(model, max_expansions=1, heuristic=False).plan(1.7 * np.pi)
    assert not plan.found and "budget exhausted: 1 expansions" in plan.reason


def test_budget_reasons_name_the_whole_budget():
    """From resting starts the bounded search and its resting paths share one budget; a query
    that runs out names the planner's budget, not what its last part was given."""
    from planner.bench import random_walk_starts

    model = HandModel("b", n_samples=20, cache=False, progress=False)
    planner = StableRotationPlanner(model, max_expansions=10)
    starts = random_walk_starts(planner.rules, np.random.default_rng(3), episodes=30)
    reasons = {planner.plan(goal, start=state).reason for state, goal in starts if state.resting}
    budget = {r for r in reasons if r.startswith("budget exhausted")}
    assert budget == {"budget exhausted: 10 expansions"}  # some ran out in a later part of the query


def test_held_search_keeps_the_release_of_its_memory_in_hand(monkeypatch):
    """The held search stops before its deadline by what releasing (and growing) its arrays
    would take at the measured rates: at an absurd rate (1 s per byte) a query with a minute's
    budget stops at its first check, at the machine's rates it plans."""
    from planner import held

    rates = held.memory_rates()
    assert all(math.isfinite(r) and r >= 0 for r in rates)
    assert held.memory_rates() == rates  # measured once per process
    model = HandModel("b", n_samples=20, cache=False, progress=False)
    assert StableRotationPlanner(model, time_budget=60.0).plan(1.7 * np.pi).found
    monkeypatch.setattr(held, "_MEMORY_RATES", [(1.0, 1.0)])
    plan = StableRotationPlanner(model, time_budget=60.0).plan(1.7 * np.pi)
    assert not plan.found and plan.reason == "budget exhausted: 60 s"  # the query's budget, not what was left
    assert plan.stats["expansions"] < 256


def test_labelled_actions_track_the_fingers(model):
    """The labelling replays to the same states as the lattice rules (checked by the plan)."""
    planner = StableRotationPlanner(model)
    replayed = 0
    for theta_goal in (0.8 * np.pi, -1.3 * np.pi):
        plan = planner.plan(theta_goal)
        assert plan.found, plan.reason
        rules = LatticeRules(model, planner.w_rot)
        state = plan.states[0]
        for action, expected in zip(plan.actions, plan.states[1:], strict=True):
            state, _ = rules.apply(state, action, theta_goal)
            assert state == expected
            replayed += 1
    assert replayed >= 4
    rules = planner.rules
    empty = labelled_actions(rules, rules.initial_state(), [], [], None)  # type: ignore[arg-type]
    assert empty == []


# -- lift-state kernels against plain Python twins ---------------------------------------------
def test_seed_select_is_the_smallest_f_then_index():
    rng = np.random.default_rng(1)
    f = np.round(rng.uniform(0, 20, 500))  # many ties
    for n_rest, take in ((500, 32), (40, 32), (7, 7), (0, 0)):
        rest = rng.permutation(500)[:n_rest].astype(np.int64)
        got = kernels.seed_select(f, rest, n_rest, take)
        want = sorted(rest.tolist(), key=lambda i: (f[i], i))[:take]
        assert got.tolist() == want


def _reference_orders(table, g, one_edge, pos, length, d_lo):
    out = []
    for r in range(table.shape[0]):
        d = d_lo + r
        rows = []
        for i in range(len(g)):
            b = g[i]
            if not (-pos[i] - 1 <= d <= length[i] - 1 - pos[i]):
                b += max(float(table[r, i]), one_edge[i])
            if math.isfinite(b):
                rows.append((b, i))
        out.append(sorted(rows))
    return out


def test_seed_orders_match_plain_python():
    rng = np.random.default_rng(2)
    n = 300
    g = np.round(rng.uniform(100, 900, n), 1)
    one_edge = rng.uniform(0, 100, n)
    one_edge[rng.random(n) < 0.1] = np.inf
    pos, length = rng.integers(0, 5, n), rng.integers(5, 9, n)
    table = np.round(rng.uniform(0, 300, (12, n))).astype(np.float32)
    start, idx, bound = kernels.seed_orders(table, g, one_edge, pos, length, -6)
    want = _reference_orders(table, g, one_edge, pos, length, -6)
    for r, rows in enumerate(want):
        assert idx[start[r]:start[r + 1]].tolist() == [i for _, i in rows]
        assert np.allclose(bound[start[r]:start[r + 1]], [b for b, _ in rows], rtol=0, atol=0)


def test_seed_table_values_match_plain_python():
    rng = np.random.default_rng(3)
    n, chains, width = 200, 9, 30
    tri_table = rng.uniform(0, 9, (chains, width)).astype(np.float32)
    pair_table = rng.uniform(0, 9, (chains, 4, width)).astype(np.float32)
    tri, tri_node, pair_node = rng.random(n) < 0.5, rng.integers(0, chains, n), rng.integers(0, chains, n)
    slot, pos = rng.integers(0, 4, n), rng.integers(0, 6, n)
    got = kernels.seed_table_values(tri_table, pair_table, tri, tri_node, pair_node, slot, pos, -4, 33, 0)
    for r in range(33):
        for i in range(n):
            col = -4 + r + pos[i]
            want = 0.0 if not 0 <= col < width else (
                tri_table[tri_node[i], col] if tri[i] else pair_table[pair_node[i], slot[i], col])
            assert got[r, i] == np.float32(want)


def test_seed_orders_are_lower_bounds_of_the_released_f(model):
    """Every lift state's bound in the order is at most the ``f`` the search gives it."""
    planner = StableRotationPlanner(model)
    planner.prepare(warm_up=(1.5 * np.pi,))
    start = planner.rules.initial_state()
    tree = planner._tree(start)
    orders = seed_orders(tree, planner.gait, planner.graph, gait_offsets(planner.gait, start.k))
    assert len(orders) == len(gait_offsets(planner.gait, start.k))
    rows = tree.seed_table(planner.graph)
    for d in (-5, 0, 3, 9):
        idx, bound = orders[d]
        assert np.all(np.diff(bound) >= 0)
        assert np.all(bound >= rows["g"][idx] - 1e-9)
