"""``MicroHandGait-v0``: goals in ±4π, room for about 3× the optimal plan, optimal plans
(most of them with finger gaits) executed verbatim, the batched env, ``MicroHand-v0`` unchanged."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import MicroHandConfig
from micromanip_env.envs.gait import GAIT_EPISODE_STEPS, GAIT_GOAL_BOUND, MicroHandGaitEnv, MicroHandGaitVectorEnv
from micromanip_env.lattice import DETACH

planner = pytest.importorskip("planner")


def test_registered_with_string_entry_points() -> None:
    spec = gym.spec("MicroHandGait-v0")
    assert spec.entry_point == "micromanip_env.envs.gait:MicroHandGaitEnv"
    assert spec.vector_entry_point == "micromanip_env.envs.gait:MicroHandGaitVectorEnv"
    code = ("import gymnasium as gym\n"
            "env = gym.make('micromanip_env:MicroHandGait-v0', object='b')\n"
            "print(env.unwrapped.config.goal_range[1], env.unwrapped.config.max_episode_steps)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == [repr(GAIT_GOAL_BOUND), str(GAIT_EPISODE_STEPS)]


def test_task_fields_and_their_precedence(tmp_path) -> None:
    cfg = gym.make("MicroHandGait-v0", object="a").unwrapped.config
    assert cfg.goal_range == (-4 * math.pi, 4 * math.pi) and cfg.max_episode_steps == 240
    assert cfg.object == "a" and cfg.reward_mode == "dense"
    base = gym.make("MicroHand-v0", object="a").unwrapped.config  # unchanged
    assert base.goal_range == (-math.pi, math.pi) and base.max_episode_steps == 200
    # a keyword and a config mapping name the task fields; a YAML file gives the others
    assert gym.make("MicroHandGait-v0", goal_range=(-1.0, 2.0)).unwrapped.config.goal_range == (-1.0, 2.0)
    mapped = gym.make("MicroHandGait-v0", config={"max_episode_steps": 999, "mu": 0.4}).unwrapped.config
    assert (mapped.max_episode_steps, mapped.mu, mapped.goal_range[1]) == (999, 0.4, GAIT_GOAL_BOUND)
    from_yaml = gym.make("MicroHandGait-v0", config="configs/env/c.yaml", mu=0.35).unwrapped.config
    assert (from_yaml.object, from_yaml.mu, from_yaml.max_episode_steps) == ("c", 0.35, GAIT_EPISODE_STEPS)
    exact = MicroHandConfig(object="b", goal_range=(-2.0, 2.0))
    assert MicroHandGaitEnv(config=exact).config == exact  # a MicroHandConfig is complete
    with pytest.raises(ValueError, match="unknown MicroHandConfig key"):
        gym.make("MicroHandGait-v0", config={"goal_rnage": (0, 1)})
    env = gym.make("MicroHandGait-v0", object="b", goal_range=(-3.0, 9.0)).unwrapped
    assert pickle.loads(pickle.dumps(env)).config == env.config


def test_goals_uniform_in_four_pi() -> None:
    env = gym.make("MicroHandGait-v0", object="b")
    goals = np.array([env.reset(seed=s)[0] and env.unwrapped.theta_goal for s in range(400)])
    assert np.all(np.abs(goals) <= GAIT_GOAL_BOUND)
    assert np.mean(np.abs(goals) > math.pi) > 0.6  # 3/4 expected beyond one half-turn
    assert goals.min() < -3 * math.pi and goals.max() > 3 * math.pi
    env.reset(seed=0, options={"theta_goal": -12.5})
    assert env.unwrapped.theta_goal == -12.5
    with pytest.raises(ValueError, match="outside this env's goal bound"):
        env.reset(options={"theta_goal": 13.0})


def _execute(env: gym.Env, actions) -> dict:
    info: dict = {}
    for i, action in enumerate(actions):
        _, _, terminated, truncated, info = env.step(int(action))
        assert info["feasible"], f"action {i} ({action}) of the plan is infeasible"
        if i < len(actions) - 1:
            assert not terminated and not truncated, f"episode ended at action {i} of {len(actions)}"
    return info


def test_optimal_plans_run_verbatim_and_hold_gaits() -> None:
    env = gym.make("MicroHandGait-v0", object="b")
    u = env.unwrapped
    search = planner.StableRotationPlanner(u.model, w_rot=u.config.w_rot)
    executed = with_gait = 0
    lengths = []
    for seed in range(40):
        env.reset(seed=seed)
        plan = search.plan(u.theta_goal)
        assert plan.found, (seed, u.theta_goal, plan.reason)
        assert 3 * len(plan.actions) <= u.config.max_episode_steps
        info = _execute(env, plan.actions)
        assert info["is_success"] and u.state.theta == u.theta_goal
        assert math.isclose(info["cost_so_far"], plan.cost, rel_tol=1e-9, abs_tol=1e-9)
        executed += 1
        lengths.append(len(plan.actions))
        with_gait += any(DETACH <= a < DETACH + 3 for a in plan.actions)
    assert executed == 40
    assert with_gait >= 0.6 * executed  # about 78 % on b
    assert np.mean(lengths) > 10


def test_vector_entry_point_plays_the_single_env_episodes() -> None:
    envs = gym.make_vec("MicroHandGait-v0", num_envs=3, vectorization_mode="vector_entry_point", object="b")
    assert isinstance(envs, MicroHandGaitVectorEnv)
    assert envs.config.goal_range == (-GAIT_GOAL_BOUND, GAIT_GOAL_BOUND)
    assert envs.config.max_episode_steps == GAIT_EPISODE_STEPS
    envs.reset(seed=7)
    single = gym.make("MicroHandGait-v0", object="b")
    goals = [single.reset(seed=7 + i)[0] and single.unwrapped.theta_goal for i in range(3)]
    np.testing.assert_array_equal(envs.theta_goal, goals)
    search = planner.StableRotationPlanner(single.unwrapped.model, w_rot=envs.config.w_rot)
    plans = [search.plan(g).actions for g in goals]
    done = np.zeros(3, dtype=bool)
    successes = 0
    for t in range(max(len(p) for p in plans)):
        actions = np.array([p[t] if t < len(p) else 0 for p in plans], dtype=np.int64)
        _, _, terminated, truncated, infos = envs.step(actions)
        for i in range(3):
            if not done[i] and t == len(plans[i]) - 1:
                assert terminated[i] and infos["is_success"][i]
                successes += 1
                done[i] = True
            elif not done[i]:
                assert not terminated[i] and not truncated[i] and infos["feasible"][i]
    assert successes == 3
