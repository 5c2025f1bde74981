"""Rewards of ``MicroHand-v0``: the goal-conditioned success test and the planner potential.

Goals are 4-vectors ``(cos θ, sin θ, θ/θ_max, held)`` (``θ_max`` = the goal bound + 2π, ``θ``
clipped to ``±θ_max``; ``held`` = 1 once the object is lifted, and every held configuration of
the lattice is a stable grasp). The success test needs nothing but the two goals, so HER can
relabel them without the step's ``info``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..lattice import LatticeState
from . import _rules

__all__ = ["PlannerPotential", "episode_rules", "goal_rewards", "goal_success"]

#: Band (rad) around the tolerance inside which the environment defers its own success test
#: to :func:`goal_success` on the float32 goals, so ``reward == compute_reward(...)`` holds
#: exactly; well above the float32 rounding of the goals' angle (~1e-7 rad).
SUCCESS_BAND = 1e-6


def goal_success(
    achieved_goal: np.ndarray, desired_goal: np.ndarray, tolerance: float, theta_max: float
) -> np.ndarray:
    """Whether each achieved goal is held within ``tolerance`` rad of its desired goal.

    :param achieved_goal: ``(..., 4)`` goals ``(cos θ, sin θ, θ/θ_max, held)``.
    :param desired_goal: ``(..., 4)`` goals of the same form.
    :param tolerance: success tolerance, rad.
    :param theta_max: the scale of the third component, rad.
    :return: bool array of the batch shape.
    """
    a = np.asarray(achieved_goal, dtype=np.float64)
    d = np.asarray(desired_goal, dtype=np.float64)
    if a.shape[-1:] != (4,) or d.shape[-1:] != (4,):
        raise ValueError(f"goals have 4 components, got shapes {a.shape} and {d.shape}")
    chord = np.hypot(a[..., 0] - d[..., 0], a[..., 1] - d[..., 1])
    angle = 2.0 * np.arcsin(np.minimum(chord * 0.5, 1.0))
    same_turn = np.abs(a[..., 2] - d[..., 2]) * theta_max < math.pi
    return (a[..., 3] > 0.5) & same_turn & (angle <= tolerance)


def episode_rules(config: Any, theta_max: float, rho: float, time_limit: int | None = None) -> np.ndarray:
    """The :data:`._rules.RULES` record of a configuration: the one set of episode rules and
    reward weights that the single environment, the batched one and ``compute_reward`` apply.

    :param config: a :class:`~micromanip_env.envs.config.MicroHandConfig`.
    :param theta_max: the scale of the goals' third component, rad.
    :param rho: the model's ``ρ``, µm.
    :param time_limit: the steps of a ``TimeLimit`` wrapper (``None``: none).
    """
    return _rules.rules_record(
        sparse=config.reward_mode == "sparse", drop_on_infeasible=config.infeasible_action == "terminate",
        max_steps=config.max_episode_steps, time_limit=0 if time_limit is None else int(time_limit),
        goal_tolerance=config.goal_tolerance, sure_success=config.goal_tolerance - SUCCESS_BAND,
        sure_failure=config.goal_tolerance + SUCCESS_BAND, theta_max=theta_max, rho=rho,
        progress_weight=config.progress_weight, travel_weight=config.travel_weight,
        success_bonus=config.success_bonus, drop_penalty=config.drop_penalty,
        infeasible_penalty=config.infeasible_penalty,
    )


def goal_rewards(rules: np.ndarray, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
    """``compute_reward``: the step reward of each pair of goals, by the rule the environments
    step with (:func:`._rules.reward`), vectorised over leading batch dimensions. ``info`` is one
    dict, or an array/list of dicts, one per goal (missing keys: no cost, no progress, no
    failure, no shaping); the sparse reward reads only the goals.

    :param rules: the environment's :func:`episode_rules`.
    """
    r = rules[0]
    a = np.asarray(achieved_goal, dtype=np.float64)
    d = np.asarray(desired_goal, dtype=np.float64)
    success = goal_success(a, d, float(r["goal_tolerance"]), float(r["theta_max"]))
    shape = success.shape
    n = int(np.prod(shape, dtype=np.int64))
    after = np.ascontiguousarray(a[..., 2].reshape(n))
    goal = np.ascontiguousarray(d[..., 2].reshape(n))
    zeros, no = np.zeros(n), np.zeros(n, dtype=bool)
    if r["sparse"]:
        before, cost, failed, noop, shaping = after, zeros, no, no, zeros
    else:
        infos = _info_list(info, n)

        def column(key: str, default: Any, dtype: Any) -> np.ndarray:
            return np.array([i.get(key, default) for i in infos], dtype=dtype).reshape(n)

        prev = column("previous_scaled_theta", np.nan, np.float64)
        before = np.where(np.isnan(prev), after, prev)
        cost = column("step_cost", 0.0, np.float64)
        dropped = column("dropped", False, bool)
        failed = dropped | column("dead_end", False, bool)
        noop = ~column("feasible", True, bool) & ~dropped
        shaping = column("shaping", 0.0, np.float64)
    out = np.empty(n)
    _rules.rewards(rules, np.ascontiguousarray(success.reshape(n)), before, after, goal, cost, failed, noop,
                   shaping, out)
    return out.reshape(shape)


def _info_list(info: Any, n: int) -> list[Mapping[str, Any]]:
    if info is None:
        return [{}] * n
    if isinstance(info, Mapping):
        return [info] * n
    items = list(np.asarray(info, dtype=object).reshape(-1))
    if len(items) != n:
        raise ValueError(f"compute_reward got {len(items)} infos for {n} goals")
    return [i if isinstance(i, Mapping) else {} for i in items]


class PlannerPotential:
    """``Φ(s) = −(optimal cost-to-go from s)/ρ`` from the batched cost-to-go oracle of
    :class:`planner.StableRotationPlanner` (:meth:`~planner.StableRotationPlanner.cost_to_go`,
    which memoises its answers per (state, goal)); a state from which there is no plan gets
    ``no_plan_potential``.

    :param model: the hand model.
    :param w_rot: rotation weight of the cost.
    :param no_plan_potential: ``Φ`` where there is no plan (≤ 0).
    :param max_cached: answers the oracle keeps in memory.
    :param time_budget: the oracle's time budget per query, s: a safety net far above any query
        measured (p99 ≤ 10 ms), so that rewards do not depend on the machine's load.
    :param max_expansions: the oracle's expansion budget per query, the one that decides (a query
        out of budget counts as no plan; the same state and goal always get the same reward).
    :param detours: attach paths around the other fingers (the env's ``detours``).
    """

    def __init__(self, model: Any, w_rot: float, no_plan_potential: float, max_cached: int = 200_000,
                 time_budget: float = 60.0, max_expansions: int = 2_000_000, detours: bool = True) -> None:
        try:
            from planner import StableRotationPlanner
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(
                f"reward_mode='planner' needs planner.StableRotationPlanner: {exc}"
            ) from None
        self.planner = StableRotationPlanner(model, w_rot=w_rot, time_budget=time_budget,
                                             max_expansions=max_expansions, detours=detours)
        self.planner.oracle_cache_size = int(max_cached)
        self.rho = float(model.rho)
        self.no_plan_potential = float(no_plan_potential)
        self.max_cached = int(max_cached)

    def __call__(self, state: LatticeState, theta_goal: float) -> float:
        return float(self.many([state], [float(theta_goal)])[0])

    def many(self, states: list[LatticeState], goals: Any) -> np.ndarray:
        """``Φ`` of several states, each with its goal (one oracle call)."""
        cost = self.planner.cost_to_go(states, goals)
        return np.where(np.isfinite(cost), -cost / self.rho, self.no_plan_potential)
