"""The environment's step kernels against their reference twin, :class:`LatticeRules`.

Seeded random rollouts (legal and illegal actions, both reset goals and goals inside the
lattice) compare, at every step, the mask, the legality of every action, the next
configuration and the cost.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from micromanip_env.envs import MicroHandEnv
from micromanip_env.envs.engine import LatticeEngine
from micromanip_env.lattice import ROTATE_TO_GOAL, IllegalActionError

from env_arrays import kernel_arrays

OBJECTS = ("square120", "a", "b", "c")


def _rollout_compare(env: MicroHandEnv, rng: np.random.Generator, n_steps: int) -> int:
    rules = env.rules
    goal = env.theta_goal
    compared = 0
    for _ in range(n_steps):
        state = env.state
        mask = env.action_masks()
        assert mask.dtype == np.int8
        np.testing.assert_array_equal(mask, rules.action_mask(state, goal))
        legal = np.flatnonzero(mask)
        if len(legal) == 0:
            break
        # every action: legal in the kernel mask iff the reference applies it
        if rng.random() < 0.3:
            illegal = np.flatnonzero(mask == 0)
            if len(illegal):
                a = int(rng.choice(illegal))
                with pytest.raises(IllegalActionError):
                    rules.apply(state, a, goal)
        a = int(rng.choice(legal))
        ref_state, ref_cost = rules.apply(state, a, goal)
        _, _, terminated, _, info = env.step(a)
        assert env.state == ref_state, (a, state)
        assert info["step_cost"] == ref_cost
        assert info["contacts"] == ref_state.contacts
        assert info["resting"] == ref_state.resting
        present = tuple(j for j in ref_state.contacts if j is not None)
        expected_q = env.model.grasp_quality(ref_state.contacts) if len(present) >= 2 else -math.inf
        assert info["grasp_quality"] == pytest.approx(expected_q, rel=1e-12, abs=1e-12)
        compared += 1
        if terminated:
            break
    return compared


@pytest.mark.parametrize("name", OBJECTS)
def test_kernel_matches_reference_rules(name: str) -> None:
    env = MicroHandEnv(object=name, infeasible_action="noop", max_episode_steps=10_000)
    rng = np.random.default_rng(2024)
    compared = 0
    for episode in range(12):
        if episode % 3 == 0:  # a goal on the lattice: rotate-to-goal stops on a lattice step
            goal = env.model.dtheta * int(rng.integers(-4, 5))
            env.reset(seed=episode, options={"theta_goal": float(np.clip(goal, -math.pi, math.pi))})
        else:
            env.reset(seed=episode)
        compared += _rollout_compare(env, rng, 150)
    assert compared > 300


def test_every_action_legality_matches_reference() -> None:
    env = MicroHandEnv(object="b", max_episode_steps=10_000)
    rng = np.random.default_rng(7)
    env.reset(seed=3)
    for _ in range(40):
        state, goal = env.state, env.theta_goal
        mask = env.action_masks()
        for a in range(env.action_space.n):
            assert bool(mask[a]) == env.rules.is_legal(state, a, goal), a
        legal = np.flatnonzero(mask)
        if len(legal) == 0:
            break
        env.step(int(rng.choice(legal)))


def test_state_round_trip() -> None:
    env = MicroHandEnv(object="b")
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(30):
        state = env.state
        st, fs = kernel_arrays(state, env.theta_goal)
        assert LatticeEngine.to_state(st, fs) == state
        np.testing.assert_array_equal(st[:8], env._st[:8])
        legal = np.flatnonzero(env.action_masks())
        if len(legal) == 0:
            break
        env.step(int(rng.choice(legal)))


def test_rotate_toward_goal_stops_exactly_at_goal() -> None:
    env = MicroHandEnv(object="b", max_episode_steps=10_000)
    rng = np.random.default_rng(11)
    reached = 0
    for seed in range(30):
        env.reset(seed=seed)
        for _ in range(200):
            mask = env.action_masks()
            if mask[ROTATE_TO_GOAL]:
                _, _, terminated, _, info = env.step(ROTATE_TO_GOAL)
                if info["theta"] == env.theta_goal:
                    assert info["is_success"] and terminated
                    reached += 1
                    break
                continue
            legal = np.flatnonzero(mask)
            if len(legal) == 0:
                break
            _, _, terminated, truncated, _ = env.step(int(rng.choice(legal)))
            if terminated or truncated:
                break
    assert reached > 0
