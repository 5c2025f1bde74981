"""Agents (issue 5): every algorithm trains briefly and is evaluated end to end; seeding.

Tiny budgets (a few hundred environment steps, a dozen demonstrations, a handful of goals):
these check the plumbing, not the learning (the README holds the real runs).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("minari")
pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from agents import evaluate_agents, load_agent, load_agent_config, record_expert_dataset, train
from agents.cli import main
from agents.runs import AGENT_FILE, CURVE_FILE

from repo_paths import AGENT_CONFIGS

DATASET = "micromanip/b/astar-expert-test-v0"
ENV = {"object": "b", "max_episode_steps": 12}
NO_MASK_ENV = {**ENV, "infeasible_action": "noop"}
COMMON = {"eval_freq": 256, "eval_episodes": 3, "checkpoint_freq": 256}
PPO_LIKE = {"policy": "MultiInputPolicy", "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
            "policy_kwargs": {"net_arch": [32], "features_extractor_class": "bounds_scaled"}, **COMMON}
CONFIGS = {
    "bc": {"dataset": DATASET, "env_kwargs": ENV, "hidden_sizes": [32], "epochs": 3, "eval_episodes": 3},
    "maskable_ppo": {"n_timesteps": 512, "env_kwargs": ENV, **PPO_LIKE},
    "bc_maskable_ppo": {"n_timesteps": 256, "env_kwargs": ENV, "bc_pretrain": {"dataset": DATASET, "epochs": 3},
                        **PPO_LIKE},
    "ppo": {"n_timesteps": 512, "env_kwargs": NO_MASK_ENV, **PPO_LIKE, "policy_kwargs": {"net_arch": [32]}},
    "dqn": {"n_timesteps": 512, "policy": "MultiInputPolicy", "env_kwargs": NO_MASK_ENV, "learning_starts": 128,
            "buffer_size": 1000, "batch_size": 32, "policy_kwargs": {"net_arch": [32]}, **COMMON},
}


@pytest.fixture(scope="module")
def minari_root(minari_root):
    """The private Minari folder, holding the demonstrations that the configurations name."""
    record_expert_dataset(DATASET, n_episodes=10, seed=0, env_kwargs=ENV, progress=False)
    return minari_root


@pytest.fixture(scope="module")
def config_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("configs")
    for algo, entry in CONFIGS.items():
        (folder / f"{algo}.yml").write_text(yaml.safe_dump({"MicroHand-v0": entry}))
    return folder


@pytest.fixture(scope="module")
def trained(minari_root, config_dir, tmp_path_factory):
    """Every algorithm trained once (seed 0) into its run folder."""
    runs = tmp_path_factory.mktemp("runs")
    out = {}
    for algo in CONFIGS:
        config = load_agent_config(config_dir / f"{algo}.yml")
        out[algo] = train(config, seed=0, out=runs / algo, progress=False)
    return out


@pytest.mark.parametrize("algo", list(CONFIGS))
def test_each_algorithm_trains_and_saves_a_run_folder(trained, algo):
    result = trained[algo]
    folder = result.run_dir
    meta = json.loads((folder / AGENT_FILE).read_text())
    assert meta["algo"] == algo and meta["seed"] == 0
    expected_keys = {"algo", "seed", "train_seconds"}  # wall time recorded; its value is not tested
    assert expected_keys <= set(meta)
    curve = json.loads((folder / CURVE_FILE).read_text())
    assert 0 <= curve["success_rate"][-1] <= 1 and 0 <= curve["score"][-1] <= 1
    assert any((folder / "checkpoints").iterdir())  # every run folder keeps checkpoints
    assert any((folder / "tb").rglob("events.out.tfevents.*"))
    if algo == "bc":
        assert (folder / "policy.pt").is_file() and meta["train_steps"] == 0
        saved = sorted((folder / "checkpoints").glob("bc_epoch_*.pt"))
        assert len(saved) >= 1
        from agents.bc import BCPolicy

        assert BCPolicy.load(saved[0]).network is not None  # a checkpoint loads as a policy
    else:
        assert (folder / "model.zip").is_file()
        assert meta["train_steps"] >= 256
        assert curve["timesteps"][0] == 0 and len(curve["timesteps"]) >= 2
    agent = load_agent(folder)
    assert agent.algo == algo and agent.env_kwargs["object"] == "b"


def test_bc_pretraining_is_recorded(trained):
    meta = json.loads((trained["bc_maskable_ppo"].run_dir / AGENT_FILE).read_text())
    assert meta["bc_pretrain"]["transitions"] > 0
    assert 0 <= meta["bc_pretrain"]["final_accuracy"] <= 1


def test_evaluation_end_to_end_and_deterministic(trained, tmp_path):
    runs = [r.run_dir for r in trained.values()]
    first = evaluate_agents(runs, n_episodes=4, seed=11, out=tmp_path / "one", progress=False)
    second = evaluate_agents(runs, n_episodes=4, seed=11, out=tmp_path / "two", progress=False)
    wall_clock = "eval_seconds"  # differs between runs; everything else must not
    rows_one = [{k: v for k, v in r.as_dict().items() if k != wall_clock} for r in first]
    rows_two = [{k: v for k, v in r.as_dict().items() if k != wall_clock} for r in second]
    assert rows_one == rows_two
    planner = first[0]
    assert planner.agent == "planner" and planner.success_rate == 1.0 and planner.score == pytest.approx(1.0)
    assert [r.algo for r in first[1:]] == list(CONFIGS)
    for row in first:
        assert 0 <= row.success_rate <= 1 and 0 <= row.score <= 1 + 1e-9
    for name in ("results.md", "results.json", "learning_curves.png"):
        assert (tmp_path / "one" / name).is_file()
    report = json.loads((tmp_path / "one" / "results.json").read_text())
    assert report["goals"] == json.loads((tmp_path / "two" / "results.json").read_text())["goals"]
    assert len(report["optimal_costs"]) == 4 and all(c > 0 for c in report["optimal_costs"])
    table = (tmp_path / "one" / "results.md").read_text()
    assert table.count("\n") == 2 + len(first) and "planner (A*)" in table


def test_other_seed_draws_other_goals(trained, tmp_path):
    runs = [trained["bc"].run_dir]
    evaluate_agents(runs, n_episodes=3, seed=1, out=tmp_path / "a", progress=False)
    evaluate_agents(runs, n_episodes=3, seed=2, out=tmp_path / "b", progress=False)
    goals_a = json.loads((tmp_path / "a" / "results.json").read_text())["goals"]
    goals_b = json.loads((tmp_path / "b" / "results.json").read_text())["goals"]
    assert goals_a != goals_b


def test_training_is_seeded(minari_root, config_dir, trained, tmp_path):
    config = load_agent_config(config_dir / "maskable_ppo.yml")
    again = train(config, seed=0, out=tmp_path / "again", progress=False)
    other = train(config, seed=1, out=tmp_path / "other", progress=False)
    a = load_agent(trained["maskable_ppo"].run_dir).model.policy.state_dict()
    b = load_agent(again.run_dir).model.policy.state_dict()
    c = load_agent(other.run_dir).model.policy.state_dict()
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert not all(np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)
    curve = json.loads((trained["maskable_ppo"].run_dir / CURVE_FILE).read_text())
    again_curve = json.loads((again.run_dir / CURVE_FILE).read_text())
    assert curve["success_rate"] == again_curve["success_rate"] and curve["score"] == again_curve["score"]


def test_command_line(minari_root, config_dir, tmp_path, capsys):
    assert main(["demos", "--object", "b", "--episodes", "2", "--seed", "3", "--no-progress",
                 "--dataset-id", "micromanip/b/astar-expert-cli-v0", "--env-kwargs", "{max_episode_steps: 12}"]) == 0
    assert "2 episodes" in capsys.readouterr().out
    run = tmp_path / "run"
    assert main(["train", str(config_dir / "maskable_ppo.yml"), "--seed", "2", "--timesteps", "128",
                 "--out", str(run), "--no-progress"]) == 0
    assert "maskable_ppo" in capsys.readouterr().out
    assert json.loads((run / AGENT_FILE).read_text())["command"].startswith("micromanip")
    assert main(["evaluate", str(run), "--episodes", "2", "--out", str(tmp_path / "res"), "--no-progress"]) == 0
    assert "| planner |" in capsys.readouterr().out
    assert main(["train", str(config_dir / "maskable_ppo.yml"), "--algo", "sac"]) == 2
    assert "unknown algorithm" in capsys.readouterr().err


@pytest.mark.slow
def test_bc_from_500_demonstrations_meets_its_target(tmp_path, monkeypatch):
    """The results' BC row: ≥ 95 % success and normalised score ≥ 0.9 on 200 held-out goals."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    record_expert_dataset(n_episodes=500, seed=0, env_kwargs={"object": "b"}, progress=False)
    result = train(load_agent_config(AGENT_CONFIGS / "bc.yml"), seed=0, out=tmp_path / "bc", progress=False)
    (row,) = evaluate_agents([result.run_dir], n_episodes=200, seed=2024, out=tmp_path / "res",
                             include_planner=False, progress=False)
    assert row.success_rate >= 0.95 and row.score >= 0.9
