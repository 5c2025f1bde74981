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

import math
import statistics
import time
from typing import Any

import numpy as np

from micromanip_env.hand import HandModel

from .graph import StableRotationGraph
from .grasps import StableGraspPlanner
from .heuristic import GaitHeuristic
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
    baseline_budget: float, rotation_budget: float,
) -> dict[str, Any]:
    """:func:`time_row` with the planners of this process (a pure function of its arguments
    but for the timings, so it can run as a Ray task: ``bench planners --ray``)."""
    return time_row(name, amplitude_deg, n_goals, w_rot=w_rot, baseline_goals=baseline_goals,
                    baseline_budget=baseline_budget, rotation_budget=rotation_budget, planners=_PLANNERS)


def time_row(
    name: str, amplitude_deg: float, n_goals: int, *, w_rot: float, baseline_goals: int,
    baseline_budget: float, rotation_budget: float, planners: dict[str, Any], warm_up_deg: float = 360.0,
) -> dict[str, Any]:
    """Planning times of both planners at one amplitude (goals ``±amplitude`` and small offsets
    of it): median, 95th percentile and maximum of the stable-rotation queries, median of the
    baseline's (``baseline_budget`` s each; a query that runs out makes the ratio a lower
    bound). The first call per object prepares the stable-rotation planner (:func:`prepare`,
    reported apart, never in the query times)."""
    if name not in planners:
        model = HandModel(name, progress=False)
        planners[name] = (
            StableRotationPlanner(model, w_rot=w_rot, time_budget=rotation_budget),
            StableGraspPlanner(model, w_rot=w_rot, time_budget=baseline_budget),
        )
        planners[name + ":prepare"] = prepare(planners[name][0], warm_up_deg)
    rotation, grasp = planners[name]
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
    prep = planners[name + ":prepare"]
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
