"""The planner as a user of ``MicroHand-v0``: plans executed verbatim reach the goal with the
planned cost; the planner reward mode; the ``render`` command."""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401 - registers the ids
from planner import StableRotationPlanner

#: episodes per object (≥ 500 in all); object a plans slowest (≈ 0.5 s a plan), so its many
#: episodes are in the slow run
EPISODES = {"a": 30, "b": 380, "c": 100}
SLOW_EPISODES = {"a": 300, "c": 300}


def _execute(env: gym.Env, plan) -> dict:
    info: dict = {}
    for i, action in enumerate(plan.actions):
        _, _, terminated, truncated, info = env.step(int(action))
        assert info["feasible"], f"action {i} ({action}) of the plan is infeasible"
        if i < len(plan.actions) - 1:
            assert not terminated and not truncated, f"episode ended at action {i} of {len(plan.actions)}"
    return info


def _check_plans(name: str, seeds: range) -> None:
    env = gym.make("MicroHand-v0", object=name, config={"max_episode_steps": 10_000})
    u = env.unwrapped
    planner_ = StableRotationPlanner(u.model, w_rot=u.config.w_rot)
    executed = 0
    for seed in seeds:
        env.reset(seed=seed)
        plan = planner_.plan(u.theta_goal)
        assert plan.found, (seed, u.theta_goal, plan.reason)  # every goal of the env's range has a plan
        info = _execute(env, plan)
        assert info["is_success"], (seed, u.theta_goal, plan.reason)
        assert u.state.theta == u.theta_goal
        assert math.isclose(info["cost_so_far"], plan.cost, rel_tol=1e-9, abs_tol=1e-9)
        executed += 1
    assert executed == len(seeds)


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_plans_execute_with_the_planned_cost(name: str) -> None:
    _check_plans(name, range(1000, 1000 + EPISODES[name]))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SLOW_EPISODES))
def test_plans_execute_with_the_planned_cost_many(name: str) -> None:
    _check_plans(name, range(5000, 5000 + SLOW_EPISODES[name]))


def test_plan_from_a_mid_episode_state() -> None:
    env = gym.make("MicroHand-v0", object="b", config={"max_episode_steps": 10_000})
    u = env.unwrapped
    planner_ = StableRotationPlanner(u.model, w_rot=u.config.w_rot)
    rng = np.random.default_rng(9)
    checked = 0
    for seed in range(20):
        _, info = env.reset(seed=seed)
        for _ in range(int(rng.integers(1, 6))):
            _, _, terminated, _, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
            if terminated:
                break
        if terminated:
            continue
        start_cost = info["cost_so_far"]
        plan = planner_.plan(u.theta_goal, start=u.state)
        if not plan.found:
            continue
        info = _execute(env, plan)
        assert info["is_success"]
        assert math.isclose(info["cost_so_far"] - start_cost, plan.cost, rel_tol=1e-9, abs_tol=1e-9)
        checked += 1
    assert checked >= 5


def test_planner_reward_is_potential_based_shaping() -> None:
    """Along an optimal plan ``Φ(s) = −cost-to-go/ρ`` rises by exactly each step's cost/ρ
    (``Φ = 0`` at the goal), so with ``γ = 1`` every step's shaping is ``cost/ρ`` and the
    shaping sums to ``plan.cost/ρ = −Φ(s₀)``."""
    env = gym.make("MicroHand-v0", object="b", reward_mode="planner", gamma=1.0)
    dense = gym.make("MicroHand-v0", object="b")
    u = env.unwrapped
    rho = u.model.rho
    for seed in range(5):
        env.reset(seed=seed)
        dense.reset(seed=seed)
        plan = StableRotationPlanner(u.model, w_rot=u.config.w_rot).plan(u.theta_goal)
        assert plan.found
        total = 0.0
        for action in plan.actions:
            obs, reward, _, _, info = env.step(int(action))
            _, dense_reward, _, _, _ = dense.step(int(action))
            assert reward - dense_reward == pytest.approx(info["shaping"], abs=1e-9)
            assert info["shaping"] == pytest.approx(info["step_cost"] / rho, abs=1e-9)
            assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            total += info["shaping"]
        assert info["is_success"]
        assert total == pytest.approx(plan.cost / rho, rel=1e-9)


def test_render_command_writes_a_gif(tmp_path) -> None:
    import imageio.v3 as iio

    from planner.animation import register

    parser = argparse.ArgumentParser(prog="micromanip")
    commands = parser.add_subparsers(dest="command", required=True)
    bench = commands.add_parser("bench").add_subparsers(dest="bench", required=True)
    register(commands, bench)
    out = tmp_path / "plan.gif"
    args = parser.parse_args(["render", "--object", "b", "--rotate", "229", "--out", str(out), "--size", "200"])
    assert args.handler(args) == 0
    frames = iio.imread(out)
    assert frames.ndim == 4 and frames.shape[1:] == (200, 200, 3) and len(frames) > 5
