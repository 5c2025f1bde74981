"""The SB3 ``VecEnv`` over the batched environments: the same transitions as ``DummyVecEnv``,
the same training from a seed, the same greedy evaluation in one batch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from agents.evaluation import GoalSet, evaluate_policy, make_eval_env
from agents.hyperparams import load_agent_config
from agents.runs import policy_of
from agents.training import train
from agents.vec_env import BatchedVecEnv, evaluate_batched, make_batched_eval_env

GAIT = {"object": "b", "max_episode_steps": 24}  # short episodes: many resets in a few steps
PPO = {"n_timesteps": 256, "policy": "MultiInputPolicy", "n_envs": 4, "n_steps": 32, "batch_size": 64,
       "n_epochs": 2, "env_kwargs": GAIT, "eval_freq": 128, "eval_episodes": 3, "checkpoint_freq": 256,
       "policy_kwargs": {"net_arch": [32], "features_extractor_class": "bounds_scaled"}}


def _dummy(env_id, n, kwargs, seed):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    return make_vec_env(env_id, n_envs=n, seed=seed, env_kwargs=dict(kwargs), vec_env_cls=DummyVecEnv)


@pytest.mark.parametrize("env_id", ["MicroHand-v0", "MicroHandGait-v0"])
def test_batched_vec_env_plays_the_dummy_vec_env_transitions(env_id):
    n, seed = 5, 11
    kwargs = {"object": "b", "max_episode_steps": 9}
    dummy, batched = _dummy(env_id, n, kwargs, seed), BatchedVecEnv(env_id, n, kwargs)
    batched.seed(seed)
    obs_d, obs_b = dummy.reset(), batched.reset()
    rng = np.random.default_rng(0)
    compared = ends = 0
    for _ in range(60):
        for key in obs_d:
            np.testing.assert_array_equal(obs_d[key], obs_b[key])
        masks_d = np.stack(dummy.env_method("action_masks"))
        masks_b = np.stack(batched.env_method("action_masks"))
        np.testing.assert_array_equal(masks_d, masks_b)
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks_d])
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        obs_b, rew_b, done_b, info_b = batched.step(actions)
        np.testing.assert_array_equal(rew_d, rew_b)
        np.testing.assert_array_equal(done_d, done_b)
        assert rew_b.dtype == rew_d.dtype
        for i in np.flatnonzero(done_d).tolist():
            assert info_d[i]["TimeLimit.truncated"] == info_b[i]["TimeLimit.truncated"]
            assert info_d[i]["episode"]["r"] == info_b[i]["episode"]["r"]
            assert info_d[i]["episode"]["l"] == info_b[i]["episode"]["l"]
            for key in obs_d:
                np.testing.assert_array_equal(info_d[i]["terminal_observation"][key],
                                              info_b[i]["terminal_observation"][key])
            ends += 1
        compared += n
    assert compared == 300 and ends >= 20  # 9-step episodes: every copy ends several times


def test_training_on_the_batched_env_learns_what_dummy_vec_env_learns(tmp_path):
    import yaml

    path = tmp_path / "maskable_ppo.yml"
    path.write_text(yaml.safe_dump({"MicroHandGait-v0": PPO}))
    config = load_agent_config(path)
    assert config.vec_env == "batched"  # the default where the id has a batched twin
    params = {}
    for mode in ("dummy", "batched"):
        result = train(dataclasses.replace(config, vec_env=mode), seed=5, out=tmp_path / mode, progress=False)
        from sb3_contrib import MaskablePPO

        params[mode] = MaskablePPO.load(result.run_dir / "model.zip", device="cpu").policy.state_dict()
        assert result.train_steps == 256
    assert len(params["dummy"]) >= 6
    for key, value in params["dummy"].items():
        assert np.array_equal(value.numpy(), params["batched"][key].numpy()), key


def test_batched_evaluation_gives_the_sequential_row():
    from sb3_contrib import MaskablePPO

    kwargs = {"object": "b"}
    env = make_eval_env("MicroHandGait-v0", kwargs)
    goals = GoalSet.draw(env, 4, seed=3)
    model = MaskablePPO("MultiInputPolicy", BatchedVecEnv("MicroHandGait-v0", 2, kwargs), seed=0, device="cpu",
                        policy_kwargs={"net_arch": [16]})
    sequential = evaluate_policy(policy_of(model, "maskable_ppo"), env, goals, "a", "maskable_ppo")
    batched = evaluate_batched(model, make_batched_eval_env("MicroHandGait-v0", 4, kwargs), goals, "a",
                               "maskable_ppo")
    for field in ("episodes", "success_rate", "mean_cost", "score", "mean_length"):
        a, b = getattr(sequential, field), getattr(batched, field)
        assert a == b or (np.isnan(a) and np.isnan(b)), field
    assert batched.episodes == 4 and batched.mean_length >= 1


def test_bad_input_is_rejected(tmp_path):
    import yaml

    with pytest.raises(ValueError, match="env_id 'MicroHandParts-v0'"):
        BatchedVecEnv("MicroHandParts-v0", 2)
    with pytest.raises(ValueError, match="n_envs must be an integer"):
        BatchedVecEnv("MicroHandGait-v0", 0)
    with pytest.raises(ValueError, match="one copy per goal"):
        goals = GoalSet((0.1, 0.2), (1.0, 1.0), 0)
        evaluate_batched(None, make_batched_eval_env("MicroHand-v0", 3, {"object": "b"}), goals, "a", "x")
    path = tmp_path / "maskable_ppo.yml"
    path.write_text(yaml.safe_dump({"MicroHandGait-v0": {**PPO, "vec_env": "subproc"}}))
    with pytest.raises(ValueError, match="vec_env must be one of"):
        load_agent_config(path)
    path.write_text(yaml.safe_dump({"MicroHandParts-v0": {**PPO, "env_kwargs": {}, "vec_env": "batched"}}))
    with pytest.raises(ValueError, match="vec_env 'batched' needs"):
        load_agent_config(path)


def test_tasks_evaluate_batched_equals_sequential(tmp_path):
    """``micromanip tasks evaluate --runs`` on the gait task: all episodes at once (default) or
    one after the other (``--sequential``) give the same summary."""
    import json

    import yaml

    from agents.cli import main

    path = tmp_path / "maskable_ppo.yml"
    path.write_text(yaml.safe_dump({"MicroHandGait-v0": {**PPO, "n_timesteps": 128, "env_kwargs": {"object": "b"}}}))
    run = tmp_path / "run"
    assert main(["train", str(path), "--seed", "1", "--out", str(run), "--no-progress"]) == 0
    out = {}
    for mode in ("batched", "sequential"):
        extra = ["--sequential"] if mode == "sequential" else []
        assert main(["tasks", "evaluate", "--task", "gait-b", "--eval-episodes", "3", "--runs", str(run),
                     "--json", str(tmp_path / f"{mode}.json"), *extra]) == 0
        out[mode] = json.loads((tmp_path / f"{mode}.json").read_text())
    assert out["batched"]["episodes_per_seed"] == 3
    for key in ("success", "score", "length"):
        assert out["batched"][key] == out["sequential"][key], key
