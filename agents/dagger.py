"""DAgger: behaviour cloning on the states the learner visits, labelled by the planner.

The convention of the ``imitation`` package's ``SimpleDAggerTrainer`` (Ross et al., 2011):
round 0 is the expert's own demonstrations; every later round rolls out a mixture policy
(the expert's action with probability ``β``, else the current learner's greedy masked
action), labels *every* visited state with the expert's action (the closed-loop planner
answers from any state, :class:`~agents.expert.PlannerExpert`), adds those transitions to the
aggregate and trains the learner again on all of it. ``β`` follows imitation's linear
schedule, ``β_r = max(0, 1 − r / rampdown_rounds)``.

The learner is a :class:`~agents.bc.BCPolicy`. As imitation's trainer does, every later round
continues training the current policy on the whole aggregate (``round_epochs`` epochs; with
``round_epochs=None`` each round trains a new policy from the seed for the full
``BCConfig.epochs``). Same seed, same result: the rollouts are reset with seeds
``seed_base + episode counter`` and ``β``'s draws come from ``default_rng(seed)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .bc import BCConfig, BCPolicy, train_bc
from .demos import Demonstrations

__all__ = ["DaggerConfig", "aggregate", "dagger", "rollout_labelled"]


@dataclass(frozen=True)
class DaggerConfig:
    """Rounds of DAgger.

    :param rounds: rounds after the expert's own demonstrations (≥ 1).
    :param episodes_per_round: learner episodes rolled out and labelled per round (≥ 1).
    :param max_steps: steps of a rollout at most (the learner may dither for the whole episode;
        the labels of its first steps are the useful ones), ≥ 1.
    :param rampdown_rounds: ``β`` falls linearly to 0 over this many rounds (≥ 1; 1: the
        learner alone from round 1).
    :param seed_base: reset seed of the first rollout episode (later ones count up).
    :param round_epochs: epochs of each later round, continuing the current policy (≥ 1), or
        ``None``: a new policy trained from the seed for ``BCConfig.epochs`` every round.
    """

    rounds: int = 3
    episodes_per_round: int = 200
    max_steps: int = 60
    rampdown_rounds: int = 1
    seed_base: int = 1_000_000
    round_epochs: int | None = 10

    def __post_init__(self) -> None:
        for name in ("rounds", "episodes_per_round", "max_steps", "rampdown_rounds", "round_epochs"):
            value = getattr(self, name)
            if name == "round_epochs" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"DaggerConfig.{name} must be an integer ≥ 1, got {value!r}")

    def beta(self, round_index: int) -> float:
        """imitation's ``LinearBetaSchedule``: the expert's share in round ``round_index``."""
        return max(0.0, 1.0 - round_index / self.rampdown_rounds)


def rollout_labelled(env: Any, expert: Callable[[Any], int], policy: BCPolicy, n_episodes: int, *, beta: float,
                     seed_base: int, max_steps: int, rng: np.random.Generator,
                     first_episode: int = 0) -> Demonstrations:
    """``n_episodes`` episodes of the mixture policy, every state labelled with the expert's action.

    :param env: the task's training environment (reset with seed ``seed_base + i``).
    :param expert: ``expert(obs) -> action``, bound to ``env`` (it reads ``env``'s state).
    :param policy: the learner (greedy, masked).
    :param beta: probability that the expert's action is the one executed.
    :param first_episode: index given to the first episode (``Demonstrations.episodes``).
    """
    keys: list[str] | None = None
    obs_rows: dict[str, list[np.ndarray]] = {}
    actions: list[int] = []
    masks: list[np.ndarray] = []
    episodes: list[int] = []
    for i in range(n_episodes):
        obs, info = env.reset(seed=seed_base + i)
        if keys is None:
            keys = sorted(obs)
            obs_rows = {k: [] for k in keys}
        for _ in range(max_steps):
            mask = np.asarray(info["action_mask"])
            label = int(expert(obs))
            for k in keys:
                obs_rows[k].append(np.asarray(obs[k], dtype=np.float32).copy())
            actions.append(label)
            masks.append(mask.astype(np.int8).copy())
            episodes.append(first_episode + i)
            act = label if rng.random() < beta else int(policy.predict(obs, action_masks=mask)[0])
            obs, _, terminated, truncated, info = env.step(act)
            if terminated or truncated:
                break
    assert keys is not None
    n = len(actions)
    return Demonstrations({k: np.stack(v) for k, v in obs_rows.items()}, np.asarray(actions, dtype=np.int64),
                          np.stack(masks), np.zeros(n, dtype=np.float32), np.asarray(episodes, dtype=np.int64))


def aggregate(a: Demonstrations, b: Demonstrations) -> Demonstrations:
    """``a`` then ``b`` (``b``'s episode indices shifted past ``a``'s)."""
    if sorted(a.observations) != sorted(b.observations) or a.masks.shape[1] != b.masks.shape[1]:
        raise ValueError("the two sets of transitions have different observation keys or action spaces")
    shift = int(a.episodes.max()) + 1 if len(a) else 0
    return Demonstrations({k: np.concatenate([a.observations[k], b.observations[k]]) for k in a.observations},
                          np.concatenate([a.actions, b.actions]), np.concatenate([a.masks, b.masks]),
                          np.concatenate([a.rewards, b.rewards]), np.concatenate([a.episodes, b.episodes + shift]))


def dagger(env: Any, expert: Callable[[Any], int], demos: Demonstrations, bc_config: BCConfig,
           config: DaggerConfig | None = None, *, observation_space: Any | None = None,
           after_round: Callable[[int, BCPolicy, dict[str, Any]], None] | None = None,
           progress: bool = False) -> tuple[BCPolicy, list[dict[str, Any]]]:
    """DAgger from ``demos`` (round 0) on ``env`` with ``expert`` labelling (module docstring).

    :param after_round: ``callable(round, policy, record)`` after each round's training (to
        evaluate or save it).
    :return: the last round's policy and one record per round (transitions, labelled steps,
        ``β``, validation accuracy, seconds).
    """
    config = config or DaggerConfig()
    rng = np.random.default_rng(bc_config.seed)
    t0 = time.perf_counter()
    policy, history = train_bc(demos, bc_config, observation_space=observation_space, progress=progress)
    records = [{"round": 0, "beta": 1.0, "transitions": len(demos), "labelled": len(demos),
                "val_accuracy": history["val_accuracy"][-1], "seconds": time.perf_counter() - t0}]
    if after_round is not None:
        after_round(0, policy, records[-1])
    data = demos
    for r in range(1, config.rounds + 1):
        beta = config.beta(r)
        fresh = rollout_labelled(env, expert, policy, config.episodes_per_round, beta=beta,
                                 seed_base=config.seed_base + (r - 1) * config.episodes_per_round,
                                 max_steps=config.max_steps, rng=rng)
        data = aggregate(data, fresh)
        if config.round_epochs is None:
            policy, history = train_bc(data, bc_config, observation_space=observation_space, progress=progress)
        else:
            policy, history = train_bc(data, replace(bc_config, epochs=config.round_epochs),
                                       observation_space=observation_space, progress=progress, init=policy)
        records.append({"round": r, "beta": beta, "transitions": len(data), "labelled": len(fresh),
                        "val_accuracy": history["val_accuracy"][-1],
                        "seconds": time.perf_counter() - t0})
        if after_round is not None:
            after_round(r, policy, records[-1])
    return policy, records
