"""The optimal planner as a closed-loop expert policy of ``MicroHand-v0`` (DESIGN §5).

:class:`PlannerExpert` is bound to one environment. At every call it reads the environment's
current lattice configuration and goal; while the configuration is one of its plan's, it
returns the plan's next action, otherwise (a new episode, another goal, or a state the plan
does not visit because someone else acted) it plans again from where the environment is.

>>> import gymnasium as gym, micromanip_env
>>> from agents import PlannerExpert
>>> env = gym.make("MicroHand-v0", object="b")
>>> expert = PlannerExpert(env)
>>> obs, info = env.reset(seed=0)
>>> done = False
>>> while not done:
...     obs, reward, terminated, truncated, info = env.step(expert(obs))
...     done = terminated or truncated
>>> info["is_success"], round(info["cost_so_far"], 3) == round(expert.plan.cost, 3)
(True, True)
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from micromanip_env.envs import MicroHandEnv
from micromanip_env.lattice import LatticeState

__all__ = ["PlannerExpert", "unwrap_microhand"]


def unwrap_microhand(env: gym.Env) -> MicroHandEnv:
    """The :class:`MicroHandEnv` under ``env``'s wrappers (``TypeError`` if there is none)."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, MicroHandEnv):
        raise TypeError(f"expected a MicroHand environment, got {type(base).__name__}")
    return base


def _same_configuration(a: LatticeState, b: LatticeState) -> bool:
    """Equal lattice configurations (``θ`` compared to rounding, not bit for bit)."""
    return (
        a.k == b.k and a.contacts == b.contacts and a.parks == b.parks and a.resting == b.resting
        and math.isclose(a.theta, b.theta, rel_tol=0.0, abs_tol=1e-9)
    )


class PlannerExpert:
    """Closed-loop expert: the next action of an optimal plan from the env's current state.

    :param env: a ``MicroHand-v0`` environment (wrapped or not); the expert reads its state.
    :param planner: a planner with ``plan(theta_goal, start=...) -> Plan``; default
        :class:`planner.StableRotationPlanner` with the environment's ``w_rot``.

    Calling the expert, ``expert(obs)``, returns the action as an ``int`` (the Minari
    ``expert_policy`` convention); :meth:`predict` follows stable-baselines3. ``obs`` is not
    needed (the state is read from the bound environment) and only checked for a batch of
    one. When no plan exists from the current state the expert falls back to the
    lowest-numbered feasible action.

    With ``replan_every_step=True`` (the default) the expert plans again at every call from
    wherever the hand is (a closed loop: a disturbance, another agent's action or observation
    noise never leaves it following a stale plan; each query takes about a millisecond on the
    built-ins); with ``False`` it follows its plan while the state is one of the plan's and plans
    again only when the state leaves it.

    Counters: :attr:`n_plans` (planner calls) and :attr:`n_replans` (calls made because the
    state left the current plan).
    """

    def __init__(self, env: gym.Env, planner: Any | None = None, replan_every_step: bool = True) -> None:
        if not isinstance(replan_every_step, bool):
            raise TypeError(f"replan_every_step must be a bool, got {type(replan_every_step).__name__}")
        self.replan_every_step = replan_every_step
        self.env = env
        self.base = unwrap_microhand(env)
        if planner is None:
            from planner import StableRotationPlanner

            planner = StableRotationPlanner(self.base.model, w_rot=self.base.config.w_rot)
        self.planner = planner
        self.plan: Any | None = None
        self.n_plans = 0
        self.n_replans = 0
        self._goal = math.nan
        self._index = 0

    # -- policy interface --------------------------------------------------------------------
    def __call__(self, obs: Any = None) -> int:
        """The expert's next action in the bound environment."""
        return self.next_action()

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, None]:
        """Stable-baselines3 ``predict``: ``(action, None)``.

        :param observation: an observation of the bound environment (unbatched, or a batch of
            one: the action then has shape ``(1,)``).
        :param state: recurrent state (unused; the expert has none).
        :param episode_start: episode-start flags (unused; new episodes are detected from the
            environment's state).
        :param deterministic: accepted for the convention; the expert is deterministic.
        :param action_masks: accepted for the convention; the plan is always feasible.
        """
        batched = _batch_size(observation)
        if batched is not None and batched != 1:
            raise ValueError(f"PlannerExpert is bound to one environment; got a batch of {batched}")
        action = self.next_action()
        if batched is None:
            return np.asarray(action, dtype=np.int64), None
        return np.asarray([action], dtype=np.int64), None

    def reset(self) -> None:
        """Forget the current plan (the next call plans from scratch)."""
        self.plan = None
        self._goal = math.nan
        self._index = 0

    # -- planning ----------------------------------------------------------------------------
    def next_action(self) -> int:
        """The next action: plan from the current state (every call, or when it left the plan)."""
        state, goal = self.base.state, self.base.theta_goal
        index = self._locate(state, goal)
        if self.replan_every_step and index is not None:  # on the plan: plan again all the same
            self._replan(state, goal)
            index = 0 if self.plan is not None else None
        elif index is None:
            if self.plan is not None and goal == self._goal:
                self.n_replans += 1
            self._replan(state, goal)
            index = 0 if self.plan is not None else None
        if index is None or self.plan is None or index >= len(self.plan.actions):
            return self._fallback()
        self._index = index + 1
        return int(self.plan.actions[index])

    def _locate(self, state: LatticeState, goal: float) -> int | None:
        """Index of ``state`` in the current plan (looked for from the expected step first)."""
        plan = self.plan
        if plan is None or goal != self._goal:
            return None
        n = len(plan.actions)
        if self._index < n and _same_configuration(plan.states[self._index], state):
            return self._index
        for i in range(n):
            if _same_configuration(plan.states[i], state):
                return i
        return None

    def _replan(self, state: LatticeState, goal: float) -> None:
        self.n_plans += 1
        self._goal = goal
        self._index = 0
        plan = self.planner.plan(goal, start=state)
        self.plan = plan if plan.found and plan.actions else None

    def _fallback(self) -> int:
        feasible = np.flatnonzero(self.base.action_masks())
        return int(feasible[0]) if feasible.size else 0

    def optimal_cost(self, theta_goal: float, start: LatticeState | None = None) -> float:
        """Optimal cost from ``start`` (default: the rest start) to ``theta_goal``, µm
        (``inf`` when there is no plan)."""
        return float(self.planner.plan(float(theta_goal), start=start).cost)


def _batch_size(observation: Any) -> int | None:
    """``None`` for an unbatched observation, else its batch size."""
    if isinstance(observation, dict):
        first = np.asarray(observation.get("observation", next(iter(observation.values()))))
        return None if first.ndim <= 1 else int(first.shape[0])
    if observation is None:
        return None
    arr = np.asarray(observation)
    return None if arr.ndim <= 1 else int(arr.shape[0])
