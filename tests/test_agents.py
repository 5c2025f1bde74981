"""Agents (issue 5): the planner as expert, Minari demonstrations, behaviour cloning, configs.

Training of every algorithm end to end, and the evaluation, are in ``test_agents_training.py``.
Datasets go to a private ``MINARI_DATASETS_PATH``; everything is seeded and small.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("minari")
pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from agents import BCConfig, BCPolicy, PlannerExpert, load_demonstrations, record_expert_dataset, train_bc
from agents.demos import INFO_KEYS, dataset_id_for
from agents.hyperparams import known_keys, load_agent_config

from repo_paths import AGENT_CONFIGS

N_EPISODES = 12


@pytest.fixture(scope="module")
def dataset(minari_root):
    return record_expert_dataset(n_episodes=N_EPISODES, seed=7, env_kwargs={"object": "b"}, progress=False)


def follow_expert(env, expert, obs, info, done=False):
    """Step the expert's actions from ``obs`` to the episode's end: observations, actions, last info."""
    observations, actions = [obs], []
    while not done:
        action = expert(obs)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        done = terminated or truncated
    return observations, actions, info


def run_expert(env, expert, seed):
    """An episode of the expert from ``env.reset(seed=seed)``."""
    return follow_expert(env, expert, *env.reset(seed=seed))


# -- expert ------------------------------------------------------------------------------------
def test_expert_reaches_every_goal_at_the_optimal_cost():
    env = gym.make("MicroHand-v0", object="b")
    expert = PlannerExpert(env)
    for seed in range(4):
        *_, info = run_expert(env, expert, seed)
        optimal = expert.optimal_cost(env.unwrapped.theta_goal)
        assert info["is_success"]
        assert info["cost_so_far"] == pytest.approx(optimal, rel=1e-9)
        assert expert.n_replans == 0


@pytest.mark.parametrize("every_step", (True, False))
def test_expert_replans_when_pushed_off_its_plan(every_step):
    env = gym.make("MicroHand-v0", object="b")
    expert = PlannerExpert(env, replan_every_step=every_step)
    obs, info = env.reset(seed=3)
    planned = expert.next_action()
    assert expert.n_plans == 1
    detour = int(next(a for a in np.flatnonzero(info["action_mask"]) if a != planned))
    obs, _, terminated, truncated, info = env.step(detour)
    _, actions, info = follow_expert(env, expert, obs, info, done=terminated or truncated)
    assert info["is_success"]
    # the closed loop plans at every step; the open loop only once more, off its plan
    assert expert.n_replans == 1 and expert.n_plans == (1 + len(actions) if every_step else 2)


def test_expert_predict_follows_stable_baselines3():
    env = gym.make("MicroHand-v0", object="b")
    expert = PlannerExpert(env)
    obs, info = env.reset(seed=1)
    action, state = expert.predict(obs, deterministic=True, action_masks=info["action_mask"])
    assert state is None and action.shape == () and info["action_mask"][int(action)]
    batched = {k: v[None] for k, v in obs.items()}
    action, _ = expert.predict(batched)
    assert action.shape == (1,)
    with pytest.raises(ValueError, match="batch of 2"):
        expert.predict({k: np.stack([v, v]) for k, v in obs.items()})


# -- demonstrations ----------------------------------------------------------------------------
def test_dataset_round_trip(dataset):
    import minari

    loaded = minari.load_dataset(dataset_id_for("b"))
    assert loaded.total_episodes == N_EPISODES
    env = gym.make("MicroHand-v0", object="b")
    expert = PlannerExpert(env)
    for episode in loaded.iterate_episodes():
        observations, actions, _ = run_expert(env, expert, 7 + int(episode.id))
        np.testing.assert_array_equal(episode.actions, actions)
        for key in observations[-1]:
            np.testing.assert_array_equal(episode.observations[key], np.stack([o[key] for o in observations]))
        assert set(episode.infos) == set(INFO_KEYS)
        assert episode.infos["action_mask"].shape == (len(actions) + 1, env.action_space.n)
        assert episode.infos["is_success"][-1] and episode.terminations[-1]


def test_dataset_metadata(dataset):
    meta = dataset.storage.metadata
    for key in ("author", "code_permalink", "algorithm_name", "description", "ref_max_score", "ref_min_score"):
        assert meta.get(key), key
    assert meta["ref_max_score"] > meta["ref_min_score"]
    assert dataset.env_spec.entry_point == "micromanip_env.envs.micro_hand:MicroHandEnv"
    env = dataset.recover_environment()
    assert env.action_space == dataset.action_space


def test_recover_environment_in_a_fresh_process(dataset, minari_root):
    script = textwrap.dedent(f"""
        import sys, minari
        dataset = minari.load_dataset({dataset.id!r})
        assert "micromanip_env" not in sys.modules  # the spec's string entry point imports it
        env = dataset.recover_environment()
        obs, info = env.reset(seed=0)
        print(type(env.unwrapped).__name__, env.action_space)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "MINARI_DATASETS_PATH": str(minari_root)})
    assert out.returncode == 0, out.stderr
    assert "MicroHandEnv Discrete(223)" in out.stdout


def test_existing_dataset_is_not_overwritten_silently(dataset):
    with pytest.raises(ValueError, match="exists"):
        record_expert_dataset(dataset.id, n_episodes=1, env_kwargs={"object": "b"}, progress=False)


def test_demonstrations_carry_feasible_masks(dataset):
    demos = load_demonstrations(dataset)
    assert len(demos) == dataset.total_steps
    assert demos.masks[np.arange(len(demos)), demos.actions].all()
    assert demos.observations["observation"].shape == (len(demos), 19)
    first = demos.episodes == 0
    np.testing.assert_allclose(demos.returns_to_go[first][0], np.sum(dataset[0].rewards), rtol=1e-5)
    np.testing.assert_allclose(demos.discounted_returns(1.0), demos.returns_to_go, rtol=1e-5, atol=1e-5)
    rewards = dataset[0].rewards
    expected = sum(r * 0.9**t for t, r in enumerate(rewards))
    assert demos.discounted_returns(0.9)[first][0] == pytest.approx(expected, rel=1e-5)


# -- behaviour cloning -------------------------------------------------------------------------
def test_bc_never_picks_an_infeasible_action_and_round_trips(dataset, tmp_path):
    demos = load_demonstrations(dataset)
    policy, history = train_bc(demos, BCConfig(hidden_sizes=(32,), epochs=5, seed=0),
                               observation_space=dataset.observation_space, progress=False)
    assert len(history["loss"]) == 5
    rng = np.random.default_rng(0)
    masks = np.zeros_like(demos.masks)
    for row in masks:
        row[rng.choice(row.size, 3, replace=False)] = 1
    actions, _ = policy.predict(demos.observations, action_masks=masks)
    assert masks[np.arange(len(masks)), actions].all()
    sampled, _ = policy.predict(demos.observations, action_masks=masks, deterministic=False)
    assert masks[np.arange(len(masks)), sampled].all()
    path = policy.save(tmp_path / "policy.pt")
    again = BCPolicy.load(path)
    np.testing.assert_array_equal(again.predict(demos.observations, action_masks=masks)[0], actions)
    single, _ = again.predict({k: v[0] for k, v in demos.observations.items()}, action_masks=masks[0])
    assert single.shape == () and int(single) == actions[0]


def test_bc_training_is_seeded(dataset):
    demos = load_demonstrations(dataset)
    config = BCConfig(hidden_sizes=(16,), epochs=3, seed=4)
    a, ha = train_bc(demos, config, progress=False)
    b, hb = train_bc(demos, config, progress=False)
    assert ha == hb
    for pa, pb in zip(a.network.parameters(), b.network.parameters(), strict=True):
        assert (pa == pb).all()


def test_bc_config_rejects_nonsense():
    with pytest.raises(ValueError, match="epochs"):
        BCConfig(epochs=0)
    with pytest.raises(ValueError, match="validation_fraction"):
        BCConfig(validation_fraction=1.0)


# -- hyper-parameter files ---------------------------------------------------------------------
def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_repository_configs_are_valid():
    for algo in ("bc", "maskable_ppo", "bc_maskable_ppo", "ppo", "dqn"):
        config = load_agent_config(AGENT_CONFIGS / f"{algo}.yml")
        assert config.algo == algo and config.env_id == "MicroHand-v0"
        assert config.env_kwargs["object"] == "b"
        if algo != "bc":
            assert config.n_timesteps <= 300_000


def test_unknown_keys_are_rejected_with_the_known_ones(tmp_path):
    path = write(tmp_path, "ppo.yml", """
        MicroHand-v0:
          n_timesteps: 1000
          policy: MultiInputPolicy
          learning_rat: 0.001
    """)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['learning_rat'\].*'learning_rate'"):
        load_agent_config(path)
    assert "n_steps" in known_keys("ppo") and "buffer_size" in known_keys("dqn")


def test_config_errors(tmp_path):
    bad_env = write(tmp_path, "dqn.yml", """
        MicroHand-v0: {n_timesteps: 100, policy: MultiInputPolicy, env_kwargs: {objet: b}}
    """)
    with pytest.raises(ValueError, match=r"objet.*known keys"):
        load_agent_config(bad_env)
    missing = write(tmp_path, "maskable_ppo.yml", "MicroHand-v0: {policy: MultiInputPolicy}\n")
    with pytest.raises(ValueError, match="n_timesteps"):
        load_agent_config(missing)
    with pytest.raises(ValueError, match="unknown algorithm 'sac'"):
        load_agent_config(missing, algo="sac")
    with pytest.raises(ValueError, match="no entry for 'Other-v0'"):
        load_agent_config(missing, env_id="Other-v0")
    code = write(tmp_path, "ppo.yml", """
        MicroHand-v0: {n_timesteps: 100, policy: MultiInputPolicy, policy_kwargs: "dict(net_arch=[8])"}
    """)
    with pytest.raises(ValueError, match="policy_kwargs must be a mapping"):
        load_agent_config(code)
    with pytest.raises(FileNotFoundError):
        load_agent_config(tmp_path / "nothing.yml")


def test_zoo_conventions_are_converted(tmp_path):
    import torch.nn as nn

    path = write(tmp_path, "custom.yml", """
        MicroHand-v0:
          n_timesteps: !!float 2e3
          policy: MultiInputPolicy
          n_envs: 2
          learning_rate: lin_1e-3
          policy_kwargs: {net_arch: [8], activation_fn: relu, features_extractor_class: bounds_scaled}
    """)
    config = load_agent_config(path, algo="ppo")
    assert config.n_timesteps == 2000 and config.n_envs == 2
    schedule = config.hyperparams["learning_rate"]
    assert math.isclose(schedule(1.0), 1e-3) and math.isclose(schedule(0.5), 5e-4)
    assert config.hyperparams["policy_kwargs"]["activation_fn"] is nn.ReLU
    assert config.hyperparams["policy_kwargs"]["features_extractor_class"].__name__ == "BoundsScaledExtractor"
