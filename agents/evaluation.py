"""Agents against the planner on the same held-out goals (DESIGN §5).

Every policy is run on one list of goals, drawn up front from a seeded generator over the
environment's goal range and given to ``reset(options={"theta_goal": ...})``, in an
evaluation environment that differs from the training one only where the comparison needs
it (:data:`EVAL_OVERRIDES`: an infeasible action drops the object; 32 steps at most). The
optimal cost of each goal is the planner's from the rest start.

Per agent: success rate, mean cost over the successes (µm), the normalised score (the mean
over *all* episodes of ``optimal cost / agent cost``, 0 for a failure: 1.0 = as good as the
planner on every goal), the same score over the successes only, mean episode length (steps)
and the wall time of the evaluation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from .expert import PlannerExpert, unwrap_microhand

__all__ = [
    "EVAL_OVERRIDES",
    "EpisodeResult",
    "EvalRow",
    "GoalSet",
    "Policy",
    "evaluate_policy",
    "make_eval_env",
    "planner_policy",
    "run_policy",
    "summarise",
]

#: environment settings of every evaluation (on top of the agent's training ``env_kwargs``)
EVAL_OVERRIDES: dict[str, Any] = {"infeasible_action": "terminate", "max_episode_steps": 32}
#: ids evaluated with their own episode length (their optimal plans run past 32 steps)
LONG_EPISODE_IDS = ("MicroHandGait-v0", "MicroHandParts-v0")
#: training-only settings dropped for evaluation (they change rewards, not the task)
_REWARD_KEYS = ("reward_mode", "travel_weight", "progress_weight", "success_bonus", "drop_penalty",
                "infeasible_penalty", "gamma", "no_plan_potential")

#: ``act(observation, action_mask) -> action`` of one environment
Policy = Callable[[Mapping[str, np.ndarray], np.ndarray], int]


def make_eval_env(env_id: str = "MicroHand-v0", env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """The evaluation environment of an agent trained with ``env_kwargs``."""
    import micromanip_env  # noqa: F401  (registers the environments)

    kwargs = {k: v for k, v in dict(env_kwargs or {}).items() if k not in _REWARD_KEYS}
    kwargs.update(EVAL_OVERRIDES)
    if env_id in LONG_EPISODE_IDS:  # plans of up to ~75 actions: the task's own episode length
        kwargs.pop("max_episode_steps")
    return gym.make(env_id, **kwargs)


@dataclass(frozen=True)
class GoalSet:
    """Held-out goals with their optimal costs.

    :param goals: goal orientations, rad.
    :param optimal_costs: the planner's optimal cost of each goal from the rest start, µm.
    :param seed: seed of the goal generator.
    """

    goals: tuple[float, ...]
    optimal_costs: tuple[float, ...]
    seed: int

    @classmethod
    def draw(cls, env: gym.Env, n_goals: int, seed: int, planner: Any | None = None) -> GoalSet:
        """``n_goals`` goals uniform over ``env``'s goal range, with their optimal costs.

        :param planner: the planner of the optimal costs; default :class:`PlannerExpert`'s.
        """
        if isinstance(n_goals, bool) or not isinstance(n_goals, int) or n_goals < 1:
            raise ValueError(f"the number of evaluation goals must be an integer ≥ 1, got {n_goals!r}")
        base = unwrap_microhand(env)
        low, high = base.config.goal_range
        goals = np.random.default_rng(seed).uniform(low, high, n_goals)
        expert = PlannerExpert(env, planner)
        costs = tuple(expert.optimal_cost(float(g)) for g in goals)
        return cls(tuple(float(g) for g in goals), costs, int(seed))

    def __len__(self) -> int:
        return len(self.goals)


class EpisodeResult:
    """One evaluation episode: ``success``, ``cost`` (µm), ``length`` (steps), ``optimal_cost``."""

    __slots__ = ("cost", "length", "optimal_cost", "success")

    def __init__(self, success: bool, cost: float, length: int, optimal_cost: float) -> None:
        self.success, self.cost, self.length, self.optimal_cost = success, cost, length, optimal_cost

    @property
    def score(self) -> float:
        """``optimal cost / cost`` on a success (1 when both are 0), else 0."""
        if not self.success or not math.isfinite(self.optimal_cost):
            return 0.0
        if self.cost <= 0:
            return 1.0
        return self.optimal_cost / self.cost


def run_episode(act: Policy, env: gym.Env, seed: int, options: dict[str, Any] | None,
                optimal: float) -> EpisodeResult:
    """One episode of ``act(obs, mask)`` from ``env.reset(seed=seed, options=options)``."""
    obs, info = env.reset(seed=seed, options=options)
    done, steps = False, 0
    while not done:
        obs, _, terminated, truncated, info = env.step(int(act(obs, info["action_mask"])))
        steps += 1
        done = terminated or truncated
    return EpisodeResult(bool(info["is_success"]), float(info["cost_so_far"]), steps, optimal)


def run_policy(act: Policy, env: gym.Env, goals: GoalSet) -> list[EpisodeResult]:
    """Run ``act`` once on every goal of ``goals`` (reset seed ``goals.seed + i``)."""
    return [run_episode(act, env, goals.seed + i, {"theta_goal": goal}, optimal)
            for i, (goal, optimal) in enumerate(zip(goals.goals, goals.optimal_costs, strict=True))]


@dataclass(frozen=True)
class EvalRow:
    """One row of the results table.

    :param agent: the agent's name.
    :param algo: algorithm.
    :param episodes: evaluation episodes.
    :param success_rate: share of the goals reached.
    :param mean_cost: mean cost over the successes, µm (``nan`` without success).
    :param score: normalised score over all episodes (failure = 0).
    :param score_on_successes: normalised score over the successes.
    :param mean_length: mean episode length, steps.
    :param eval_seconds: wall time of the evaluation, s.
    :param train_steps: environment steps of training (``0``: none; BC counts none).
    :param train_seconds: wall time of training, s (``nan`` when unknown).
    :param demo_steps: expert transitions learnt from (behaviour cloning, BC pre-training).
    """

    agent: str
    algo: str
    episodes: int
    success_rate: float
    mean_cost: float
    score: float
    score_on_successes: float
    mean_length: float
    eval_seconds: float
    train_steps: int = 0
    train_seconds: float = math.nan
    demo_steps: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def summarise(agent: str, algo: str, results: Sequence[EpisodeResult], seconds: float,
              train_steps: int = 0, train_seconds: float = math.nan, demo_steps: int = 0) -> EvalRow:
    """The :class:`EvalRow` of a list of episodes."""
    ok = [r for r in results if r.success]
    return EvalRow(
        agent=agent, algo=algo, episodes=len(results),
        success_rate=len(ok) / len(results) if results else math.nan,
        mean_cost=float(np.mean([r.cost for r in ok])) if ok else math.nan,
        score=float(np.mean([r.score for r in results])) if results else math.nan,
        score_on_successes=float(np.mean([r.score for r in ok])) if ok else math.nan,
        mean_length=float(np.mean([r.length for r in results])) if results else math.nan,
        eval_seconds=float(seconds), train_steps=int(train_steps), train_seconds=float(train_seconds),
        demo_steps=int(demo_steps),
    )


def evaluate_policy(act: Policy, env: gym.Env, goals: GoalSet, agent: str, algo: str,
                    train_steps: int = 0, train_seconds: float = math.nan, demo_steps: int = 0) -> EvalRow:
    """Run and summarise one policy (wall time included)."""
    t0 = time.perf_counter()
    results = run_policy(act, env, goals)
    return summarise(agent, algo, results, time.perf_counter() - t0, train_steps, train_seconds, demo_steps)


def planner_policy(env: gym.Env, planner: Any | None = None) -> Policy:
    """The closed-loop planner as a :data:`Policy` of ``env``.

    :param planner: the planner it follows; default :class:`PlannerExpert`'s.
    """
    expert = PlannerExpert(env, planner)
    return lambda obs, mask: expert.next_action()
