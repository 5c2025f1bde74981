"""Rewards of ``MicroHand-v0``: the goal-conditioned success test and the planner potential.

Goals are 4-vectors ``(cos θ, sin θ, θ/θ_max, held)`` (``θ_max`` = the goal bound + 2π, ``θ``
clipped to ``±θ_max``; ``held`` = 1 once the object is lifted, and every held configuration of
the lattice is a stable grasp). The success test needs nothing but the two goals, so HER can
relabel them without the step's ``info``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..lattice import LatticeState

__all__ = ["PlannerPotential", "RewardTerms", "goal_success"]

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


@dataclass(frozen=True)
class RewardTerms:
    """The reward of one transition from its goals and its ``info``, computed the same way
    for one step (Python floats, in :meth:`MicroHandEnv.step`) and for batches (numpy, in
    ``compute_reward``), so the two agree to the last bit.

    Dense: ``progress_weight·θ_max·(|a'₂ − d₂| − |a₂ − d₂|) − travel_weight·c/ρ
    + success_bonus·[success] − drop_penalty·[dropped or dead end]
    − infeasible_penalty·[infeasible no-op] + shaping``, with ``a'₂``, ``a₂``, ``d₂`` the
    scaled orientations (third goal component) before and after the step and of the goal.
    Sparse: ``[success] − 1``.
    """

    mode: str
    tolerance: float
    theta_max: float
    rho: float
    travel_weight: float
    progress_weight: float
    success_bonus: float
    drop_penalty: float
    infeasible_penalty: float

    def step(self, success: bool, before: float, after: float, goal: float, cost: float,
             failed: bool, noop: bool, shaping: float) -> float:
        """Reward of one step (``before``/``after``/``goal``: third goal components)."""
        if self.mode == "sparse":
            return 0.0 if success else -1.0
        reward = (self.progress_weight * ((abs(before - goal) - abs(after - goal)) * self.theta_max)
                  - self.travel_weight * cost / self.rho)
        if success:
            reward += self.success_bonus
        if failed:
            reward -= self.drop_penalty
        if noop:
            reward -= self.infeasible_penalty
        return reward + shaping

    def batch(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Vectorised twin of :meth:`step`: ``info`` is one dict, or an array/list of dicts,
        one per goal (missing keys: no cost, no progress, no failure, no shaping)."""
        a = np.asarray(achieved_goal, dtype=np.float64)
        d = np.asarray(desired_goal, dtype=np.float64)
        success = goal_success(a, d, self.tolerance, self.theta_max)
        if self.mode == "sparse":
            return success.astype(np.float64) - 1.0
        shape = success.shape
        infos = _info_list(info, int(np.prod(shape, dtype=np.int64)))
        after = a[..., 2]

        def column(key: str, default: Any, dtype: Any) -> np.ndarray:
            return np.array([i.get(key, default) for i in infos], dtype=dtype).reshape(shape)

        before = np.where(
            np.isnan(prev := column("previous_scaled_theta", np.nan, np.float64)), after, prev
        )
        cost = column("step_cost", 0.0, np.float64)
        dropped = column("dropped", False, bool)
        failed = dropped | column("dead_end", False, bool)
        noop = ~column("feasible", True, bool) & ~dropped
        goal = d[..., 2]
        reward = (self.progress_weight * ((np.abs(before - goal) - np.abs(after - goal)) * self.theta_max)
                  - self.travel_weight * cost / self.rho)
        reward = reward + np.where(success, self.success_bonus, 0.0)
        reward = reward - np.where(failed, self.drop_penalty, 0.0)
        reward = reward - np.where(noop, self.infeasible_penalty, 0.0)
        return reward + column("shaping", 0.0, np.float64)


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
    :param time_budget: the oracle's budget per query, s (a query out of budget counts as no plan).
    """

    def __init__(self, model: Any, w_rot: float, no_plan_potential: float, max_cached: int = 200_000,
                 time_budget: float = 1.0) -> None:
        try:
            from planner import StableRotationPlanner
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(
                f"reward_mode='planner' needs planner.StableRotationPlanner: {exc}"
            ) from None
        self.planner = StableRotationPlanner(model, w_rot=w_rot, time_budget=time_budget)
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
