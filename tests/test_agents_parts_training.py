"""``micromanip train --env MicroHandParts-v0``: the repository's parts entries load, a short
MaskablePPO training on a pool of two training parts (planner-shaped reward) runs end to end
with a learning curve on the training pool, and the same seed learns the same network."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from agents import load_agent, load_agent_config, train
from agents.runs import CURVE_FILE

from repo_paths import AGENT_CONFIGS

PARTS_ENV = {"split": "train", "num_parts": 2, "cache_size": 4, "reward_mode": "planner", "gamma": 0.99}
ENTRY = {"n_timesteps": 64, "policy": "MultiInputPolicy", "n_envs": 2, "env_kwargs": PARTS_ENV,
         "n_steps": 32, "batch_size": 32, "n_epochs": 1, "eval_freq": 64, "eval_episodes": 2,
         "checkpoint_freq": 64, "policy_kwargs": {"net_arch": [16], "features_extractor_class": "bounds_scaled"}}


@pytest.mark.parametrize("name,algo", [("bc_maskable_ppo.yml", None), ("maskable_ppo_planner.yml", "maskable_ppo")])
def test_repository_parts_entries_load(name, algo):
    config = load_agent_config(AGENT_CONFIGS / name, algo=algo, env_id="MicroHandParts-v0")
    assert config.vec_env == "dummy"
    assert config.env_kwargs["split"] == "train" and config.env_kwargs["num_parts"] == 100
    assert config.n_envs * config.hyperparams["n_steps"] == 2048


def test_parts_keys_only_on_the_parts_env(tmp_path):
    path = tmp_path / "maskable_ppo.yml"
    path.write_text(yaml.safe_dump({"MicroHandGait-v0": {**ENTRY, "env_kwargs": {"object": "b", "num_parts": 2}}}))
    with pytest.raises(ValueError, match="num_parts"):
        load_agent_config(path)
    path.write_text(yaml.safe_dump({"MicroHandParts-v0": {**ENTRY, "env_kwargs": {"reward_mode": "nope"}}}))
    with pytest.raises(ValueError, match="reward_mode"):
        load_agent_config(path)


def test_parts_training_is_seeded(tmp_path):
    path = tmp_path / "maskable_ppo.yml"
    path.write_text(yaml.safe_dump({"MicroHandParts-v0": ENTRY}))
    config = load_agent_config(path)
    runs = [train(config, seed=seed, out=tmp_path / name, progress=False)
            for seed, name in ((0, "a"), (0, "again"), (1, "other"))]
    a, b, c = (load_agent(r.run_dir).model.policy.state_dict() for r in runs)
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert not all(np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)
    curves = [json.loads((r.run_dir / CURVE_FILE).read_text()) for r in runs[:2]]
    assert curves[0]["timesteps"] == [0, 64]
    assert curves[0]["success_rate"] == curves[1]["success_rate"] and curves[0]["score"] == curves[1]["score"]
    assert runs[0].train_steps == 64


def test_the_mask_admits_no_attach_without_a_path():
    """Training part 2 from rest (reset seed 2): its finger paths cannot reach every admissible
    sample (some attach costs are infinite); the mask leaves exactly those attaches out, so no
    step of the episode's first actions costs ``inf``."""
    import gymnasium as gym

    from micromanip_env.lattice import attach_action

    env = gym.make("MicroHandParts-v0", split="train", num_parts=3)
    _, info = env.reset(seed=2)
    assert info["part_index"] == 2
    rules = env.unwrapped.rules
    l = rules.n_samples
    cost = rules.attach_cost_resting[rules.park_row(0, -1)]
    unreachable = [j for j in np.flatnonzero(rules.tables.accessible) if not np.isfinite(cost[j])]
    assert unreachable
    mask = info["action_mask"]
    assert not any(mask[attach_action(0, j, l)] for j in unreachable)
    legal = np.flatnonzero(mask)
    for action in legal:
        env.reset(seed=2)
        _, reward, _, _, step_info = env.step(int(action))
        assert np.isfinite(reward) and np.isfinite(step_info["step_cost"]), action
    assert len(legal) > 10
