"""Attach paths around the other fingers (``detours=True``): the block table of the tabulated
paths against its numpy twin and against the paths with a finger present, the pricing kernel
against the public path call, and the planners that price attaches lazily against plain
Dijkstra and the stable-grasp baseline, on the built-ins and on random polygons."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from reference_search import ReferencePlanner

from micromanip_env import _path_kernels
from micromanip_env.finger_paths import path_clearance_to_fingers
from micromanip_env.lattice import LatticeRules, decode_action
from planner import StableGraspPlanner, StableRotationPlanner
from planner.bench import random_walk_starts

from strategies import random_planar_object, small_model

W_ROTS = (0.0, 0.01)


def _blocks_twin(rules: LatticeRules, resting: bool) -> np.ndarray:
    """numpy twin of :func:`micromanip_env._path_kernels.path_blocks`: per start, Dijkstra over
    the visibility graph (ties to the lower node, as the kernel), each end's path walked back,
    the places within ``2r`` of its segments, as a bool ``(starts, ends, places)`` array."""
    paths = rules.paths
    nodes, weights = paths.nodes, paths._weights[resting]
    radius, floor, edges = paths.radius, paths.floor, paths.edges
    starts, ends, places = rules.park_points, rules.model.centres, rules.places
    limit = 2 * radius - _path_kernels.TOL

    def to_nodes(x: float, y: float) -> np.ndarray:
        return _path_kernels._point_to_nodes(edges, nodes, radius, floor, resting, x, y)

    def near(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = b - a
        t = np.clip(((places - a) @ d) / max(float(d @ d), 1e-300), 0.0, 1.0)
        return np.linalg.norm(a + t[:, None] * d - places, axis=1) < limit

    to_end = np.array([to_nodes(x, y) for x, y in ends])
    out = np.zeros((len(starts), len(ends), len(places)), dtype=bool)
    n = len(nodes)
    for i, (ax, ay) in enumerate(starts):
        dist, pred, done = to_nodes(ax, ay).copy(), np.full(n, -1), np.zeros(n, dtype=bool)
        for _ in range(n):
            open_ = np.where(done, np.inf, dist)
            u = int(np.argmin(open_))
            if not np.isfinite(open_[u]):
                break
            done[u] = True
            better = ~done & (dist[u] + weights[u] < dist)
            dist[better] = dist[u] + weights[u][better]
            pred[better] = u
        if not _path_kernels.point_free(edges, radius, floor, resting, ax, ay):
            continue
        for j, (bx, by) in enumerate(ends):
            if _path_kernels.segment_free(edges, radius, floor, resting, ax, ay, bx, by):
                out[i, j] = near(np.array([ax, ay]), np.array([bx, by]))
                continue
            total = dist + to_end[j]
            u = int(np.argmin(total))
            if not np.isfinite(total[u]):
                continue
            point = np.array([bx, by])
            while True:
                prev = nodes[u] if u >= 0 else np.array([ax, ay])
                out[i, j] |= near(prev, point)
                if u < 0:
                    break
                point, u = prev, int(pred[u])
    return out


def _bits(blocks: np.ndarray, n_places: int) -> np.ndarray:
    """The bool ``(starts, ends, places)`` array of a packed block table."""
    q = np.arange(n_places)
    return ((blocks[..., q >> 6] >> (q & 63).astype(np.uint64)) & np.uint64(1)).astype(bool)


@pytest.mark.parametrize("name", ["b", "square120"])
def test_block_table_matches_its_numpy_twin(models, name):
    rules = LatticeRules(models[name], detours=True)
    for resting in (False, True):
        got = _bits(rules.blocks(resting), len(rules.places))
        want = _blocks_twin(rules, resting)
        assert np.array_equal(got, want)
        assert got.any() and not got.all()


@seed(5)
@settings(max_examples=6)
@given(data=st.data())
def test_block_table_and_runs_twins_random_polygons(data):
    """The block table and the places' obstacle runs against their twins on random polygons."""
    model = small_model(random_planar_object(np.random.default_rng(data.draw(st.integers(0, 2**31 - 1)))), 16)
    rules = LatticeRules(model, detours=True)
    rng = np.random.default_rng(3)
    for resting in (False, True):
        assert np.array_equal(_bits(rules.blocks(resting), len(rules.places)), _blocks_twin(rules, resting))
        places = _runs_checked(rules, resting, rng, others=20)
        assert np.array_equal(rules.detour_model(resting).runs[places], _runs_twin(rules, resting, places))


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_a_finger_the_table_does_not_flag_leaves_the_path_as_it_is(models, name):
    """Where a place's bit is clear, the shortest path with a finger there is the tabulated one;
    where it is set, that finger's disc meets the tabulated path (the path around it is no
    shorter)."""
    rules = LatticeRules(models[name], detours=True)
    rng = np.random.default_rng(len(name))
    clear = flagged = 0
    for resting in (False, True):
        table = rules.attach_cost_resting if resting else rules.attach_cost_held
        bits = _bits(rules.blocks(resting), len(rules.places))
        rows, samples = np.nonzero(np.isfinite(table))
        for k in rng.choice(len(rows), 60, replace=False):
            row, j = int(rows[k]), int(samples[k])
            q = int(rng.integers(len(rules.places)))
            length = rules.paths.path(rules.park_points[row], rules.model.centres[j], resting, rules.places[[q]])[1]
            if bits[row, j, q]:
                flagged += 1
                assert length >= table[row, j] * (1 - 1e-9) - 1e-9
            else:
                clear += 1
                assert math.isclose(length, table[row, j], rel_tol=1e-9, abs_tol=1e-7), (row, j, q)
    assert clear > 20 and flagged > 10


@pytest.mark.parametrize("name", ["a", "c"])
def test_priced_attaches_are_the_paths_around_the_other_fingers(models, name):
    """The pricing kernel (what the searches call) against :meth:`FingerPaths.path` with the
    two other fingers: the same length (never below the tabulated one), kept once per key."""
    rules = LatticeRules(models[name], detours=True)
    rng = np.random.default_rng(3)
    l, checked = rules.n_samples, 0
    while checked < 25:
        resting = bool(rng.integers(2))
        row, j = int(rng.integers(len(rules.park_points))), int(rng.integers(l))
        a, b = (int(x) for x in rng.choice(len(rules.places), 2, replace=False))
        base = (rules.attach_cost_resting if resting else rules.attach_cost_held)[row, j]
        if not (math.isfinite(base) and rules.attach_blocked(resting, row, j, a, b)):
            continue
        cost = rules.exact_attach_cost(resting, row, j, a, b)
        path, length = rules.paths.path(rules.park_points[row], rules.model.centres[j], resting,
                                        rules.places[[min(a, b), max(a, b)]])
        assert cost == max(base, length)
        assert rules.exact_attach_cost(resting, row, j, b, a) == cost  # one key, either order
        key = rules.detour_key(resting, row, j, a, b)
        assert rules.priced[key] == cost and (key in rules.detours) == (cost > base)
        if math.isfinite(length):
            assert path_clearance_to_fingers(path, rules.places[[a, b]]) >= 2 * rules.paths.radius - 1e-6
        checked += 1


def _runs_twin(rules: LatticeRules, resting: bool, places: np.ndarray, per_side: int = 120) -> np.ndarray:
    """numpy/shapely twin of :func:`micromanip_env._path_kernels.place_runs` for the rows
    ``places`` of :attr:`LatticeRules.places`: each place's polygon boundary sampled densely,
    each sample kept where shapely puts it ``≥ r`` from the part (outside it) and, resting,
    ``≥ r`` above the floor; the cyclic runs of kept samples."""
    import shapely
    from shapely.geometry import Polygon

    paths = rules.paths
    r, floor = paths.radius, paths.floor
    part = Polygon(rules.model.obj.vertices)
    sides = max(3, math.ceil(2 * math.pi / paths.finger_step - 1e-9))
    half = math.pi / sides
    far = 2 * r / math.cos(half)
    corners = np.array([[math.cos((2 * i + 1) * half), math.sin((2 * i + 1) * half)] for i in range(sides + 1)])
    t = (np.arange(per_side) + 0.5) / per_side
    unit = (corners[:-1, None] * (1 - t)[None, :, None] + corners[1:, None] * t[None, :, None]).reshape(-1, 2)
    out = np.empty(len(places), dtype=np.int64)
    tol = _path_kernels.TOL
    for i, centre in enumerate(rules.places[places]):
        pts = centre + far * unit
        free = (shapely.distance(part.exterior, shapely.points(pts)) >= r - tol) & ~shapely.contains_xy(
            part, pts[:, 0], pts[:, 1])
        if resting:
            free &= pts[:, 1] >= floor + r - tol
        if free.all() or not free.any():
            out[i] = int(free.all())
        else:
            out[i] = int(np.count_nonzero(free & ~np.roll(free, 1)))
    return out


def _runs_checked(rules: LatticeRules, resting: bool, rng: np.random.Generator, others: int = 40) -> np.ndarray:
    """The places whose runs the twin checks: every one the kernel finds split or closed, and
    ``others`` drawn from the rest."""
    runs = rules.detour_model(resting).runs
    rest = np.flatnonzero(runs == 1)
    return np.union1d(np.flatnonzero(runs != 1), rng.choice(rest, min(others, len(rest)), replace=False))


@pytest.mark.parametrize("name", ["b", "c"])
def test_obstacle_runs_match_their_twin(models, name):
    """The runs in which each place's finger polygon keeps the part rule, against the dense
    sampling of :func:`_runs_twin`; on the comb some polygons split the free space."""
    rules = LatticeRules(models[name], detours=True)
    rng = np.random.default_rng(2)
    for resting in (False, True):
        places = _runs_checked(rules, resting, rng)
        got = rules.detour_model(resting).runs[places]
        want = _runs_twin(rules, resting, places)
        assert np.array_equal(got, want), places[got != want]
        assert (got == 1).any()
    assert (rules.detour_model(True).runs == 0).any()  # the contacts under the floor line while resting
    if name == "c":
        assert (rules.detour_model(False).runs >= 2).any()


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_attach_possible_agrees_with_pricing(models, name):
    """Whether an attach has a path around the other fingers, told from the geometry where it
    can (:func:`~micromanip_env._path_kernels.attach_possible`), against the pricing kernel run
    on its own memo: the same verdict on every attach whose tabulated path a finger blocks, many
    told without pricing, some without a path."""
    from numba import types
    from numba.typed import Dict

    rules = LatticeRules(models[name], detours=True)
    rng = np.random.default_rng(11)

    def fresh(dm):
        return dm._replace(priced=Dict.empty(key_type=types.int64, value_type=types.float64),
                           detours=Dict.empty(key_type=types.int64, value_type=types.float64))

    told = impossible = checked = 0
    for resting in (False, True):
        told_dm, priced_dm = fresh(rules.detour_model(resting)), fresh(rules.detour_model(resting))
        bits = _bits(told_dm.blocks, len(rules.places))
        rows, samples = np.nonzero(np.isfinite(told_dm.table))
        for k in rng.choice(len(rows), 1500, replace=False):
            row, j = int(rows[k]), int(samples[k])
            flagged = np.flatnonzero(bits[row, j])
            if not len(flagged):
                continue
            a = int(rng.choice(flagged))
            b = int(rng.choice(flagged) if rng.random() < 0.3 else rng.integers(len(rules.places)))
            if a == b:
                continue
            before = len(told_dm.priced)
            possible = _path_kernels.attach_possible(told_dm, row, j, a, b)
            told += len(told_dm.priced) == before
            exact = _path_kernels.price_attach(priced_dm, row, j, a, b)
            assert possible == math.isfinite(exact), (resting, row, j, a, b)
            impossible += not possible
            checked += 1
    assert checked > 500 and told > 100 and impossible > 0


def test_detours_is_a_bool():
    with pytest.raises(TypeError, match="detours must be True or False"):
        LatticeRules(small_model("b", 20), detours="yes")  # type: ignore[arg-type]


def _compare(model, w_rot: float, episodes: int, count: int, baseline: bool = False,
             seed: int | None = None) -> tuple[int, int]:
    """Random-policy starts: the planner with lazy pricing, its plain Python twin, plain
    Dijkstra (and the baseline) with detours agree; returns how many costs the detours
    changed and how many starts had a plan."""
    rules = LatticeRules(model, w_rot, detours=False)
    rng = np.random.default_rng(model.n_samples + int(100 * w_rot) if seed is None else seed)
    starts = random_walk_starts(rules, rng, episodes=episodes)[:count]
    budget = {"time_budget": 3600.0}  # exactness is tested, not speed (a first call compiles)
    fast = StableRotationPlanner(model, w_rot=w_rot, detours=True, **budget)
    twin = ReferencePlanner(model, w_rot=w_rot, detours=True, **budget)
    ref = StableRotationPlanner(model, w_rot=w_rot, heuristic=False, detours=True, **budget)
    others = [twin, ref] + ([StableGraspPlanner(model, w_rot=w_rot, detours=True, **budget)] if baseline else [])
    plain = StableRotationPlanner(model, w_rot=w_rot, detours=False)
    changed = found = 0
    for state, goal in starts:
        a = fast.plan(goal, start=state)
        for other in others:
            b = other.plan(goal, start=state)
            assert a.found == b.found, (state, goal, type(other).__name__, a.reason, b.reason)
            if a.found:
                assert math.isclose(a.cost, b.cost, rel_tol=1e-9, abs_tol=1e-9), (state, goal, type(other).__name__)
        p = plain.plan(goal, start=state)
        if a.found:
            found += 1
            assert p.found and a.cost >= p.cost * (1 - 1e-12)
            _check_plan_paths(fast.rules, a)
        changed += a.found != p.found or (a.found and not math.isclose(a.cost, p.cost, rel_tol=1e-9))
    return changed, found


def _check_plan_paths(rules: LatticeRules, plan) -> None:
    """Every attach of the plan travels a path ``2r`` clear of the other two fingers, as long
    as the cost charged for it."""
    l = rules.n_samples
    for before, action, after in zip(plan.states, plan.actions, plan.states[1:], strict=False):
        info = decode_action(action, l)
        if info.kind != "attach":
            continue
        path = rules.attach_path(before, info.finger, info.sample)
        others = rules.finger_positions(before)[[f for f in range(3) if f != info.finger]]
        assert path_clearance_to_fingers(path, others) >= 2 * rules.paths.radius - 1e-6
        charged = rules.attach_cost(before, info.finger, info.sample)
        assert math.isclose(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()), charged, rel_tol=1e-6)
        assert after.contacts[info.finger] == info.sample


@pytest.mark.parametrize("w_rot", W_ROTS)
def test_detour_planners_agree_with_dijkstra_on_b(models, w_rot):
    changed, found = _compare(models["b"], w_rot, episodes=40, count=70, seed=3)
    assert found > 45 and changed > 0  # the other fingers change some optimal plans


@pytest.mark.parametrize(("name", "samples"), [("a", 24), ("c", 28), ("b", 20)])
def test_detour_planners_agree_with_dijkstra_and_the_baseline(name, samples):
    for w_rot in W_ROTS:
        _compare(small_model(name, samples), w_rot, episodes=12, count=24, baseline=True)


@seed(7)
@settings(max_examples=4)
@given(data=st.data())
def test_detour_planners_agree_on_random_polygons(data):
    model = small_model(random_planar_object(np.random.default_rng(data.draw(st.integers(0, 2**31 - 1)))), 16)
    _compare(model, data.draw(st.sampled_from(W_ROTS)), episodes=6, count=14, baseline=True)


@pytest.mark.parametrize(("name", "samples"), [("b", None), ("c", 28)])
def test_env_with_detours_follows_the_rules(name, samples):
    """``MicroHand-v0`` with ``detours=True``: its masks and step costs along random masked
    episodes are the lattice rules' with the same detours (some attaches cost more)."""
    import gymnasium as gym

    config = {"max_episode_steps": 12} | ({} if samples is None else {"n_samples": samples})
    env = gym.make("MicroHand-v0", object=name, detours=True, config=config)
    base = env.unwrapped
    rules = LatticeRules(base.model, base.config.w_rot, detours=True)
    rng = np.random.default_rng(4)
    _, info = env.reset(seed=4)
    dearer = 0
    for _ in range(600):
        state, goal = base.state, base.theta_goal
        np.testing.assert_array_equal(info["action_mask"], rules.action_mask(state, goal))
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, cost = rules.apply(state, action, goal)
        _, _, terminated, truncated, info = env.step(action)
        assert info["step_cost"] == pytest.approx(cost, rel=1e-12, abs=1e-12)
        info_kind = decode_action(action, rules.n_samples)
        if info_kind.kind == "attach":
            table = rules.attach_cost_resting if state.resting else rules.attach_cost_held
            dearer += cost > table[rules.park_row(info_kind.finger, state.parks[info_kind.finger]), info_kind.sample]
        if terminated or truncated:
            _, info = env.reset()
    assert dearer > 0
    env.close()


def test_vector_env_with_detours_matches_the_single_envs():
    import gymnasium as gym

    from micromanip_env.envs import sample_masked_actions

    kwargs = {"object": "b", "detours": True, "config": {"max_episode_steps": 12}}
    batched = gym.make_vec("MicroHand-v0", num_envs=4, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("MicroHand-v0", num_envs=4, vectorization_mode="sync", **kwargs)
    rng = np.random.default_rng(6)
    _, infos_b = batched.reset(seed=6)
    _, infos_s = sync.reset(seed=6)
    for _ in range(120):
        np.testing.assert_array_equal(infos_b["action_mask"], infos_s["action_mask"])
        actions = sample_masked_actions(infos_b["action_mask"], rng)
        _, rew_b, _, _, infos_b = batched.step(actions)
        _, rew_s, _, _, infos_s = sync.step(actions)
        np.testing.assert_array_equal(rew_b, rew_s)
        np.testing.assert_array_equal(infos_b["step_cost"], infos_s["step_cost"])
    batched.close()
    sync.close()


def test_env_detours_must_be_a_bool():
    import gymnasium as gym

    with pytest.raises(TypeError, match="detours must be true or false"):
        gym.make("MicroHand-v0", object="b", detours=1)


def test_rules_with_detours_pickle():
    import pickle

    rules = LatticeRules(small_model("b", 20), detours=True)
    state = rules.initial_state()
    copy = pickle.loads(pickle.dumps(rules))
    assert copy.finger_detours
    for f in range(3):
        np.testing.assert_array_equal(copy.attach_mask(state, f), rules.attach_mask(state, f))
