"""The stable-rotation planner from the states a random policy visits: the closed-form resting
phase against the resting Dijkstra tree, plans from random starts against plain Dijkstra with
the resting tree and against the stable-grasp baseline, and the checks of bad queries."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from reference_search import ReferencePlanner

from micromanip_env.lattice import ROTATE_TO_GOAL, LatticeRules, LatticeState, attach_action
from planner import StableGraspPlanner, StableRotationPlanner
from planner.bench import random_walk_starts as random_walk_states
from planner.graph import StableRotationGraph
from planner.plan import labelled_actions, replay, replay_cost
from planner.resting import (
    CompiledRestingPath,
    CompiledRestingTree,
    RestingLifts,
    RestingPath,
    RestingTree,
    resting_moves,
    resting_root,
    straight_cost,
    straight_costs,
)
from planner.rotations import _MAX_RESTING_PATHS

from strategies import random_planar_object, small_model

SMALL = [("b", 20), ("a", 24), ("c", 28), ("square120", 16)]
W_ROTS = (0.0, 0.01)


@pytest.fixture(scope="module", params=SMALL, ids=[f"{n}-{l}" for n, l in SMALL])
def model(request):
    name, samples = request.param
    return small_model(name, samples)


def random_resting_start(rules: LatticeRules, rng: np.random.Generator) -> LatticeState:
    """A random resting start: separated accessible contacts on random fingers, the other
    fingers parked at their home or behind a random sample."""
    acc = np.flatnonzero(rules.tables.accessible)
    n = int(rng.integers(0, 4))
    present: list[int] = []
    for j in rng.permutation(acc).tolist():
        if len(present) == n:
            break
        if all(rules.separated[j, x] for x in present):
            present.append(j)
    fingers = rng.permutation(3).tolist()
    contacts: list[int | None] = [None] * 3
    parks: list[int | None] = [None] * 3
    for f, j in zip(fingers, present, strict=False):
        contacts[f] = j
    for f in range(3):
        if contacts[f] is None:
            parks[f] = -1 if rng.random() < 0.4 else int(rng.integers(0, rules.n_samples))
    return LatticeState(0, tuple(contacts), tuple(parks), True, 0.0)  # type: ignore[arg-type]


def test_closed_form_resting_phase_matches_the_resting_tree(model):
    """Every lift state and its least resting cost from the rest start (every finger home, where
    no finger meets another): the closed form (:class:`RestingLifts`) against the Dijkstra tree
    over resting states, detaches included, grown to the end."""
    rules = LatticeRules(model, 0.01)
    graph = StableRotationGraph(rules)
    assert graph.resting_detach_useless
    start = rules.initial_state()
    root = resting_root(rules, start)
    l = rules.n_samples
    if model.rho < 4 * model.params.finger_radius:  # homes (2ρ out) within 2r of a back-off: not simple
        assert not graph.resting_is_simple(root) and (rules.near[:l, 2 * l:] != 0).any()
        return
    assert graph.resting_is_simple(root)
    tree = RestingTree(rules, root, detaches=True)
    tree.grow(math.inf)
    want = dict((key, g) for g, key in tree.seeds)
    lifts = RestingLifts(rules, graph, root)
    lifts.grow(math.inf)
    got = {key: g for g, key in lifts.seeds}
    assert set(got) <= set(want), root
    held = rules.attach_cost_held
    compared = 0
    for key, g in want.items():
        if key in got:  # a lift state of both: the tree's cost is the least, the closed form's is real
            assert got[key] >= g - 1e-9
        if not key[1]:  # 3-finger lift states: the same cost
            assert math.isclose(got[key], g, rel_tol=1e-12, abs_tol=1e-9), (root, key)
        else:  # 2-finger: one of the closed form's, same grasp, is no worse whatever the free finger does next
            assert any(
                other[0] == key[0] and c <= g + 1e-9 and np.all(c + held[other[1][0]] <= g + held[key[1][0]] + 1e-9)
                for other, c in got.items()), (root, key)
        compared += 1
    # its moves replay through the lattice rules at the cost found
    for g, key in list(lifts.seeds)[:: max(1, len(lifts.seeds) // 25)]:
        actions = labelled_actions(rules, start, lifts.moves_to(key), [], None)  # type: ignore[arg-type]
        state, cost = start, 0.0
        for a in actions:
            state, c = rules.apply(state, a, 0.0)
            cost += c
        assert resting_root(rules, state) == key and math.isclose(cost, g, rel_tol=1e-12, abs_tol=1e-9)
    assert compared > 100


def test_resting_starts_where_fingers_meet_use_the_resting_tree(model):
    """A resting start with a contact, or with a finger parked next to the part (its park point
    is within ``2r`` of the contact centre it backed off from), is not simple: the planner
    searches its resting phase state by state with detaches (the order of the fingers' moves
    matters there), and the closed form is never used for it."""
    rules = LatticeRules(model, 0.01)
    planner = StableRotationPlanner(model, w_rot=0.01)
    graph = planner.graph
    assert not graph.quiet_park[: rules.n_samples].any()  # a park point is r + C = 2r from its contact
    rng = np.random.default_rng(model.n_samples + 1)
    checked = 0
    for _ in range(12):
        start = random_resting_start(rules, rng)
        root = resting_root(rules, start)
        if not root[0] and all(row >= rules.n_samples for row in root[1]):
            continue  # every finger home: the rest start
        assert not graph.resting_is_simple(root)
        tree = planner._tree(start)
        assert isinstance(tree, RestingTree) and tree.detaches
        checked += 1
    assert checked >= 8


@pytest.mark.parametrize("detaches", [True, False])
def test_compiled_resting_tree_matches_its_python_twin(model, detaches):
    """:class:`CompiledRestingTree` (the numba kernel) against :class:`RestingTree` from random
    resting starts, grown in steps: the same lift states in the same order with the same costs,
    the same counts, frontier and moves, the same seed table after every step."""
    rules = LatticeRules(model, 0.01)
    rng = np.random.default_rng(model.n_samples + 3 + detaches)
    graph = StableRotationGraph(rules)
    seeds = 0
    for _ in range(6):
        root = resting_root(rules, random_resting_start(rules, rng))
        twin, tree = RestingTree(rules, root, detaches), CompiledRestingTree(rules, root, detaches)
        for limit in (rules.detach_cost, 4 * rules.detach_cost, 8 * rules.detach_cost):
            twin.grow(limit)
            tree.grow(limit)
            assert list(tree.seeds) == twin.seeds and tree.seeds[-1:] == twin.seeds[-1:], root
            assert (tree.size, tree.expansions, tree.relaxed) == (twin.size, twin.expansions, twin.relaxed)
            assert tree.frontier() == twin.frontier()
            for name in ("g", "tri", "node", "pos", "park"):  # the seed table extended as the tree grows
                np.testing.assert_array_equal(tree.seed_table(graph)[name], twin.seed_table(graph)[name])
        if math.isfinite(twin.frontier()):
            twin.settle_one()
            tree.settle_one()
        assert list(tree.seeds) == twin.seeds and tree.expansions == twin.expansions
        for _, key in twin.seeds[:: max(1, len(twin.seeds) // 12)]:
            assert tree.moves_to(key) == twin.moves_to(key)
        seeds += len(twin.seeds)
        for name in ("g", "tri", "node", "pos", "park"):
            np.testing.assert_array_equal(tree.seed_table(graph)[name], twin.seed_table(graph)[name])
    assert seeds > (20 if detaches else 3)  # without detaches few random starts can lift


def test_bounded_resting_queries_match_the_resting_tree(model):
    """Resting starts where fingers can meet: the search over the closed form's lower bounds,
    kept where its plan replays legally and no re-parked lift state can be cheaper, against the
    resting phase searched state by state (that first step switched off): the same costs, and
    the bounded search answers many of these starts itself."""
    rules = LatticeRules(model, 0.01)
    fast = StableRotationPlanner(model)
    exact = StableRotationPlanner(model)
    exact._bounded_query = lambda *args, **kwargs: None  # the state-by-state resting phase only
    rng = np.random.default_rng(11 + model.n_samples)
    kinds: dict[str, int] = {}
    for state, goal in random_walk_states(rules, rng, episodes=30):
        if not state.resting or fast.graph.resting_is_simple(resting_root(rules, state)):
            continue
        a, b = fast.plan(goal, start=state), exact.plan(goal, start=state)
        assert a.found == b.found, (state, goal, a.reason, b.reason)
        if a.found:
            assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9), (state, goal)
        kind = str(a.stats.get("bounded_search"))
        kinds[kind] = kinds.get(kind, 0) + 1
    assert kinds.get("optimal", 0) >= 5, kinds


def test_kept_lift_selections_answer_as_a_fresh_search(model):
    """The bounded search keeps ``lift_select``'s answer per goal offset on a start's closed form
    (its rounds and later goals at the same offset read it again, whatever lift states were
    searched with the obstacles meanwhile): two goals in one lattice cell, then the first again,
    from each resting start where fingers can meet, against the same queries with nothing kept.
    The same costs, and the kept answers were read again."""
    rules = LatticeRules(model, 0.01)
    kept, fresh = StableRotationPlanner(model), StableRotationPlanner(model)
    rng = np.random.default_rng(5 + model.n_samples)
    dtheta, asked = rules.dtheta, 0
    for state, goal in random_walk_states(rules, rng, episodes=20):
        if not state.resting or kept.graph.resting_is_simple(resting_root(rules, state)):
            continue
        cell = math.floor(goal / dtheta)
        for theta in ((cell + 0.3) * dtheta, (cell + 0.7) * dtheta, (cell + 0.3) * dtheta):
            a = kept.plan(theta, start=state)
            fresh._bound_lifts.clear()  # nothing kept: lift_select runs again, no override known
            b = fresh.plan(theta, start=state)
            assert a.found == b.found, (state, theta)
            if a.found:
                assert math.isclose(a.cost, b.cost, rel_tol=1e-12, abs_tol=1e-12), (state, theta)
            asked += a.stats.get("bounded_search") is not None
    selections = sum(len(lifts.selected) for lifts in kept._bound_lifts.values())
    assert asked >= 6 and 0 < selections < asked, (asked, selections)


def test_resting_path_matches_the_whole_resting_tree(model):
    """:class:`RestingPath` (A* from a resting start to one resting state, with the fingers as
    obstacles of each other) against the Dijkstra tree over every resting state grown to the
    end: the same least cost, ``inf`` where the tree never reaches the target, moves that replay
    at that cost; run in chunks, its open bound never exceeds the cost. Its numba twin
    (:class:`CompiledRestingPath`) runs beside it in the same chunks: the same open bound,
    states pushed and expanded after every chunk, the same cost and moves."""
    rules = LatticeRules(model, 0.01)
    graph = StableRotationGraph(rules)
    rng = np.random.default_rng(17 + model.n_samples)
    lifts_of = RestingLifts(rules, graph, resting_root(rules, rules.initial_state()), exact_only=False)
    compared = unreachable = chunked = 0
    for _ in range(4):
        root = resting_root(rules, random_resting_start(rules, rng))
        tree = CompiledRestingTree(rules, root, True)
        tree.grow(math.inf)
        reached = {key: g for g, key in tree.seeds}
        for row in rng.choice(lifts_of.size, size=min(12, lifts_of.size), replace=False).tolist():
            target = lifts_of.key_of(row)
            want = reached.get(target, math.inf)
            path = RestingPath(rules, root, target)
            fast = CompiledRestingPath(rules, root, target)
            bounds = []
            while path.result is None:
                assert (fast.result is None and fast.bound == path.bound and fast.counter == path.counter
                        and fast.expansions == path.expansions), (root, target)
                bounds.append(path.bound)
                path.advance(3)
                fast.advance(3)
            assert fast.result == path.result, (root, target)
            cost, moves = path.result
            assert all(b <= cost + 1e-9 * max(1.0, cost) for b in bounds)
            chunked += len(bounds) > 1
            if math.isinf(want):
                assert math.isinf(cost)
                unreachable += 1
                continue
            assert math.isclose(cost, want, rel_tol=1e-9, abs_tol=1e-9), (root, target)
            key, total = root, 0.0
            for move in moves:
                nxt = {m: (k, c) for k, c, m in resting_moves(rules, key)}
                key, c = nxt[move]
                total += c
            assert key == target and math.isclose(total, cost, rel_tol=1e-9, abs_tol=1e-9)
            compared += 1
    assert compared >= 10 and chunked >= 3, (compared, unreachable, chunked)


@pytest.mark.parametrize("path_type", [RestingPath, CompiledRestingPath])
def test_resting_path_rejects_keys_it_cannot_search(path_type):
    """A root or target that is not a resting key (unsorted contacts or parks, other than three
    fingers) is refused with the field named, by both twins alike."""
    rules = LatticeRules(small_model("b", 20), 0.01)
    good = resting_root(rules, rules.initial_state())
    for root, target, field in ((((5, 2), (3,)), good, "root"), (good, ((1, 4), (22, 20)), "target"),
                                (good, ((1, 4), ()), "target")):
        with pytest.raises(ValueError, match=f"^{field} must be a resting key"):
            path_type(rules, root, target)


def test_straight_cost_matrix_matches_the_per_place_costs(model):
    """:func:`straight_costs` (the matrix the compiled resting path reads) against
    :func:`straight_cost` for every pair of places; some entries finite, some not."""
    rules = LatticeRules(model, 0.01)
    table = straight_costs(rules)
    n = 2 * rules.n_samples + 3
    assert table.shape == (n, n)
    want = np.array([[straight_cost(rules, p, w) for w in range(n)] for p in range(n)])
    assert np.array_equal(table, want)
    assert np.isfinite(want).any() and np.isinf(want).any()


def _reference(model, w_rot: float) -> StableRotationPlanner:
    """Plain Dijkstra with the resting phase searched state by state (the resting tree)."""
    ref = StableRotationPlanner(model, w_rot=w_rot, heuristic=False)
    ref.graph.resting_detach_useless = False
    return ref


@pytest.mark.parametrize("w_rot", W_ROTS)
def test_random_policy_starts_same_cost_as_dijkstra(model, w_rot):
    """Hundreds of starts a random policy visits (resting and held, 1–3 contacts, any parks,
    unreachable goals included): A* equals plain Dijkstra with the resting tree."""
    rules = LatticeRules(model, w_rot)
    rng = np.random.default_rng(7 + model.n_samples + int(100 * w_rot))
    starts = random_walk_states(rules, rng, episodes=40)
    fast, tree_ref = StableRotationPlanner(model, w_rot=w_rot), _reference(model, w_rot)
    ref = StableRotationPlanner(model, w_rot=w_rot, heuristic=False)
    compared = unreachable = resting = 0
    for i, (state, goal) in enumerate(starts[:200]):
        turns = goal + float(rng.choice((-1, 1))) * 2 * math.pi * float(rng.integers(1, 4))
        for theta_goal in (goal, turns) if i % 4 == 0 else (goal,):
            # plain Dijkstra; every 8th start with the resting phase searched state by state
            b = (tree_ref if i % 8 == 0 else ref).plan(theta_goal, start=state)
            a = fast.plan(theta_goal, start=state)
            assert a.found == b.found, (state, theta_goal, a.reason, b.reason)
            assert "budget" not in a.reason and "budget" not in b.reason
            if a.found:
                assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9), (state, theta_goal)
            unreachable += not a.found
            resting += state.resting
            compared += 1
    assert compared >= 220 and unreachable > 0 and resting > 20


@pytest.mark.parametrize("w_rot", W_ROTS)
def test_random_policy_starts_agree_with_the_baseline(w_rot):
    """The stable-grasp baseline (an independent search over the lattice) from random starts."""
    model = small_model("b", 20)
    rules = LatticeRules(model, w_rot)
    rng = np.random.default_rng(11 + int(100 * w_rot))
    starts = random_walk_states(rules, rng, episodes=15)
    fast, base = StableRotationPlanner(model, w_rot=w_rot), StableGraspPlanner(model, w_rot=w_rot)
    compared = 0
    for state, goal in starts[::2]:
        a, b = fast.plan(goal, start=state), base.plan(goal, start=state)
        assert a.found == b.found, (state, goal, a.reason, b.reason)
        if a.found:
            assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9)
        compared += 1
    assert compared >= 40


@seed(3)
@settings(max_examples=8)
@given(data=st.data())
def test_random_polygon_random_starts_hypothesis(data):
    """Random polygons, random-policy starts, both weights: A* equals plain Dijkstra."""
    poly_seed = data.draw(st.integers(0, 2**31 - 1), label="polygon seed")
    model = small_model(random_planar_object(np.random.default_rng(poly_seed)), 16)
    w_rot = data.draw(st.sampled_from(W_ROTS), label="w_rot")
    rules = LatticeRules(model, w_rot)
    starts = random_walk_states(rules, np.random.default_rng(poly_seed), episodes=6)
    fast, ref = StableRotationPlanner(model, w_rot=w_rot), _reference(model, w_rot)
    for state, goal in starts[:20]:
        a, b = fast.plan(goal, start=state), ref.plan(goal, start=state)
        assert a.found == b.found and (not a.found or math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9))


def test_inconsistent_starts_name_the_field():
    model = small_model("b", 20)
    rules = LatticeRules(model, 0.01)
    planner = StableRotationPlanner(model)
    acc = np.flatnonzero(rules.tables.accessible)
    close = next((int(a), int(b)) for a in acc for b in acc if a != b and not rules.separated[a, b])
    cases = [
        (LatticeState(0, (int(acc[0]), None, None), (3, -1, -1), True, 0.0), r"parks\[0\] = 3"),
        (LatticeState(1, (None, None, None), (-1, -1, -1), True, model.dtheta), r"resting start lies at θ = 0"),
        (LatticeState(0, (close[0], close[1], None), (None, None, -1), True, 0.0), "inadmissible"),
        (LatticeState(0, (None, None, None), (-1, -1, 99), True, 0.0), "park code"),
    ]
    inaccessible = np.flatnonzero(~rules.tables.accessible)
    if len(inaccessible):
        cases.append((LatticeState(0, (int(inaccessible[0]), None, None), (None, -1, -1), True, 0.0), "not accessible"))
    for start, message in cases:
        with pytest.raises(ValueError, match=message):
            planner.plan(1.0, start=start)
    assert len(cases) >= 4


def test_python_engine_from_random_starts_same_cost():
    """The plain Python search (the compiled one's reference) from random-policy starts."""
    model = small_model("b", 20)
    rules = LatticeRules(model, 0.01)
    starts = random_walk_states(rules, np.random.default_rng(23), episodes=10)
    fast, slow = StableRotationPlanner(model), ReferencePlanner(model)
    compared = 0
    for state, goal in starts[:40]:
        a, b = fast.plan(goal, start=state), slow.plan(goal, start=state)
        assert a.found == b.found and (not a.found or math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9))
        compared += 1
    assert compared >= 30


def test_oracle_matches_plan_costs():
    """``cost_to_go`` gives the plans' costs (``inf`` for no plan), memoised, for one goal or one
    per state; a wrong number of goals is an error."""
    model = small_model("b", 20)
    planner = StableRotationPlanner(model)
    starts = random_walk_states(planner.rules, np.random.default_rng(29), episodes=12)[:50]
    states, goals = [s for s, _ in starts], np.array([g for _, g in starts])
    costs = planner.cost_to_go(states, goals)
    want = np.array([planner.plan(float(g), start=s).cost for s, g in starts])
    assert np.array_equal(np.isfinite(costs), np.isfinite(want)) and np.isinf(costs).any()
    np.testing.assert_allclose(costs[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-9)
    queries = planner.oracle_stats["queries"]
    again = planner.cost_to_go(states, goals)
    assert np.array_equal(again, costs) and planner.oracle_stats["queries"] == queries
    assert planner.oracle_stats["hits"] >= len(states)
    np.testing.assert_allclose(planner.cost_to_go(states[:3], 1.0), [planner.plan(1.0, s).cost for s in states[:3]])
    with pytest.raises(ValueError, match="goals"):
        planner.cost_to_go(states[:3], [1.0, 2.0])


@pytest.mark.parametrize("detours", [True, False])
def test_replay_cost_is_the_cost_of_the_replay(model, detours):
    """The oracle's :func:`~planner.plan.replay_cost` (no rule checks) gives the cost of the full
    :func:`~planner.plan.replay`, bit for bit, on the plans of random-walk starts; ``inf`` for
    an attach that has no path around the other fingers; a rotation toward the goal before the
    last action goes through the replay."""
    planner = StableRotationPlanner(model, detours=detours)
    rules = planner.rules
    starts = random_walk_states(rules, np.random.default_rng(31), episodes=14)[:50]
    compared = 0
    for state, goal in starts:
        plan = planner.plan(goal, start=state)
        if plan.found:
            cost = replay_cost(rules, state, plan.actions, goal)
            assert cost == replay(rules, state, plan.actions, goal)[1] == plan.cost
            compared += 1
    assert compared >= 30
    if detours:  # attaches the tabulated paths allow and the other fingers block
        rng, n, blocked = np.random.default_rng(5), rules.n_samples, 0
        while blocked < 5:
            resting = bool(rng.integers(2))
            contacts = (None, *(int(j) for j in rng.choice(n, 2, replace=False)))
            state = LatticeState(0, contacts, (int(rng.integers(-1, n)), None, None), resting, 0.0)
            for j in np.flatnonzero(rules._tabulated_attach_mask(state, 0) & ~rules.attach_mask(state, 0))[:1]:
                a = attach_action(0, int(j), n)
                assert replay_cost(rules, state, [a], 0.5) == replay(rules, state, [a], 0.5)[1] == math.inf
                blocked += 1
    held = next(s for s, _ in starts if not s.resting)
    actions = [ROTATE_TO_GOAL, ROTATE_TO_GOAL]
    assert replay_cost(rules, held, actions, 0.5) == replay(rules, held, actions, 0.5)[1]


@pytest.mark.parametrize("detours", [True, False])
def test_replay_cost_where_the_closing_rotation_stops_at_the_last_step(detours):
    """A goal a rounding error past the last step a grasp rolls to counts as reached there: the
    closing rotation stops at that step, and :func:`~planner.plan.replay_cost` charges the
    rotation to it, as the replay does (it once charged the rotation to the goal)."""
    planner = StableRotationPlanner(small_model("b", 20), detours=detours)
    rules = planner.rules
    starts = random_walk_states(rules, np.random.default_rng(31), episodes=14)[:50]
    ends = 0
    for (state, _), direction in itertools.product(starts, (1, -1)):
        if state.resting or state.n_contacts < 2 or not rules.can_roll(state, direction):
            continue
        end = state
        while rules.can_roll(end, direction):
            end = rules._rolled(end, direction)
        goal = float(np.nextafter(end.k * rules.dtheta, direction * math.inf))
        plan = planner.plan(goal, start=state)
        if plan.found and plan.actions[-1] == ROTATE_TO_GOAL:
            assert replay_cost(rules, state, plan.actions, goal) == plan.cost
            # the oracle sums the same costs with detours; without, it reads the kernel's sum
            assert planner.cost_to_go([state], goal)[0] == pytest.approx(plan.cost, rel=0 if detours else 1e-12)
            ends += 1
    assert ends


def test_a_start_within_a_rounding_error_of_the_lattice_is_taken_on_it():
    """A held start whose θ lies within 1e-9 of ``k·dθ`` plans from ``k·dθ``: the same plan and
    cost as from the lattice state, and the oracle's cost (it once raised "replayed cost …
    differs from the searched cost")."""
    planner = StableRotationPlanner(small_model("b", 20))
    rules = planner.rules
    starts = [(s, g) for s, g in random_walk_states(rules, np.random.default_rng(7), episodes=20) if not s.resting]
    compared = 0
    for state, goal in starts[:25]:
        near = replace(state, theta=state.theta + 7e-10)
        plan, want = planner.plan(goal, start=near), planner.plan(goal, start=state)
        assert plan.found == want.found and plan.cost == want.cost and plan.actions == want.actions
        assert planner.cost_to_go([near], goal)[0] == want.cost
        if plan.found:
            assert plan.states[0].theta == state.theta
            compared += 1
    assert compared >= 5


@pytest.mark.parametrize("tight", [False, True])
def test_lift_select_kernel_matches_seed_orders(model, tight):
    """:func:`lift_select` (one pass, the least bounds; rows and runs of rows passed over by a
    lower bound of their bound) against :func:`seed_orders` (all lift states sorted by bound)
    and the closed-form costs; with ``tight``, the search's own test of which chains hold a goal
    inside the cell (``seed_orders`` reads it with each position one less and length two less)."""
    from planner import _search_kernels as kernels
    from planner.held import lift_gait_row, lift_groups

    planner = StableRotationPlanner(model)
    graph, gait, rules = planner.graph, planner.gait, planner.rules
    rng = np.random.default_rng(2)
    compared = raised = 0
    for d in (-5, -1, 0, 2, 7):
        lifts = RestingLifts(rules, graph, resting_root(rules, random_resting_start(rules, rng)), exact_only=False)
        full = lifts.full_table(graph)
        values, by_slot, group_extra = lift_gait_row(graph, gait, d)
        groups = lift_groups(graph)
        pair_node = np.where(full["tri"], 0, full["node"])
        table = kernels.seed_table_values(gait.tri, gait.pair_seed, full["tri"], np.where(full["tri"], full["node"], 0),
                                          pair_node, full["slot"], full["pos"], d, 1, gait.offset_lo)
        cut = int(tight)
        _, idx, bound = kernels.seed_orders(table, full["g"], full["out"], full["pos"] - cut,
                                            full["length"] - 2 * cut, d)
        idx, bound, up = _refined_orders(full, idx, bound, gait, graph, d, tight)
        raised += up
        for take in (1, 10, 64, len(full["g"])):
            rows, g, lower, park, nxt = kernels.lift_select(
                lifts.lifts["tri3"], lifts.lifts["pair2"], lifts.rows, lifts.contact, lifts.clear,
                rules.attach_cost_resting,
                rules.detach_cost, values, by_slot, lifts.lifts["node"], lifts.lifts["pos"], lifts.lifts["length"],
                graph.pair_out_cost, rules.n_samples, d, take, tight, groups["start"], groups["s0"], groups["s1"],
                groups["s2_min"], group_extra, False, rules.tables.accessible, rules.detach_clear_resting,
                *_gait_args(gait, graph))
            assert rows.tolist() == idx[:take].tolist()
            np.testing.assert_array_equal(lower, bound[:take])
            np.testing.assert_array_equal(g, full["g"][rows])
            np.testing.assert_array_equal(park, full["park"][rows])
            assert nxt == (bound[take] if take < len(bound) else math.inf)
            compared += len(rows)
    assert compared > 0 and raised > 0  # some 2-finger rows read more than the least over parks


def _gait_args(gait, graph) -> tuple:
    """:func:`planner._search_kernels.lift_select`'s graph and gait-table arguments."""
    from planner.held import lookahead_memo

    return graph.kernel_arrays, gait.kernel_table, lookahead_memo(graph, gait)


def _pair_part(gait, graph, part: float, node: int, park: int, pos: int, d: int) -> float:
    """Plain twin of :func:`planner._search_kernels.lift_pair_part`: the larger of ``part`` and
    the gait-table row's value of (chain ``node``, park row ``park``, the run entered at
    ``pos``), or where the table has none the least attach cost plus 3-finger value over the
    chain's attach edges."""
    row = gait.pair_row(node, park, pos)
    col = d + pos - int(gait.offset_lo)
    if row >= 0:
        exact = float(gait.pair[row, col]) if 0 <= col < gait.pair.shape[1] else 0.0
    else:
        gr = graph.kernel_arrays
        exact = math.inf
        for e in range(int(gr.a_start[node]), int(gr.a_start[node + 1])):
            i = col - (int(gr.a_q[e]) - int(gr.a_pos[e]))
            if 0 <= i < gait.tri.shape[1]:
                c = float(graph.rules.attach_cost_held[park, gr.a_sample[e]])
                exact = min(exact, c + float(gait.tri[gr.a_chain[e], i]))
    return max(part, exact)


def _refined_orders(full, idx, bound, gait, graph, d, tight=False) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`seed_orders`' order and bounds with the 2-finger rows parked behind a sample read
    as :func:`_pair_part` reads them (what :func:`lift_select` does), and how many it raised."""
    l = graph.rules.n_samples
    before = bound
    bound = bound.copy()
    for k, r in enumerate(idx.tolist()):
        if full["tri"][r] or full["park"][r] >= l:
            continue
        pos, length = int(full["pos"][r]), int(full["length"][r])
        if -pos - 1 + tight <= d <= length - 1 - pos - tight:
            continue
        slot_value = float(gait.pair_seed[full["node"][r], 3, d + pos - int(gait.offset_lo)]) \
            if 0 <= d + pos - int(gait.offset_lo) < gait.pair_seed.shape[2] else 0.0
        part = max(slot_value, float(full["out"][r]))
        bound[k] = full["g"][r] + _pair_part(gait, graph, part, int(full["node"][r]), int(full["park"][r]), pos, d)
    raised = int(np.sum(bound > before))
    keep = np.isfinite(bound)
    idx, bound = idx[keep], bound[keep]
    order = np.lexsort((idx, bound))
    return idx[order], bound[order], raised


def _repark_bounds(lifts: RestingLifts, graph, gait, by_slot: np.ndarray, d: int,
                   tight: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy twin of :func:`planner._search_kernels.lift_select`'s re-parked lift states:
    per row ``n3 + 3·n2 + p·l + s`` its cost (the two other fingers' straight moves to grasp
    ``p``, the free finger's straight move to ``s`` and its back-off) and its ``f`` bound (the
    gait table's row of park ``s`` where it has one, :meth:`GaitHeuristic.pair_row`; at least
    slot 3 of ``by_slot`` and the one-edge bound)."""
    rules = lifts.rules
    rows, contact, clear = lifts.rows, lifts.contact, lifts.clear
    rest, c, l = rules.attach_cost_resting, rules.detach_cost, rules.n_samples
    to = rest[rows] + np.where(contact, c, 0.0)[:, None]
    for f in range(3):
        if contact[f]:
            if not clear[f]:
                to[f] = np.inf
            to[f, rows[f]] = 0.0
    ok = rules.tables.accessible & rules.detach_clear_resting
    reach = np.where(ok[None], to + c, np.inf)
    for f in range(3):
        if contact[f]:
            reach[f, rows[f]] = np.inf
    pair = lifts.lifts["pair2"]
    g = np.full((len(pair), l), np.inf)
    for f in range(3):
        a, b = (x for x in range(3) if x != f)
        others = np.minimum(to[a, pair[:, 0]] + to[b, pair[:, 1]], to[b, pair[:, 0]] + to[a, pair[:, 1]])
        g = np.minimum(g, others[:, None] + reach[f][None])
    n3 = len(lifts.lifts["tri3"])
    first = n3 + 3 * np.arange(len(pair))
    pos, length, node = lifts.lifts["pos"][first], lifts.lifts["length"][first], lifts.lifts["node"][first]
    covered = (-pos - 1 + tight <= d) & (d <= length - 1 - pos - tight)
    t = by_slot[3, 3 * np.arange(len(pair))].astype(np.float64)
    part = np.maximum(t[:, None], graph.pair_out_cost[node][:, :l])
    for p, s in zip(*np.nonzero(np.isfinite(g) & ~covered[:, None]), strict=True):
        part[p, s] = _pair_part(gait, graph, float(part[p, s]), int(node[p]), int(s), int(pos[p]), d)
    bound = g + np.where(covered[:, None], 0.0, part)
    return g.ravel(), bound.ravel()


@pytest.mark.parametrize("tight", [False, True])
def test_lift_select_reparks_match_their_numpy_twin(model, tight):
    """With the re-parked lift states (a free finger parked again behind a sample, the resting
    phase's lower bounds from a start where fingers can meet), :func:`lift_select` chooses the
    least bounds over the closed form's rows and the re-parked ones, as a plain numpy
    enumeration of both sorts them; :meth:`RestingLifts.key_of` and :meth:`grasp_row` name them."""
    from planner import _search_kernels as kernels
    from planner.held import lift_gait_row, lift_groups

    planner = StableRotationPlanner(model)
    graph, gait, rules = planner.graph, planner.gait, planner.rules
    rng = np.random.default_rng(5)
    chosen_reparks = 0
    for d in (-4, 0, 3):
        lifts = RestingLifts(rules, graph, resting_root(rules, random_resting_start(rules, rng)), exact_only=False,
                             reparks=True)
        full = lifts.full_table(graph)
        values, by_slot, group_extra = lift_gait_row(graph, gait, d)
        groups = lift_groups(graph)
        table = kernels.seed_table_values(gait.tri, gait.pair_seed, full["tri"], np.where(full["tri"], full["node"], 0),
                                          np.where(full["tri"], 0, full["node"]), full["slot"], full["pos"], d, 1,
                                          gait.offset_lo)
        cut = int(tight)
        _, idx, bound = kernels.seed_orders(table, full["g"], full["out"], full["pos"] - cut,
                                            full["length"] - 2 * cut, d)
        idx, bound, _ = _refined_orders(full, idx, bound, gait, graph, d, tight)
        g_re, b_re = _repark_bounds(lifts, graph, gait, by_slot, d, tight)
        keep = np.isfinite(b_re)
        all_rows = np.concatenate([idx, lifts.repark_base + np.flatnonzero(keep)])
        all_bounds = np.concatenate([bound, b_re[keep]])
        order = np.lexsort((all_rows, all_bounds))
        all_rows, all_bounds = all_rows[order], all_bounds[order]
        g_of = dict(zip(idx.tolist(), full["g"][idx].tolist(), strict=True))
        g_of.update(zip((lifts.repark_base + np.flatnonzero(keep)).tolist(), g_re[keep].tolist(), strict=True))
        for take in (1, 16, 200):
            rows, g, lower, park, nxt = kernels.lift_select(
                lifts.lifts["tri3"], lifts.lifts["pair2"], lifts.rows, lifts.contact, lifts.clear,
                rules.attach_cost_resting, rules.detach_cost, values, by_slot, lifts.lifts["node"],
                lifts.lifts["pos"], lifts.lifts["length"], graph.pair_out_cost, rules.n_samples, d, take, tight,
                groups["start"], groups["s0"], groups["s1"], groups["s2_min"], group_extra, True,
                rules.tables.accessible, rules.detach_clear_resting, *_gait_args(gait, graph))
            assert rows.tolist() == all_rows[:take].tolist()
            np.testing.assert_array_equal(lower, all_bounds[:take])
            np.testing.assert_array_equal(g, [g_of[r] for r in rows.tolist()])
            assert nxt == (all_bounds[take] if take < len(all_bounds) else math.inf)
            for r, pk, grasp in zip(rows.tolist(), park.tolist(), lifts.grasp_row(rows).tolist(), strict=True):
                key = lifts.key_of(r)
                if r >= lifts.repark_base:
                    chosen_reparks += 1
                    assert pk == key[1][0] and len(key[0]) == 2
                    assert key[0] == lifts.key_of(grasp)[0]
                else:
                    assert pk == full["park"][r] and grasp == r
    assert chosen_reparks > 0


def test_lift_groups_are_runs_of_one_first_pair(model):
    """:func:`planner.held.lift_groups` splits the 3-finger lift states into maximal runs of one
    ``(s0, s1)``, each with its least third sample, covering every row once."""
    from planner.held import lift_groups
    from planner.resting import lift_grasps

    graph = StableRotationPlanner(model).graph
    tri3 = lift_grasps(graph)["tri3"]
    groups = lift_groups(graph)
    start = groups["start"]
    assert start[0] == 0 and start[-1] == len(tri3) and np.all(np.diff(start) > 0)
    for k in range(len(start) - 1):
        run = tri3[start[k]:start[k + 1]]
        assert np.all(run[:, 0] == groups["s0"][k]) and np.all(run[:, 1] == groups["s1"][k])
        assert run[:, 2].min() == groups["s2_min"][k]
        if k:
            assert tuple(tri3[start[k] - 1, :2]) != tuple(run[0, :2])
    assert len(start) - 1 > 0


@pytest.mark.parametrize("detours", [True, False])
def test_oracle_from_the_rest_start_matches_plans(model, detours):
    """From the rest start the oracle gives the plans' costs, to rounding, for goals of either
    sign and several turns: through the closed-form resting phase with the part-only paths
    (the plans keep the rest start's Dijkstra tree), through the search over its lower bounds
    with the paths around the other fingers."""
    planner = StableRotationPlanner(model, detours=detours)
    rest = planner.rules.initial_state()
    goals = [0.7, -1.9, 3.3, -2 * np.pi - 0.4, 4 * np.pi + 0.2]
    costs = planner.cost_to_go([rest] * len(goals), goals)
    want = np.array([planner.plan(g).cost for g in goals])
    assert np.array_equal(np.isfinite(costs), np.isfinite(want))
    found = np.isfinite(want)
    np.testing.assert_allclose(costs[found], want[found], rtol=1e-12)
    assert found.sum() >= 3
    closed_form = planner.graph.resting_is_simple(resting_root(planner.rules, rest)) and not detours
    assert closed_form == (planner._rest_lifts is not None)


def test_a_resting_start_without_a_plan_is_settled_in_one_search(models):
    """From resting starts of c without a plan (goals inside their lattice cell), the lift
    states whose chains cannot reach the goal are left out of the selection: the bounded
    search's "no plan" comes from one run of the held search, where it took three or four (each
    asking for 8× more lift states, ~5–11 ms). (The costs, no-plan verdicts included, are
    compared with plain Dijkstra and the planner without the gait table in the tests above.)"""
    planner = StableRotationPlanner(models["c"])
    starts = [(s, g) for s, g in random_walk_states(planner.rules, np.random.default_rng(3), episodes=50)[:200]
              if s.resting]
    verdicts = 0
    for state, goal in starts:
        plan = planner.plan(goal, start=state)
        if not plan.found and plan.stats.get("bounded_search") == "no plan":
            assert plan.stats["kernel_runs"] == 1
            verdicts += 1
    assert verdicts >= 10


def test_bounded_search_hands_far_off_starts_to_the_resting_tree(models):
    """On the L, from all three fingers resting on 50, 71 and 90 (and from the first of them
    parked behind 50), the straight moves of lift state after lift state have no legal order
    with the fingers as obstacles: past 24 of them the bounded search hands the query to the
    resting tree (it once searched one lift state after another until its budget ran out). Same
    costs as the planner without the gait table (the resting phase state by state, Dijkstra),
    in plan() and in the oracle."""
    model = models["a"]
    planner = StableRotationPlanner(model)
    reference = StableRotationPlanner(model, heuristic=False, time_budget=120)
    goal = -1.947
    starts = [LatticeState(0, (50, 71, 90), (None, None, None), True, 0.0),
              LatticeState(0, (None, 71, 90), (50, None, None), True, 0.0)]
    for start in starts:
        plan = planner.plan(goal, start=start)
        assert plan.found and plan.stats["bounded_search"].startswith(f"over {_MAX_RESTING_PATHS} lift states")
        assert plan.stats["resting_paths"] == _MAX_RESTING_PATHS
        want = reference.plan(goal, start=start)
        assert plan.cost == pytest.approx(want.cost, rel=1e-9)
        assert planner.cost_to_go([start], goal)[0] == pytest.approx(want.cost, rel=1e-9)
    for other in (-1.5, 2.2):  # the start's lift states searched for the first goal are kept; the cap is per query
        plan = planner.plan(other, start=starts[0])
        assert plan.cost == pytest.approx(reference.plan(other, start=starts[0]).cost, rel=1e-9)
        assert plan.stats.get("resting_paths", 0) <= _MAX_RESTING_PATHS


def test_bounded_search_answers_a_start_past_16_lift_states(models):
    """A random-walk start of a (the first finger parked behind sample 133, the others resting on
    67 and 84) whose bounded search finds a legal order at its 17th lift state searched with the
    obstacles: it answers there, at the cost of the planner without the gait table, where a cap
    of 16 handed it to a resting tree of some 23,000 states."""
    model = models["a"]
    start = LatticeState(0, (None, 67, 84), (133, None, None), True, 0.0)
    goal = 2.3319360529022024
    planner = StableRotationPlanner(model)
    planner.rules.priced.clear()  # the lift states it visits as from a new process, whatever ran before
    planner.rules.detours.clear()
    plan = planner.plan(goal, start=start)
    assert plan.found and plan.stats["bounded_search"] == "optimal"
    assert 16 < plan.stats["resting_paths"] <= _MAX_RESTING_PATHS
    want = StableRotationPlanner(model, heuristic=False, time_budget=120).plan(goal, start=start)
    assert plan.cost == pytest.approx(want.cost, rel=1e-9)


def test_expert_mix_starts_follow_the_planner_and_the_seed(models):
    """The learner's stand-in of the mid-episode starts: with no random actions every step is
    the first action of the planner's plan from the state before it; the same seed gives the
    same states; a share outside [0, 1] and an unknown policy are refused, also on the command
    line."""
    import gc

    from agents.cli import main
    from planner.bench import expert_mix_starts, midepisode_row

    planner = StableRotationPlanner(models["b"])
    rules = planner.rules
    starts = expert_mix_starts(planner, np.random.default_rng(3), episodes=1, epsilon=0.0)
    assert len(starts) >= 3  # one episode of the plan's steps, up to the last before the goal
    state = rules.initial_state()
    for got, goal in starts:
        want, _ = rules.apply(state, int(planner.plan(goal, start=state).actions[0]), goal)
        assert want == got
        state = got
    mixed = [expert_mix_starts(planner, np.random.default_rng(4), episodes=3, epsilon=0.5) for _ in range(2)]
    assert mixed[0] == mixed[1]
    assert expert_mix_starts(planner, np.random.default_rng(4), episodes=3, epsilon=0.5, max_states=5) == mixed[0][:5]
    # a heap frozen already is left frozen (and the row says it did not freeze it)
    gc.freeze()
    try:
        row = midepisode_row(planner, "b", 4, policy="random")
        assert row["gc_frozen"] is False and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    for bad in (-0.1, 1.5, math.nan, True):
        with pytest.raises(ValueError, match=r"epsilon must be a share in \[0, 1\]"):
            expert_mix_starts(planner, np.random.default_rng(0), episodes=1, epsilon=bad)
    with pytest.raises(ValueError, match="policy must be one of"):
        midepisode_row(planner, "b", 4, policy="learner")
    with pytest.raises(SystemExit) as exc:
        main(["bench", "planners", "--realtime-only", "--expert-epsilon", "1.5"])
    assert exc.value.code == 2


def test_bench_planners_runs_the_rules_it_is_given(tmp_path):
    """`bench planners --no-detours` runs every section with the part-only paths and says so;
    the default runs the paths around the other fingers; the mid-episode starts follow
    `--start-seed` (another seed, other starts), come from both start policies, and are timed
    with the heap frozen (`--no-gc-freeze`: not), thawed after."""
    import json

    from agents.cli import main
    from planner.bench import time_row

    common = ["bench", "planners", "--realtime-only", "--objects", "b", "--starts", "12", "--turns",
              "--oracle-starts", "12", "--reward-steps", "0"]
    reports = {}
    for name, extra in (("default", []), ("part", ["--no-detours"]), ("seed", ["--start-seed", "5", "--no-gc-freeze"])):
        assert main([*common, *extra, "--out", str(tmp_path / name)]) == 0
        reports[name] = (json.loads((tmp_path / name / "planners.json").read_text()),
                         (tmp_path / name / "planners.md").read_text())
    assert reports["default"][0]["detours"] is True and "2r from the other fingers" in reports["default"][1]
    assert reports["part"][0]["detours"] is False and "around the part alone" in reports["part"][1]
    rows = {name: r[0]["midepisode"][0] for name, r in reports.items()}
    assert rows["default"]["seed"] == 0 and rows["seed"]["seed"] == 5 and "seed 5;" in reports["seed"][1]
    assert rows["default"]["starts"] == rows["part"]["starts"] == 12
    # both start policies by default, the learner's stand-in with its share of random actions
    assert [r["policy"] for r in reports["default"][0]["midepisode"]] == ["random", "expert"]
    expert = reports["default"][0]["midepisode"][1]
    assert expert["epsilon"] == 0.25 and expert["starts"] == 12 and "| b | expert 0.25 | 12 |" in reports["default"][1]
    # timed with the heap frozen by default, and thawed after each row
    import gc

    assert rows["default"]["gc_frozen"] is True and "`gc.freeze()` after prepare" in reports["default"][1]
    assert rows["seed"]["gc_frozen"] is False and "the cyclic collector as it is" in reports["seed"][1]
    assert gc.get_freeze_count() == 0
    planners: dict = {}
    for detours in (True, False):
        row = time_row("b", 229.0, 1, w_rot=0.01, baseline_goals=0, baseline_budget=1.0, rotation_budget=5.0,
                       planners=planners, detours=detours)
        rotation, grasp = planners[f"b:detours={detours}"]
        assert rotation.rules.finger_detours is detours and grasp.rules.finger_detours is detours
        assert row["median_cost"] == pytest.approx(645.49, abs=0.01)  # b's plan keeps clear of the fingers


def test_prepare_binds_the_kernels_only_some_queries_call(models):
    """``prepare`` binds the kernels that price attaches around the other fingers and those of
    the search of a lift state's resting moves with the obstacles (numba loads each on its
    first call in a process, 3–25 ms, which fell to the first query that needed one), and
    prices nothing doing it; rules without detours bind none of the pricing kernels."""
    from micromanip_env import _kernels

    def bound() -> set[str]:
        return {kernel.__name__ for kernel, _ in _kernels._ENTRIES}

    pricing = {"price_attach", "attach_possible", "price_many", "attach_possible_many"}
    resting_path = {"path_h", "path_advance", "frontier"}
    _kernels._ENTRIES.clear()
    LatticeRules(models["b"], detours=False).load_pricing_kernels()
    assert not bound() & pricing
    planner = StableRotationPlanner(models["b"], time_budget=60.0)
    before = dict(planner.rules.priced)
    planner.rules.load_pricing_kernels()
    assert pricing <= bound()
    assert dict(planner.rules.priced) == before
    _kernels._ENTRIES.clear()
    planner.prepare()  # no goal planned: the binding alone
    assert pricing | resting_path <= bound()
    assert dict(planner.rules.priced) == before
    _kernels._ENTRIES.clear()
    StableRotationPlanner(models["b"], heuristic=False).prepare()  # no query of it runs that path
    assert not bound() & resting_path
