"""Seeded random rollouts of an environment over its feasible actions (``info["action_mask"]``)."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np


def random_masked_events(env: gym.Env, seed: int, n_steps: int) -> Iterator[tuple]:
    """``env.reset(seed=seed)``, then ``n_steps`` steps, each a uniform ``rng.choice`` over the
    feasible actions with ``rng = np.random.default_rng(seed)``; after an episode's end a reset
    without a seed. Yields ``("reset", obs, info)`` after every reset and
    ``("step", before, action, obs, reward, terminated, truncated, info)`` after every step."""
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    yield "reset", obs, info
    for _ in range(n_steps):
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        before = obs
        obs, reward, terminated, truncated, info = env.step(action)
        yield "step", before, action, obs, reward, terminated, truncated, info
        if terminated or truncated:
            obs, info = env.reset()
            yield "reset", obs, info


def masked_steps(env: gym.Env, seed: int, n_steps: int) -> Iterator[tuple]:
    """Every step of :func:`random_masked_events`: ``(before, action, obs, reward, terminated,
    truncated, info)``."""
    return (event[1:] for event in random_masked_events(env, seed, n_steps) if event[0] == "step")


def masked_rollout(env: gym.Env, seed: int, n_steps: int) -> list[tuple]:
    """The whole of :func:`random_masked_events`, in order: ``(obs, info)`` for every reset,
    ``(obs, reward, terminated, truncated, info)`` for every step."""
    return [event[1:] if event[0] == "reset" else event[3:] for event in random_masked_events(env, seed, n_steps)]
