"""The planner comparison of the paper (Table I, Fig. 12): graph sizes and planning times.

Counting (both graphs over **one turn** of θ, ``m = ⌈2π/dθ⌉`` lattice orientations, finger
labels kept as the paper's configurations ``(θ, d1, d2, d3)`` do):

- stable-grasp nodes: every held stable lattice configuration — each stable 3-finger grasp with
  its 6 finger labellings, each stable 2-finger grasp with its 6 labellings × the free finger's
  ``l + 1`` park codes (home or a sample) — at each of the ``m`` orientations. Edges: the legal
  rotation steps (both directions), detaches and attaches between them.
- stable-rotation nodes: every maximal stable rotation (3-finger; 2-finger × park codes), with
  the same labellings, placed at each of the ``m`` orientations. Edges: their attach/detach
  edges: a detach per position (each parks the finger elsewhere), an attach once per pair of
  rotations and relative shift (usable anywhere along their overlap).
- ``*_without_parks``: the same without the park-code factor (the paper's configurations
  ``(θ, d1, d2, d3)`` do not record where a free finger waits).
"""

from __future__ import annotations

import gc
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from micromanip_env.hand import HandModel

from .graph import StableRotationGraph
from .grasps import StableGraspPlanner
from .heuristic import GaitHeuristic
from .plan import MAX_GOAL
from .rotations import StableRotationPlanner

__all__ = ["PAPER_TABLE_I", "graph_row", "grasp_graph_counts", "prepare", "time_row"]

#: Table I of the paper: samples, stable-rotation nodes, stable-grasp nodes.
PAPER_TABLE_I = {"a": (148, 3_647_016, 14_588_064), "b": (72, 866_681, 9_629_798), "c": (172, 16_120_204, 48_849_103)}


def grasp_graph_counts(planner: StableRotationPlanner) -> dict[str, int]:
    """Node and edge counts of the stable-grasp graph over one turn (see the module docstring)."""
    graph = planner.graph
    n = graph.n_samples
    m = math.ceil(2 * math.pi / planner.rules.dtheta)
    park_codes = n + 1
    n_tri, n_pair = len(graph.tri_ids), len(graph.pair_ids)
    roll_tri = int(np.sum(graph.tri_length - 1))
    roll_pair = int(np.sum(graph.pair_length - 1))
    detaches = len(graph.detach_edges["q"])
    attaches = len(graph.attach_edges["q"])
    return {
        "nodes_per_turn": m * 6 * (n_tri + n_pair * park_codes),
        "nodes_per_turn_without_parks": m * 6 * (n_tri + n_pair),
        "edges_per_turn": m * 6 * (2 * roll_tri + 2 * roll_pair * park_codes + detaches + attaches * park_codes),
    }


def graph_row(name: str, n_samples: int | None = None, w_rot: float = 0.01) -> dict[str, Any]:
    """Graph sizes of both planners for one object."""
    model = HandModel(name, n_samples=n_samples, progress=True)
    planner = StableRotationPlanner(model, w_rot=w_rot)
    counts = planner.graph.counts()
    base = grasp_graph_counts(planner)
    paper = PAPER_TABLE_I.get(name)
    row = {
        "object": name,
        "samples": model.n_samples,
        "dtheta_deg": math.degrees(model.dtheta),
        "rotation_nodes_per_turn": counts["labelled_nodes_per_turn"],
        "rotation_edges_per_turn": counts["labelled_edges_per_turn"],
        "grasp_nodes_per_turn": base["nodes_per_turn"],
        "rotation_nodes_per_turn_without_parks": counts["labelled_nodes_per_turn_without_parks"],
        "grasp_nodes_per_turn_without_parks": base["nodes_per_turn_without_parks"],
        "grasp_edges_per_turn": base["edges_per_turn"],
        "rotation_nodes_label_free": counts["three_finger_nodes"] + counts["two_finger_nodes_with_park"],
        "graph_build_seconds": counts["build_seconds"],
    }
    if paper is not None and paper[0] == model.n_samples:
        row["paper_rotation_nodes"], row["paper_grasp_nodes"] = paper[1], paper[2]
    return row


def prepare(planner: StableRotationPlanner, amplitude_deg: float) -> dict[str, float]:
    """The untimed preparation before the queries, in seconds: ``cold_s`` (the graph and the
    gait table built from the stability tables), ``cached_s`` (the planner's own
    :meth:`~StableRotationPlanner.prepare`: the graph again and the gait table read from the
    disk cache, written there first if missing) and ``warm_up_s`` (two queries at
    ``±amplitude_deg`` that grow the goal-independent resting tree)."""
    t0 = time.perf_counter()
    GaitHeuristic(StableRotationGraph(planner.rules), cache=False)
    cold = time.perf_counter() - t0
    cached = planner.prepare()
    warm_up = planner.prepare(warm_up=(math.radians(amplitude_deg), -math.radians(amplitude_deg)))
    return {"cold_s": cold, "cached_s": cached, "gait_from_cache": float(planner.gait.from_cache),
            "warm_up_s": warm_up}


_PLANNERS: dict[str, Any] = {}


def time_job(
    name: str, amplitude_deg: float, n_goals: int, w_rot: float, baseline_goals: int,
    baseline_budget: float, rotation_budget: float, detours: bool = True,
) -> dict[str, Any]:
    """:func:`time_row` with the planners of this process (a pure function of its arguments
    but for the timings, so it can run as a Ray task: ``bench planners --ray``)."""
    return time_row(name, amplitude_deg, n_goals, w_rot=w_rot, baseline_goals=baseline_goals,
                    baseline_budget=baseline_budget, rotation_budget=rotation_budget, planners=_PLANNERS,
                    detours=detours)


def time_row(
    name: str, amplitude_deg: float, n_goals: int, *, w_rot: float, baseline_goals: int,
    baseline_budget: float, rotation_budget: float, planners: dict[str, Any], warm_up_deg: float = 360.0,
    detours: bool = True,
) -> dict[str, Any]:
    """Planning times of both planners at one amplitude (goals ``±amplitude`` and small offsets
    of it): median, 95th percentile and maximum of the stable-rotation queries, median of the
    baseline's (``baseline_budget`` s each; a query that runs out makes the ratio a lower
    bound). The first call per object and rules prepares the stable-rotation planner
    (:func:`prepare`, reported apart, never in the query times); both planners follow the attach
    paths around the other fingers with ``detours`` (the default model), else the paths around
    the part alone."""
    slot = f"{name}:detours={bool(detours)}"
    if slot not in planners:
        model = HandModel(name, progress=False)
        planners[slot] = (
            StableRotationPlanner(model, w_rot=w_rot, time_budget=rotation_budget, detours=detours),
            StableGraspPlanner(model, w_rot=w_rot, time_budget=baseline_budget, detours=detours),
        )
        planners[slot + ":prepare"] = prepare(planners[slot][0], warm_up_deg)
    rotation, grasp = planners[slot]
    grasp.time_budget = float(baseline_budget)
    dtheta = rotation.model.dtheta
    goals = [math.radians(amplitude_deg) * (1 if i % 2 == 0 else -1) + (i // 2) * dtheta / 3 for i in range(n_goals)]
    # the stable-rotation queries first: a baseline query fills memory (up to its budget) and the
    # queries right after it would be timed while that memory is being released
    plans = [rotation.plan(goal) for goal in goals]
    r_times = [plan.stats["seconds"] for plan in plans]
    r_costs = [plan.cost for plan in plans]
    g_times, costs_match, g_budget = [], True, 0
    for goal, plan in zip(goals[:baseline_goals], plans, strict=False):
        base = grasp.plan(goal)
        g_times.append(base.stats["seconds"])
        if not base.found and "budget" in base.reason:
            g_budget += 1
        elif base.found != plan.found or (base.found and not math.isclose(base.cost, plan.cost, rel_tol=1e-9)):
            costs_match = False
    r_med = statistics.median(r_times)
    g_med = statistics.median(g_times) if g_times else math.nan
    prep = planners[slot + ":prepare"]
    return {
        "object": name, "amplitude_deg": amplitude_deg, "goals": len(goals),
        "rotation_median_s": r_med, "rotation_p95_s": float(np.percentile(r_times, 95)),
        "rotation_max_s": max(r_times), "grasp_median_s": g_med, "grasp_goals": len(g_times),
        "grasp_budget_s": float(baseline_budget),
        "grasp_budget_hits": g_budget, "ratio": g_med / r_med if r_med > 0 else math.nan,
        "ratio_is_lower_bound": g_budget > 0, "costs_match": costs_match,
        "median_cost": statistics.median(r_costs), "rotation_times_s": r_times,
        "rotation_budget_hits": sum(math.isinf(c) for c in r_costs),
        "prepare_s": prep["cold_s"], "prepare_cached_s": prep["cached_s"], "warm_up_s": prep["warm_up_s"],
    }


# -- real time: mid-episode starts, multi-turn goals, the cost-to-go oracle, the planner reward ----
def _walk(rules: Any, rng: np.random.Generator, episodes: int, steps: int, goal_range: float,
          choose: Callable[[Any, float, np.ndarray], int], max_states: int | None = None) -> list[tuple[Any, float]]:
    """The states a policy visits over the lattice rules (the environment's transitions without
    its disturbances), each with its episode's goal (uniform in ``±goal_range``): ``episodes``
    episodes of at most ``steps`` steps from the rest start, ``choose(state, goal, legal)`` the
    policy's action among the legal ones. An episode ends where the object is dropped or the goal
    is reached; with ``max_states`` the walk stops once it has that many."""
    out: list[tuple[Any, float]] = []
    for _ in range(episodes):
        state = rules.initial_state()
        goal = float(rng.uniform(-goal_range, goal_range))
        for _ in range(steps):
            legal = np.flatnonzero(rules.action_mask(state, goal))
            if not len(legal):
                break
            state, _ = rules.apply(state, choose(state, goal, legal), goal)
            if not state.resting and not rules.model._stable(tuple(j for j in state.contacts if j is not None)):
                break
            if abs(state.theta - state.k * rules.dtheta) > 1e-9:  # ended at the goal, off the lattice
                break
            out.append((state, goal))
            if max_states is not None and len(out) >= max_states:
                return out
    return out


def random_walk_starts(rules: Any, rng: np.random.Generator, episodes: int, steps: int = 12,
                       goal_range: float = math.pi) -> list[tuple[Any, float]]:
    """The states a uniform masked random policy visits, each with its episode's goal (uniform in
    ``±goal_range``): ``episodes`` episodes of at most ``steps`` steps from the rest start, over
    the lattice rules (the environment's transitions without its disturbances); an episode ends
    where the object is dropped or the goal is reached."""
    return _walk(rules, rng, episodes, steps, goal_range, lambda state, goal, legal: int(rng.choice(legal)))


#: where the mid-episode starts come from: a uniform masked random policy, or a learner's stand-in
START_POLICIES = ("random", "expert")
EXPERT_EPSILON = 0.25  #: share of random actions of the ``expert`` start policy


def expert_mix_starts(planner: StableRotationPlanner, rng: np.random.Generator, episodes: int, steps: int = 30,
                      epsilon: float = EXPERT_EPSILON, goal_range: float = math.pi,
                      max_states: int | None = None) -> list[tuple[Any, float]]:
    """The states a policy part way through learning visits, in the convention of DAgger's mixed
    policy (the expert's action with probability ``1 − epsilon``, else a uniform legal one):
    ``episodes`` episodes of at most ``steps`` steps from the rest start, each with its goal
    (uniform in ``±goal_range``), the expert being the first action of ``planner``'s plan from
    the current state (a uniform legal action where it has none); an episode ends as in
    :func:`random_walk_starts`; with ``max_states``, the walk stops once it has that many
    (the same first states). ``planner`` plans from every state it visits: time the starts with
    another planner, its model's price memo emptied first (:func:`midepisode_row`). The same
    seed gives the same states wherever no plan runs out of ``planner``'s time budget (one that
    does takes a random action instead)."""
    if isinstance(epsilon, bool) or not (isinstance(epsilon, int | float) and 0.0 <= epsilon <= 1.0):
        raise ValueError(f"epsilon must be a share in [0, 1], got {epsilon!r}")

    def choose(state: Any, goal: float, legal: np.ndarray) -> int:
        if rng.random() >= epsilon:
            plan = planner.plan(goal, start=state)
            if plan.found and plan.actions:
                return int(plan.actions[0])
        return int(rng.choice(legal))

    return _walk(planner.rules, rng, episodes, steps, goal_range, choose, max_states)


def planner_like(planner: StableRotationPlanner) -> StableRotationPlanner:
    """A new planner of ``planner``'s class, model and settings, with none of its trees."""
    return type(planner)(planner.rules.model, w_rot=planner.w_rot, max_expansions=planner.max_expansions,
                         time_budget=planner.time_budget, heuristic=planner.heuristic, gait_goal=planner.gait_goal,
                         detours=planner.rules.finger_detours)


def _forget_prices(planner: StableRotationPlanner) -> None:
    """Empty the price memo of ``planner``'s model (shared by the model's planners in the
    process): a row that starts so does not depend on the rows run before it. Every price is a
    fixed value of the geometry and the searches read a missing one as unknown, so the planners
    alive lose nothing but the time to price again."""
    planner.rules.priced.clear()
    planner.rules.detours.clear()


def _percentiles(times: list[float]) -> dict[str, float]:
    ms = np.asarray(times) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def midepisode_row(planner: StableRotationPlanner, name: str, n_starts: int = 200, seed: int = 0,
                   policy: str = "random", epsilon: float = EXPERT_EPSILON, freeze_gc: bool = True) -> dict[str, Any]:
    """Latency of :meth:`~StableRotationPlanner.plan` from the states a policy visits (goals in
    ±π; the first ``n_starts``), no-plan verdicts included; the planner is prepared first
    (untimed). ``policy``: ``"random"``, a uniform masked random policy (40+ episodes × ≤ 12
    steps, :func:`random_walk_starts`), or ``"expert"``, a learner's stand-in
    (:func:`expert_mix_starts` with ``epsilon``: ≤ 30 steps, its expert another planner of the
    same settings). The model's price memo is emptied first, and again before the timed queries.

    With ``freeze_gc`` the objects alive once the planner is prepared are moved out of the
    cyclic collector's reach for the timed queries (``gc.freeze()``, undone after them), as a
    control loop or a learner's process should do once its models are made: else a full
    collection over everything the process holds (torch's modules, other planners) lands in
    whichever query allocates at the wrong moment, 35–60 ms in a process of ``bench planners``.
    A process whose heap is frozen already is left as it is."""
    if policy not in START_POLICIES:
        raise ValueError(f"policy must be one of {START_POLICIES}, got {policy!r}")
    rng = np.random.default_rng(seed)
    episodes = max(40, n_starts // 4)
    _forget_prices(planner)
    if policy == "random":
        starts = random_walk_starts(planner.rules, rng, episodes=episodes)[:n_starts]
    else:
        # the expert's planner is not held (nor frozen) through the timed queries
        starts = expert_mix_starts(planner_like(planner), rng, episodes, epsilon=epsilon, max_states=n_starts)
        _forget_prices(planner)  # what the expert priced
    planner.prepare(warm_up=(math.pi, -math.pi))
    freeze_gc = freeze_gc and gc.get_freeze_count() == 0
    if freeze_gc:
        gc.collect()
        gc.freeze()
    times, found, budget, resting = [], 0, 0, 0
    try:
        for state, goal in starts:
            plan = planner.plan(goal, start=state)
            times.append(plan.stats.get("seconds", 0.0) if plan.found else _query_seconds(plan))
            found += plan.found
            budget += "budget" in plan.reason
            resting += state.resting
    finally:
        if freeze_gc:
            gc.unfreeze()
    return {"object": name, "policy": policy, "epsilon": epsilon if policy == "expert" else None,
            "gc_frozen": freeze_gc, "starts": len(starts), "seed": seed, "resting_starts": resting,
            "no_plan": len(starts) - found, "budget_hits": budget} | _percentiles(times)


def _query_seconds(plan: Any) -> float:
    return float(plan.stats.get("seconds", 0.0))


def multiturn_goal(turns: int, dtheta: float) -> float:
    """The positive goal of a multi-turn row: ``turns`` turns and a third of a lattice step
    (off the lattice), less that third where more would leave the accepted range
    (:data:`~planner.plan.MAX_GOAL`, ten turns)."""
    goal = 2 * math.pi * turns + dtheta / 3
    return goal if goal <= MAX_GOAL else 2 * math.pi * turns - dtheta / 3


def multiturn_row(planner: StableRotationPlanner, name: str, turns: int) -> dict[str, Any]:
    """Latency of plans from the rest start to ``±turns`` turns (two goals each, a third of a
    lattice step off the lattice, as the planner table's goals; :func:`multiturn_goal`), after
    :meth:`~StableRotationPlanner.prepare` with the warm-up goals ``±π`` (untimed) and with the
    model's price memo emptied first: on a new planner a row's figures depend on its amplitude
    alone, not on the rows or sections run before it in the process."""
    _forget_prices(planner)
    planner.prepare(warm_up=(math.pi, -math.pi))
    times, costs, budget = [], [], 0
    for sign in (1, -1):
        goal = sign * multiturn_goal(turns, planner.rules.dtheta)
        t0 = time.perf_counter()
        plan = planner.plan(goal)
        times.append(time.perf_counter() - t0)
        costs.append(plan.cost)
        budget += "budget" in plan.reason
    return {"object": name, "turns": turns, "median_ms": float(np.median(times) * 1e3),
            "max_ms": float(max(times) * 1e3), "found": sum(math.isfinite(c) for c in costs), "budget_hits": budget}


def oracle_row(planner: StableRotationPlanner, name: str, n_starts: int = 400, seed: int = 1) -> dict[str, Any]:
    """Throughput of the cost-to-go oracle, states/s: one batched call over distinct random-policy
    starts (cold: none memoised, the model's price memo emptied first), then the same call again
    (every answer memoised)."""
    rng = np.random.default_rng(seed)
    starts = random_walk_starts(planner.rules, rng, episodes=max(40, n_starts // 4))[:n_starts]
    states, goals = [s for s, _ in starts], np.array([g for _, g in starts])
    planner._oracle_cache.clear()
    _forget_prices(planner)
    t0 = time.perf_counter()
    cost = planner.cost_to_go(states, goals)
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    planner.cost_to_go(states, goals)
    warm = time.perf_counter() - t0
    return {"object": name, "states": len(states), "cold_states_per_s": len(states) / cold,
            "memoised_states_per_s": len(states) / warm, "no_plan": int(np.sum(~np.isfinite(cost)))}


def reward_row(name: str, steps: int = 20_000, vector_envs: int = 1024, vector_steps: int = 20,
               seed: int = 0, detours: bool = True) -> dict[str, Any]:
    """Steps/s of a uniform masked random policy in ``MicroHand-v0`` with the dense reward and
    with the planner reward, in the same run (single env, ``steps`` steps each, planner prepared
    and its first episode untimed), and of the vector env with the planner reward at
    ``vector_envs`` environments; ``detours``: the env's ``detours`` setting."""
    import gymnasium as gym

    import micromanip_env  # noqa: F401  (registers the env)
    from micromanip_env.envs.vector import sample_masked_actions

    out: dict[str, Any] = {"object": name, "steps": steps}
    for mode in ("dense", "planner"):
        env = gym.make("MicroHand-v0", object=name, reward_mode=mode, detours=detours)
        rng = np.random.default_rng(seed)
        _, info = env.reset(seed=seed)
        for _ in range(50):  # warm-up: kernels, the planner's graph and tables
            _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
            if term or trunc:
                _, info = env.reset()
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
            if term or trunc:
                _, info = env.reset()
        out[f"{mode}_steps_per_s"] = steps / (time.perf_counter() - t0)
        env.close()
    out["planner_over_dense"] = out["planner_steps_per_s"] / out["dense_steps_per_s"]
    envs = gym.make_vec("MicroHand-v0", num_envs=vector_envs, vectorization_mode="vector_entry_point",
                        object=name, reward_mode="planner", detours=detours)
    rng = np.random.default_rng(seed)
    _, infos = envs.reset(seed=seed)
    _, _, _, _, infos = envs.step(sample_masked_actions(infos["action_mask"], rng))
    t0 = time.perf_counter()
    for _ in range(vector_steps):
        _, _, _, _, infos = envs.step(sample_masked_actions(infos["action_mask"], rng))
    out["vector_envs"] = vector_envs
    out["vector_planner_steps_per_s"] = vector_envs * vector_steps / (time.perf_counter() - t0)
    envs.close()
    return out
