"""Planners: optimality, completeness and validity (DESIGN §3, issue 3).

``StableRotationPlanner`` (A*, compiled and its Python reference), the same search with
``h = 0`` (Dijkstra) and the baseline ``StableGraspPlanner`` must return the same optimal cost,
or all say there is no plan, on random queries over the built-in objects and random polygons
(small sample counts keep the baseline fast). Every plan is replayed through the lattice rules
and checked against the hand model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from reference_search import ReferencePlanner

from micromanip_env import HandModel
from micromanip_env.lattice import DETACH, LIFT, LatticeRules, LatticeState, decode_action
from planner import Plan, StableGraspPlanner, StableRotationPlanner

from strategies import random_planar_object, small_model

#: (object, samples): small lattices so that the baseline stays fast
SMALL = [("b", 20), ("square120", 16), ("a", 24), ("c", 28)]
W_ROTS = (0.0, 0.01)


@pytest.fixture(scope="module")
def small_models() -> list[HandModel]:
    rng = np.random.default_rng(20261212)
    out = [small_model(name, l) for name, l in SMALL]
    out += [small_model(random_planar_object(rng), int(rng.integers(14, 22))) for _ in range(4)]
    return out


def planners(model: HandModel, w_rot: float):
    return (
        StableRotationPlanner(model, w_rot=w_rot),
        ReferencePlanner(model, w_rot=w_rot),
        StableRotationPlanner(model, w_rot=w_rot, heuristic=False),
        StableGraspPlanner(model, w_rot=w_rot),
    )


def check_valid(model: HandModel, plan: Plan, theta_goal: float, w_rot: float) -> None:
    """Replay the plan step by step and check every grasp against the hand model."""
    rules = LatticeRules(model, w_rot)
    state = plan.states[0]
    total = 0.0
    for action, expected in zip(plan.actions, plan.states[1:], strict=True):
        info = decode_action(action, model.n_samples)
        if info.kind == "detach" and not state.resting:
            assert model.can_detach(state.contacts, info.finger)
        if info.kind == "lift":
            assert model.can_pick_up(state.contacts)
        state, cost = rules.apply(state, action, theta_goal)
        total += cost
        assert state == expected
        if not state.resting:
            assert model.is_stable(state.contacts) and model.is_admissible(state.contacts)
    assert abs(state.theta - theta_goal) <= 1e-9
    assert math.isclose(total, plan.cost, rel_tol=1e-9, abs_tol=1e-9)
    assert len(plan.thetas) == len(plan.states) == len(plan.fingers)


def compare(model: HandModel, theta_goal: float, w_rot: float, start: LatticeState | None = None) -> Plan:
    """The four searches agree (found or not, cost) and every plan found replays; returns the
    first search's plan (callers count the plans found)."""
    results = [p.plan(theta_goal, start) for p in planners(model, w_rot)]
    assert len(results) == 4
    found = [r.found for r in results]
    assert len(set(found)) == 1, [(r.found, r.reason) for r in results]
    if found[0]:
        costs = [r.cost for r in results]
        assert np.allclose(costs, costs[0], rtol=1e-9, atol=1e-9), costs
        replayed = 0
        for r in results:
            check_valid(model, r, theta_goal, w_rot)
            replayed += 1
        assert replayed == 4
    else:
        assert all("budget" not in r.reason for r in results)
    return results[0]


@pytest.mark.parametrize("w_rot", W_ROTS)
@pytest.mark.parametrize("index", range(8))
def test_same_optimal_cost_random_queries(small_models, index, w_rot):
    """8 models × 20 goals × 2 weights = 320 queries, each run by the three searches."""
    model = small_models[index]
    rng = np.random.default_rng(1000 * index + int(w_rot * 100))
    goals = rng.uniform(-1.6 * np.pi, 1.6 * np.pi, 20)
    goals[:2] = [0.0, 3 * model.dtheta]  # a goal at the start orientation, one on the lattice
    found = sum(compare(model, float(theta_goal), w_rot).found for theta_goal in goals)
    # most goals of ±1.6π have a plan on these coarse models (a few lose theirs where a parked
    # finger stops the only rolling that reaches them); the searches agree on every one
    assert len(goals) == 20 and found >= 15


@seed(7)
@settings(max_examples=12)  # deadline and health checks: the conftest profile
@given(data=st.data())
def test_same_optimal_cost_hypothesis(data):
    poly_seed = data.draw(st.integers(0, 2**31 - 1), label="polygon seed")
    model = small_model(random_planar_object(np.random.default_rng(poly_seed)), 16)
    theta_goal = data.draw(st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False), label="goal")
    compare(model, theta_goal, data.draw(st.sampled_from(W_ROTS), label="w_rot"))


@pytest.mark.parametrize("w_rot", W_ROTS)
def test_planning_from_mid_episode_states(small_models, w_rot):
    """Re-planning from every state along a plan (resting or held, 2 or 3 fingers, any parks)
    agrees between the planners and never costs more than the rest of the plan."""
    rng = np.random.default_rng(5)
    checked = 0
    for model in small_models[:4]:
        rules = LatticeRules(model, w_rot)
        theta_goal = float(rng.uniform(np.pi, 1.8 * np.pi))
        plan = StableRotationPlanner(model, w_rot=w_rot).plan(theta_goal)
        if not plan.found:
            continue
        suffix = 0.0
        costs = [rules.apply(s, a, theta_goal)[1] for s, a in zip(plan.states, plan.actions, strict=False)]
        for i in range(len(plan.actions) - 1, 0, -1):
            suffix += costs[i]
            mid = plan.states[i]
            again = compare(model, theta_goal, w_rot, start=mid)
            assert again.found and again.cost <= suffix + 1e-9
            checked += 1
    assert checked > 10


def test_held_start_with_parked_finger():
    model = small_model("b", 20)
    tables = model.tables
    a, b = map(int, np.argwhere(tables.stable2)[0])
    start = LatticeState(2, (a, None, b), (None, 3, None), False, 2 * model.dtheta)
    compare(model, 2 * model.dtheta + 2.0, 0.01, start=start)
    compare(model, -1.0, 0.0, start=start)


def test_b_229_uses_one_finger_gait():
    """The paper's Fig. 11: pick up with two fingers, add the third, remove one, roll on."""
    model = HandModel("b", progress=False)
    plan = StableRotationPlanner(model).plan(math.radians(229.18))
    assert plan.found
    kinds = [decode_action(a, model.n_samples).kind for a in plan.actions]
    lift = plan.actions.index(LIFT)
    assert plan.states[lift].n_contacts == 2
    held = kinds[lift + 1:]
    assert held.count("attach") == 1 and held.count("detach") == 1
    assert held.index("attach") < held.index("detach")
    assert abs(plan.thetas[-1] - math.radians(229.18)) <= 1e-9


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 40 * math.pi, -1e9])
def test_non_finite_or_out_of_range_goal_is_a_clear_error(bad):
    model = small_model("square120", 16)
    for planner in (StableRotationPlanner(model), StableGraspPlanner(model)):
        with pytest.raises(ValueError, match=r"theta_goal.*(finite|out of range)"):
            planner.plan(bad)


def test_bad_queries_raise_or_explain():
    model = small_model("square120", 16)
    planner = StableRotationPlanner(model)
    with pytest.raises(TypeError):
        planner.plan("1.0")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        planner.plan(1.0, LatticeState(0, (0, 1, 2), (None, None, None), False, 0.5))
    lost = planner.plan(1.0, LatticeState(0, (0, 1, None), (None, None, -1), False, 0.0))
    assert not lost.found and "not a stable grasp" in lost.reason
    with pytest.raises(ValueError):
        StableRotationPlanner(model, max_expansions=0)
    with pytest.raises(ValueError):
        StableGraspPlanner(model, w_rot=-1.0)
    with pytest.raises(ValueError, match="unknown built-in"):
        HandModel("no-such-object")
    for cls in (StableRotationPlanner, StableGraspPlanner):
        tight = cls(model, max_expansions=1).plan(2 * math.pi)
        assert not tight.found and "budget exhausted" in tight.reason


def test_stats_and_empty_plan_at_goal():
    model = small_model("b", 20)
    plan = StableRotationPlanner(model).plan(1.0)
    stat_keys = {"nodes", "edges", "expansions", "seconds"}
    assert plan.found and stat_keys <= set(plan.stats)
    final = plan.states[-1]  # off the lattice, at the goal
    for cls in (StableRotationPlanner, StableGraspPlanner):
        again = cls(model).plan(1.0, start=final)
        assert again.found and again.cost == 0.0 and again.actions == [] and again.states == [final]
        with pytest.raises(ValueError, match="lattice"):
            cls(model).plan(2.0, start=final)  # off the lattice and not at this goal
    assert plan.actions[-1] != DETACH


@pytest.mark.slow
def test_default_sample_counts_agree_b():
    model = HandModel("b", progress=False)
    compare(model, math.radians(257), 0.01)


def test_not_stable_anywhere_is_a_clear_no_plan():
    from micromanip_env import HandParams

    model = small_model("square120", 16, HandParams(hold_wrench=1e3))
    for cls in (StableRotationPlanner, StableGraspPlanner):
        plan = cls(model).plan(1.0)
        assert not plan.found and "not stable anywhere" in plan.reason


def test_resting_detach_pruning_is_exact(small_models):
    """From a start without contacts the resting search skips detaches when the attach tables
    prove they never pay; the full resting search gives the same costs."""
    for model in small_models[:3]:
        pruned = StableRotationPlanner(model)
        assert pruned.graph.resting_detach_useless
        full = StableRotationPlanner(model)
        full.graph.resting_detach_useless = False
        for theta_goal in (0.7, -2.5, 4.0):
            a, b = pruned.plan(theta_goal), full.plan(theta_goal)
            assert a.found == b.found and (not a.found or math.isclose(a.cost, b.cost, rel_tol=1e-9))
