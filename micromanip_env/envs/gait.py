"""``MicroHandGait-v0``: ``MicroHand-v0`` with goals that need finger gaiting.

With ``MicroHand-v0``'s goals in ``(−π, π)`` the optimal plan of nearly every goal is attach,
attach, lift, rotate toward the goal: no finger gait. ``MicroHandGait-v0`` draws ``θ_goal``
uniformly in ``±4π`` (two turns either way), where most optimal plans hold one gait or more
(22–30 actions on average on the built-ins, at most 75 measured on ``c``), and truncates
episodes after :data:`GAIT_EPISODE_STEPS` steps, about three times the longest optimal plan.
Every other field is ``MicroHand-v0``'s; an optimal plan of ``planner.StableRotationPlanner``
runs verbatim in it.

The two task fields are defaults that lie *under* what the caller says: a config mapping or a
keyword naming ``goal_range`` or ``max_episode_steps`` sets it; a YAML path gives the other
fields (its goal range and episode length are replaced by the task's unless given as
keywords); a :class:`MicroHandConfig` is complete and taken as it is (with the keywords).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .config import MicroHandConfig
from .micro_hand import MicroHandEnv
from .vector import MicroHandVectorEnv

__all__ = ["GAIT_DEFAULTS", "GAIT_EPISODE_STEPS", "GAIT_GOAL_BOUND", "MicroHandGaitEnv", "MicroHandGaitVectorEnv",
           "gait_config"]

#: goals are drawn uniformly in ``±GAIT_GOAL_BOUND``, rad (two turns)
GAIT_GOAL_BOUND = 4 * math.pi
#: episode length: about 3× the longest optimal plan to goals in ±4π on a, b, c (75 actions)
GAIT_EPISODE_STEPS = 240
#: the fields the task sets
GAIT_DEFAULTS: dict[str, Any] = {"goal_range": (-GAIT_GOAL_BOUND, GAIT_GOAL_BOUND),
                                 "max_episode_steps": GAIT_EPISODE_STEPS}


def gait_config(config: MicroHandConfig | Mapping[str, Any] | str | Path | None,
                overrides: Mapping[str, Any], defaults: Mapping[str, Any] = GAIT_DEFAULTS) -> MicroHandConfig:
    """The configuration of a task whose ``defaults`` lie under ``config`` (a mapping) and the
    keyword ``overrides`` (see the module docstring)."""
    if config is None or isinstance(config, Mapping):
        if config is not None:
            MicroHandConfig.check_keys(config)
        merged = {**defaults, **dict(config or {})}
        return MicroHandConfig.resolve(merged, overrides)
    if isinstance(config, MicroHandConfig):
        return config.replace(**dict(overrides))
    base = MicroHandConfig.resolve(config, {})
    return base.replace(**{**defaults, **dict(overrides)})


class MicroHandGaitEnv(MicroHandEnv):
    """``MicroHandGait-v0``: :class:`MicroHandEnv` with goals uniform in ``±4π`` and
    :data:`GAIT_EPISODE_STEPS` steps an episode (the module docstring has the details).

    >>> import gymnasium as gym
    >>> env = gym.make("MicroHandGait-v0", object="b")
    >>> env.unwrapped.config.goal_range, env.unwrapped.config.max_episode_steps
    ((-12.566370614359172, 12.566370614359172), 240)
    """

    def __init__(self, render_mode: str | None = None,
                 config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None, **overrides: Any) -> None:
        super().__init__(render_mode, gait_config(config, overrides))


class MicroHandGaitVectorEnv(MicroHandVectorEnv):
    """The batched ``MicroHandGait-v0`` (``gym.make_vec(..., vectorization_mode="vector_entry_point")``):
    :class:`MicroHandVectorEnv` over the task's configuration."""

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 config: MicroHandConfig | Mapping[str, Any] | str | Path | None = None,
                 max_episode_steps: int | None = None, threads: int = 1, **overrides: Any) -> None:
        super().__init__(num_envs, render_mode, gait_config(config, overrides),
                         max_episode_steps=max_episode_steps, threads=threads)
