"""A stable-baselines3 ``VecEnv`` over the batched environments, and batched greedy evaluation.

:class:`BatchedVecEnv` wraps ``gym.make_vec(env_id, num_envs=N, vectorization_mode=
"vector_entry_point", ...)`` (one numba call steps all ``N`` copies,
:class:`~micromanip_env.envs.vector.MicroHandVectorEnv`) in SB3's interface. It plays the
episodes of ``make_vec_env(env_id, n_envs=N, seed=s, vec_env_cls=DummyVecEnv)``: copy ``i``
is seeded with ``s + i`` at the first reset and draws its later goals from its own generator;
a finished copy is reset in the same step (SB3's convention), its last observation in
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` set as ``DummyVecEnv``
sets it; ``info["episode"]`` carries the return and length as the ``Monitor`` wrapper does.
Same seed, same transitions: a training on it learns what one on ``DummyVecEnv`` learns
(``tests/test_agents_vec_env.py`` compares the networks after a short training).

:func:`evaluate_batched` runs a ``predict``-able model greedily on every goal of a
:class:`~agents.evaluation.GoalSet` at once (one copy per goal, one batched forward a step)
and gives the :class:`~agents.evaluation.EvalRow` that :func:`~agents.evaluation.evaluate_policy`
gives one episode after the other.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from .evaluation import _REWARD_KEYS, EVAL_OVERRIDES, LONG_EPISODE_IDS, EpisodeResult, EvalRow, GoalSet, summarise

__all__ = ["BATCHED_IDS", "BatchedVecEnv", "evaluate_batched", "make_batched_eval_env", "run_batched"]

#: ids whose vector env plays the single environment's episodes copy by copy (the parts task
#: draws a part per copy and is not among them)
BATCHED_IDS = ("MicroHand-v0", "MicroHandSparse-v0", "MicroHandGait-v0")


def _check_id(env_id: str) -> None:
    if env_id not in BATCHED_IDS:
        raise ValueError(f"env_id {env_id!r} has no batched SB3 environment; accepted: {list(BATCHED_IDS)}")


def _make_vector(env_id: str, num_envs: int, env_kwargs: Mapping[str, Any]) -> Any:
    import gymnasium as gym

    import micromanip_env  # noqa: F401  (registers the environments)

    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **dict(env_kwargs))


def _rows(obs: Mapping[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    return {k: v[i].copy() for k, v in obs.items()}


def _vec_env_class() -> type:  # noqa: C901 - one class body (its methods count here), built on first use
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class _BatchedVecEnv(VecEnv):
        def __init__(self, env_id: str, n_envs: int, env_kwargs: Mapping[str, Any] | None = None) -> None:
            _check_id(env_id)
            if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
                raise ValueError(f"n_envs must be an integer ≥ 1, got {n_envs!r}")
            self.env_id = env_id
            self.venv = _make_vector(env_id, n_envs, env_kwargs or {})
            super().__init__(n_envs, self.venv.single_observation_space, self.venv.single_action_space)
            self._actions: np.ndarray | None = None
            self._returns = np.zeros(n_envs)
            self._lengths = np.zeros(n_envs, dtype=np.int64)
            self._t0 = time.time()

        # -- SB3 interface ---------------------------------------------------------------
        def reset(self) -> dict[str, np.ndarray]:
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, _ = self.venv.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            self.reset_infos = [{} for _ in range(self.num_envs)]
            self._returns[:] = 0.0
            self._lengths[:] = 0
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions).reshape(self.num_envs).astype(np.int64, copy=False)

        def step_wait(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict[str, Any]]]:
            assert self._actions is not None, "step_async first"
            obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
            dones = terminated | truncated
            self._returns += rewards
            self._lengths += 1
            out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            ended = np.flatnonzero(dones)
            if ended.size:
                now = round(time.time() - self._t0, 6)
                for i in ended.tolist():
                    out[i] = {"terminal_observation": _rows(obs, i),
                              "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                              "is_success": bool(infos["is_success"][i]),
                              "episode": {"r": round(float(self._returns[i]), 6), "l": int(self._lengths[i]),
                                          "t": now}}
                fresh, _ = self.venv.reset(options={"reset_mask": dones})
                for key, value in obs.items():
                    value[ended] = fresh[key][ended]
                self._returns[ended] = 0.0
                self._lengths[ended] = 0
            return obs, rewards.astype(np.float32), dones, out

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            value = getattr(self.venv, attr_name)
            return [value for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            raise AttributeError(f"BatchedVecEnv does not set attributes of its copies ({attr_name!r})")

        def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
            if method_name == "action_masks":
                masks = self.venv.action_masks()
                return [masks[i] for i in self._get_indices(indices)]
            raise AttributeError(f"BatchedVecEnv has no per-copy method {method_name!r}; it has 'action_masks'")

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

        def has_attr(self, attr_name: str) -> bool:
            return attr_name == "action_masks" or hasattr(self.venv, attr_name)

        def action_masks(self) -> np.ndarray:
            return self.venv.action_masks()

    _BatchedVecEnv.__name__ = _BatchedVecEnv.__qualname__ = "BatchedVecEnv"
    _BatchedVecEnv.__doc__ = __doc__
    return _BatchedVecEnv


_CLASS: type | None = None


def BatchedVecEnv(env_id: str, n_envs: int, env_kwargs: Mapping[str, Any] | None = None) -> Any:  # noqa: N802
    """An SB3 ``VecEnv`` of ``n_envs`` batched copies of ``env_id`` (see the module docstring).

    :param env_id: one of :data:`BATCHED_IDS`.
    :param n_envs: number of copies (≥ 1).
    :param env_kwargs: keyword arguments of the environment (as for ``gym.make``).
    """
    global _CLASS
    if _CLASS is None:
        _CLASS = _vec_env_class()
    return _CLASS(env_id, n_envs, env_kwargs)


def make_batched_eval_env(env_id: str, num_envs: int, env_kwargs: Mapping[str, Any] | None = None) -> Any:
    """The batched twin of :func:`agents.evaluation.make_eval_env`: ``num_envs`` copies of the
    evaluation environment of an agent trained with ``env_kwargs``."""
    _check_id(env_id)
    kwargs = {k: v for k, v in dict(env_kwargs or {}).items() if k not in _REWARD_KEYS}
    kwargs.update(EVAL_OVERRIDES)
    if env_id in LONG_EPISODE_IDS:
        kwargs.pop("max_episode_steps")
    return _make_vector(env_id, num_envs, kwargs)


def evaluate_batched(model: Any, venv: Any, goals: GoalSet, agent: str, algo: str, masked: bool = True,
                     train_steps: int = 0, train_seconds: float = math.nan, demo_steps: int = 0) -> EvalRow:
    """Greedy episodes of ``model`` on every goal of ``goals`` at once.

    :param model: has ``predict(obs, deterministic=True[, action_masks=...])`` over a batch.
    :param venv: a vector env of ``len(goals)`` copies (:func:`make_batched_eval_env`).
    :param masked: pass the action masks to ``predict``.
    :return: the row :func:`agents.evaluation.evaluate_policy` gives (copy ``i`` is reset with
        seed ``goals.seed + i`` and goal ``goals.goals[i]``).
    """
    t0 = time.perf_counter()
    results = run_batched(model, venv, goals, masked)
    return summarise(agent, algo, results, time.perf_counter() - t0, train_steps, train_seconds, demo_steps)


def run_batched(model: Any, venv: Any, goals: GoalSet, masked: bool = True) -> list[EpisodeResult]:
    """The :class:`~agents.evaluation.EpisodeResult` of every goal, as
    :func:`agents.evaluation.run_policy` gives them, from one batched run (see
    :func:`evaluate_batched`)."""
    n = len(goals)
    if venv.num_envs != n:
        raise ValueError(f"the vector env must have one copy per goal ({n}), got num_envs={venv.num_envs}")
    obs, infos = venv.reset(seed=[goals.seed + i for i in range(n)],
                            options={"theta_goal": np.asarray(goals.goals, dtype=np.float64)})
    masks = infos["action_mask"]
    live = np.ones(n, dtype=bool)
    success = np.zeros(n, dtype=bool)
    cost = np.zeros(n)
    length = np.zeros(n, dtype=np.int64)
    while live.any():
        if masked:
            actions, _ = model.predict(obs, deterministic=True, action_masks=masks)
        else:
            actions, _ = model.predict(obs, deterministic=True)
        actions = np.asarray(actions, dtype=np.int64).reshape(n)
        actions[~live] = 0  # ignored: those copies are being reset
        obs, _, terminated, truncated, infos = venv.step(actions)
        masks = infos["action_mask"]
        length[live] += 1
        ended = live & (terminated | truncated)
        success[ended] = infos["is_success"][ended]
        cost[ended] = infos["cost_so_far"][ended]
        live &= ~ended
    return [EpisodeResult(bool(success[i]), float(cost[i]), int(length[i]), goals.optimal_costs[i])
            for i in range(n)]
