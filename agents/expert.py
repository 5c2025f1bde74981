"""The optimal planner as a closed-loop expert policy of ``MicroHand-v0`` (DESIGN §5).

:class:`PlannerExpert` is bound to one environment. At every call it reads the environment's
current lattice configuration and goal; while the configuration is one of its plan's, it
returns the plan's next action, otherwise (a new episode, another goal, or a state the plan
does not visit because someone else acted or a disturbance struck: a contact slipped, a finger
was lost) it plans again from where the environment is. With ``observe="observation"`` it
reads the configuration from the observation it is given instead
(:meth:`~micromanip_env.envs.MicroHandEnv.estimate_state`), so observation noise reaches it.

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

__all__ = ["OBSERVE_MODES", "PlannerExpert", "unwrap_microhand"]

#: where the expert reads the configuration it plans from
OBSERVE_MODES = ("state", "observation")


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
    :param observe: ``"state"`` (default): plan from the environment's true configuration;
        ``"observation"``: from the configuration the observation passed to each call shows
        (the nearest lattice configuration under observation noise).

    Calling the expert, ``expert(obs)``, returns the action as an ``int`` (the Minari
    ``expert_policy`` convention); :meth:`predict` follows stable-baselines3. With
    ``observe="state"`` ``obs`` is not needed (the state is read from the bound environment)
    and only checked for a batch of one. When no plan exists from the current configuration
    (none at all, the planner's budget ran out, or an observed configuration is not a valid
    start) the expert falls back to the lowest-numbered feasible action.

    With ``replan_every_step=True`` (the default) the expert plans again at every call from
    wherever the hand is (a closed loop: a disturbance, another agent's action or observation
    noise never leaves it following a stale plan; each query takes about a millisecond on the
    built-ins); with ``False`` it follows its plan while the state is one of the plan's and plans
    again only when the state leaves it.

    Counters: :attr:`n_plans` (planner calls), :attr:`n_replans` (calls made because the
    state left the current plan) and :attr:`n_no_plan` (calls that found no plan).
    """

    def __init__(self, env: gym.Env, planner: Any | None = None, replan_every_step: bool = True,
                 observe: str = "state") -> None:
        if not isinstance(replan_every_step, bool):
            raise TypeError(f"replan_every_step must be a bool, got {type(replan_every_step).__name__}")
        if observe not in OBSERVE_MODES:
            raise ValueError(f"observe must be one of {OBSERVE_MODES}, got {observe!r}")
        self.replan_every_step = replan_every_step
        self.env = env
        self.observe = observe
        self.base = unwrap_microhand(env)
        if planner is None:
            from planner import StableRotationPlanner

            planner = StableRotationPlanner(self.base.model, w_rot=self.base.config.w_rot,
                                            detours=self.base.config.detours)
        self.planner = planner
        self.plan: Any | None = None
        self.n_plans = 0
        self.n_replans = 0
        self.n_no_plan = 0
        self._goal = math.nan
        self._index = 0

    # -- policy interface --------------------------------------------------------------------
    def __call__(self, obs: Any = None) -> int:
        """The expert's next action in the bound environment."""
        return self.next_action(obs)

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
        if batched == 1 and isinstance(observation, dict):
            observation = {key: np.asarray(value)[0] for key, value in observation.items()}
        action = self.next_action(observation)
        if batched is None:
            return np.asarray(action, dtype=np.int64), None
        return np.asarray([action], dtype=np.int64), None

    def reset(self) -> None:
        """Forget the current plan (the next call plans from scratch)."""
        self.plan = None
        self._goal = math.nan
        self._index = 0

    # -- planning ----------------------------------------------------------------------------
    def next_action(self, obs: Any = None) -> int:
        """The next action: plan from the current configuration (every call, or when it left
        the plan).

        :param obs: the current observation (needed with ``observe="observation"``).
        """
        goal = self.base.theta_goal
        if self.observe == "state":
            state = self.base.state
        elif obs is None:
            raise ValueError("PlannerExpert(observe='observation') needs the current observation")
        else:
            state = self.base.estimate_state(obs)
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
        try:
            plan = self.planner.plan(goal, start=state)
        except ValueError:  # an observed configuration that is no valid start
            plan = None
        if plan is None or not plan.found:
            self.n_no_plan += 1
        self.plan = plan if plan is not None and plan.found and plan.actions else None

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
