"""DAgger (agents.dagger): labels, aggregation, β schedule, seeding; a tiny run on MicroHand-v0."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("torch")

import itertools

from agents.bc import BCConfig
from agents.dagger import DaggerConfig, aggregate, dagger, rollout_labelled
from agents.expert import PlannerExpert

ENV = {"object": "b", "max_episode_steps": 12}


@pytest.fixture(scope="module")
def setting():
    env = gym.make("MicroHand-v0", **ENV)
    expert = PlannerExpert(env)
    demos = rollout_labelled(env, expert, None, 6, beta=1.0, seed_base=0, max_steps=12,
                             rng=np.random.default_rng(0))
    return env, expert, demos


def test_expert_rollouts_are_the_planner_episodes(setting):
    _env, _expert, demos = setting
    assert len(np.unique(demos.episodes)) == 6
    assert np.all(demos.masks[np.arange(len(demos)), demos.actions] == 1)  # every label is feasible
    # β = 1 runs the expert's actions: each episode reaches its goal in the plan's few steps
    lengths = np.bincount(demos.episodes)
    assert np.all((lengths >= 3) & (lengths <= 12)), lengths


def test_aggregate_appends_and_shifts_episodes(setting):
    _, _, demos = setting
    both = aggregate(demos, demos)
    assert len(both) == 2 * len(demos)
    assert both.episodes.max() == 2 * demos.episodes.max() + 1
    np.testing.assert_array_equal(both.actions[len(demos):], demos.actions)
    for key in demos.observations:
        assert both.observations[key].shape[0] == 2 * len(demos)


def test_beta_schedule_and_bad_config():
    config = DaggerConfig(rampdown_rounds=4)
    assert [config.beta(r) for r in range(6)] == [1.0, 0.75, 0.5, 0.25, 0.0, 0.0]
    assert DaggerConfig().beta(1) == 0.0
    assert DaggerConfig(round_epochs=None).round_epochs is None
    for field in ("rounds", "episodes_per_round", "max_steps", "rampdown_rounds", "round_epochs"):
        with pytest.raises(ValueError, match=f"DaggerConfig.{field} must be an integer ≥ 1, got 0"):
            DaggerConfig(**{field: 0})


def test_dagger_rounds_label_the_learner_states_and_are_seeded(setting):
    env, expert, demos = setting
    bc = BCConfig(hidden_sizes=(16,), epochs=2, batch_size=32, seed=3)
    config = DaggerConfig(rounds=2, episodes_per_round=3, max_steps=6)
    seen = []
    policy, records = dagger(env, expert, demos, bc, config, observation_space=env.observation_space,
                             after_round=lambda r, p, rec: seen.append(r))
    assert seen == [0, 1, 2] and [r["round"] for r in records] == [0, 1, 2]
    assert records[0]["transitions"] == len(demos)
    for before, after in itertools.pairwise(records):
        assert after["transitions"] == before["transitions"] + after["labelled"] and after["labelled"] >= 3
    again, _ = dagger(env, expert, demos, bc, config, observation_space=env.observation_space)
    a, b = policy.network.state_dict(), again.network.state_dict()
    assert len(a) >= 2 and all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    _fresh, records = dagger(env, expert, demos, bc, DaggerConfig(rounds=1, episodes_per_round=2, max_steps=4,
                                                                 round_epochs=None))
    assert len(records) == 2 and records[1]["transitions"] > len(demos)
    with pytest.raises(ValueError, match="cannot continue"):
        from agents.bc import train_bc

        other = rollout_labelled(gym.make("MicroHand-v0", object="a", max_episode_steps=4), lambda obs: 0, None, 1,
                                 beta=1.0, seed_base=0, max_steps=2, rng=np.random.default_rng(0))
        train_bc(other, bc, init=policy, progress=False)
