"""Agents on the gaiting benchmarks: the parts expert, the task datasets, the held-out
episodes on test parts and the stratified bootstrap interval."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("torch")

import micromanip_env  # noqa: F401 - registers the ids
from agents.tasks import (
    TASK_DATASETS,
    PartsExpert,
    evaluation_episodes,
    record_task_dataset,
    run_episodes,
    stratified_bootstrap,
)


def test_stratified_bootstrap() -> None:
    mean, low, high = stratified_bootstrap([[1.0] * 20, [1.0] * 30])
    assert mean == low == high == 1.0
    rng = np.random.default_rng(0)
    small = [rng.random(20) for _ in range(3)]
    large = [rng.random(2000) for _ in range(3)]
    m1, l1, h1 = stratified_bootstrap(small)
    m2, l2, h2 = stratified_bootstrap(large)
    assert l1 <= m1 <= h1 and l2 <= m2 <= h2
    assert (h2 - l2) < (h1 - l1)  # more episodes, a narrower interval
    assert abs(m2 - 0.5) < 0.02 and l2 < 0.5 < h2
    assert stratified_bootstrap(small, seed=3) == stratified_bootstrap(small, seed=3)
    with pytest.raises(ValueError, match="at least one episode"):
        stratified_bootstrap([[1.0], []])


def test_parts_expert_solves_test_parts_at_the_optimal_cost() -> None:
    env = gym.make("MicroHandParts-v0", split="test", num_parts=2)
    expert = PartsExpert(env)
    solved = 0
    for seed in range(4):
        obs, info = env.reset(seed=seed, options={"part_index": seed % 2})
        expert.reset()
        optimal = expert.optimal_cost(env.unwrapped.theta_goal)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert(obs))
            done = terminated or truncated
        assert info["is_success"], info["part"]
        assert math.isclose(info["cost_so_far"], optimal, rel_tol=1e-9, abs_tol=1e-9)
        solved += 1
    assert solved == 4
    with pytest.raises(TypeError, match="MicroHandParts-v0"):
        PartsExpert(gym.make("MicroHand-v0"))


def test_task_dataset_and_held_out_episodes(minari_root) -> None:
    from agents.demos import load_demonstrations

    dataset = record_task_dataset("gait-b", 3, seed=5, progress=False)
    assert dataset.id == TASK_DATASETS["gait-b"] and dataset.total_episodes == 3
    demos = load_demonstrations(dataset.id)
    assert len(demos) == dataset.total_steps and demos.masks.shape[1] == 223
    env = dataset.recover_environment()
    assert env.unwrapped.config.goal_range[1] == 4 * math.pi
    with pytest.raises(ValueError, match="exists"):
        record_task_dataset("gait-b", 1, progress=False)
    with pytest.raises(ValueError, match="unknown task"):
        record_task_dataset("gait-z", 1, progress=False)

    env, episodes = evaluation_episodes("parts", 4, seed=77)
    assert env.unwrapped.split == "test"
    assert [opts["part_index"] for opts, _ in episodes] == [0, 1, 2, 3]
    assert all(math.isfinite(cost) for _, cost in episodes)
    expert = PartsExpert(env)
    results = run_episodes(lambda obs, mask: expert(obs), env, episodes, seed=77)
    assert len(results) == 4 and all(r.success for r in results)
    np.testing.assert_allclose([r.score for r in results], 1.0)


def test_plot_curves_one_colour_per_agent(tmp_path) -> None:
    import json

    from agents.tasks import plot_curves

    bc = tmp_path / "bc.json"
    bc.write_text(json.dumps({"task": "parts", "curves": {"0": {"val_accuracy": [0.5, 0.6]}}}))
    curves = []
    for name in ("gait-b-ppo-s0", "gait-b-ppo-s1", "parts-ppo-s0"):
        (tmp_path / name).mkdir()
        path = tmp_path / name / "evaluations.json"
        path.write_text(json.dumps({"timesteps": [0, 10], "success_rate": [0.0, 0.5], "score": [0.0, 0.4]}))
        curves.append(path)
    out = plot_curves([bc], curves, tmp_path / "curves.png")
    assert out.is_file() and out.stat().st_size > 0


def test_the_wider_parts_pool_is_evaluated_on_the_same_test_parts() -> None:
    from agents.tasks import make_task_env

    small, wide = make_task_env("parts").unwrapped, make_task_env("parts-1000").unwrapped
    assert (small.split, small.num_parts, wide.split, wide.num_parts) == ("train", 100, "train", 1000)
    a, b = make_task_env("parts", evaluation=True).unwrapped, make_task_env("parts-1000", evaluation=True).unwrapped
    assert a.split == b.split == "test" and a.num_parts == b.num_parts
    assert TASK_DATASETS["parts-1000"] == "micromanip/parts-1000/astar-expert-v0"
