"""``MicroHand-v0`` rollouts: spaces kept, rewards, infeasible actions, configuration errors,
rendering."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import MicroHandConfig, MicroHandEnv

from rollouts import masked_steps

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "env"


@pytest.mark.parametrize("name", ["a", "b", "c"])
@pytest.mark.parametrize("mode", ["sparse", "dense"])
def test_random_masked_actions_stay_finite_and_inside_the_space(name: str, mode: str) -> None:
    env = gym.make("MicroHand-v0", object=name, reward_mode=mode, max_episode_steps=60)
    space = env.observation_space
    n = 0
    seed = {"a": 1, "b": 2, "c": 3}[name]
    for _, _, obs, reward, terminated, _, info in masked_steps(env, seed=seed, n_steps=3000):
        assert space.contains(obs), obs
        assert all(np.all(np.isfinite(v)) for v in obs.values())
        assert math.isfinite(reward)
        assert info["feasible"] and not info["dropped"]
        assert info["action_mask"].dtype == np.int8
        if not info["resting"]:  # held means a stable grasp
            assert env.unwrapped.model.is_stable(info["contacts"])
        n += terminated
    assert n > 0


@pytest.mark.parametrize("mode", ["sparse", "dense"])
def test_reward_equals_compute_reward(mode: str) -> None:
    env = gym.make("MicroHand-v0", object="b", reward_mode=mode, goal_tolerance=0.2)
    u = env.unwrapped
    batch = []
    successes = 0
    for _, _, obs, reward, _, _, info in masked_steps(env, seed=3, n_steps=4000):
        assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        batch.append((obs["achieved_goal"], obs["desired_goal"], info, reward))
        successes += info["is_success"]
        if mode == "sparse":
            assert reward == (0.0 if info["is_success"] else -1.0)
            assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
    assert successes > 0
    ag = np.stack([b[0] for b in batch])
    dg = np.stack([b[1] for b in batch])
    infos = np.array([b[2] for b in batch])
    rewards = u.compute_reward(ag, dg, infos)
    assert rewards.shape == (len(batch),)
    np.testing.assert_array_equal(rewards, [b[3] for b in batch])
    if mode == "sparse":  # relabelling: a held state's achieved goal, as the desired goal, succeeds
        held = ag[:, 3] == 1.0
        assert held.any()
        np.testing.assert_array_equal(u.compute_reward(ag[held], ag[held], None), 0.0)


def test_success_needs_the_object_held() -> None:
    env = MicroHandEnv(object="b", reward_mode="sparse")
    obs, _ = env.reset(seed=0, options={"theta_goal": 0.0})
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], None) == -1.0
    goal = obs["achieved_goal"].copy()
    goal[3] = 1.0
    assert env.compute_reward(goal, obs["desired_goal"], None) == 0.0


def test_infeasible_action_terminates_or_is_a_penalised_noop() -> None:
    env = MicroHandEnv(object="b")
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(1)  # rotate while resting: infeasible
    assert terminated and not truncated and info["dropped"] and not info["is_success"]
    assert reward == pytest.approx(-env.config.drop_penalty)

    env = MicroHandEnv(object="b", infeasible_action="noop", infeasible_penalty=0.25)
    obs0, _ = env.reset(seed=0)
    state = env.state
    obs, reward, terminated, truncated, info = env.step(1)
    assert not terminated and not info["feasible"] and not info["dropped"]
    assert env.state == state and info["cost_so_far"] == 0.0
    assert reward == pytest.approx(-0.25)
    np.testing.assert_array_equal(obs["observation"], obs0["observation"])


def test_truncation_after_max_episode_steps() -> None:
    env = MicroHandEnv(object="b", infeasible_action="noop", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(1)[2:4] for _ in range(5)]
    assert flags[:4] == [(False, False)] * 4 and flags[4] == (False, True)


@pytest.mark.parametrize("bad", [-1, 223, 10**9])
def test_actions_outside_the_space_raise(bad: int) -> None:
    env = gym.make("MicroHand-v0", object="b")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside the action space Discrete"):
        env.step(bad)


@pytest.mark.parametrize("bad", [1.5, "3", None, np.array([1, 2])])
def test_non_integer_actions_raise(bad) -> None:
    env = MicroHandEnv(object="b")
    env.reset(seed=0)
    with pytest.raises(TypeError, match="action must be an integer"):
        env.step(bad)


def test_numpy_integer_actions_accepted() -> None:
    env = MicroHandEnv(object="b")
    _, info = env.reset(seed=0)
    a = np.flatnonzero(info["action_mask"])[0]
    for action in (np.int64(a), np.array(a), np.int32(a)):
        env.reset(seed=0)
        assert env.step(action)[4]["feasible"]


# -- configuration --------------------------------------------------------------------------
def test_unknown_keys_rejected_listing_the_known_ones() -> None:
    message = r"unknown MicroHandConfig key\(s\) \['finger_radus'\]; known keys: .*finger_radius"
    with pytest.raises(ValueError, match=message):
        gym.make("MicroHand-v0", finger_radus=30.0)
    with pytest.raises(ValueError, match="known keys"):
        MicroHandConfig.from_dict({"objekt": "b"})


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"object": "zz"}, "built-in name"),
        ({"n_samples": 4}, "n_samples must be ≥ 8"),
        ({"finger_radius": -1.0}, "finger_radius must be > 0"),
        ({"goal_range": (1.0, -1.0)}, "exceeds high"),
        ({"goal_tolerance": 2.0}, "goal_tolerance"),
        ({"reward_mode": "shaped"}, "reward_mode must be one of"),
        ({"infeasible_action": "ignore"}, "infeasible_action must be one of"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"gamma": 1.5}, "gamma"),
    ],
)
def test_bad_values_rejected(overrides: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MicroHandConfig(**overrides)


@pytest.mark.parametrize("name", ["square120", "a", "b", "c"])
def test_builtin_yaml_configs(name: str) -> None:
    cfg = MicroHandConfig.from_yaml(CONFIGS / f"{name}.yaml")
    assert cfg.object == name
    assert cfg == MicroHandConfig(object=name, n_samples=cfg.n_samples)
    env = gym.make("MicroHandSparse-v0", config=str(CONFIGS / f"{name}.yaml"), mu=0.35)
    assert env.unwrapped.config.mu == 0.35 and env.unwrapped.config.reward_mode == "sparse"
    assert env.unwrapped.model.n_samples == cfg.n_samples


def test_yaml_rejects_unknown_keys(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("object: b\nfriction: 0.3\n")
    with pytest.raises(ValueError, match=r"\['friction'\]; known keys"):
        MicroHandConfig.from_yaml(path)


def test_custom_object_file(tmp_path: Path) -> None:
    part = tmp_path / "part.yaml"
    part.write_text("vertices: [[0, 0], [200, 0], [200, 140], [0, 140]]\nn_samples: 40\n")
    cfg_path = tmp_path / "env.yaml"
    cfg_path.write_text("object: part.yaml\nreward_mode: sparse\n")
    env = gym.make("MicroHand-v0", config=str(cfg_path))
    assert env.unwrapped.model.n_samples == 40
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_reset_goal_option_and_range() -> None:
    env = MicroHandEnv(object="b", goal_range=(0.5, 1.0))
    for seed in range(50):
        env.reset(seed=seed)
        assert 0.5 <= env.theta_goal <= 1.0
    env.reset(options={"theta_goal": -0.8})
    assert env.theta_goal == -0.8
    with pytest.raises(ValueError, match="with a wider goal_range"):
        env.reset(options={"theta_goal": 4.0})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"goal": 0.1})


# -- rendering ------------------------------------------------------------------------------
def test_render_rgb_array() -> None:
    env = gym.make("MicroHand-v0", object="c", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5
    env.close()


def test_render_human_headless(headless) -> None:
    env = gym.make("MicroHand-v0", object="b", render_mode="human")
    _, info = env.reset(seed=0)
    assert env.render() is None
    env.step(int(np.flatnonzero(info["action_mask"])[0]))
    env.close()


def test_render_without_pygame_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)
    env = MicroHandEnv(object="b", render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"pip install 'microhand\[render\]'"):
        env.render()


def test_save_animation_gif_and_mp4(tmp_path: Path) -> None:
    import importlib.util

    import imageio.v3 as iio

    from planner.animation import save_animation

    frames = [np.full((32, 32, 3), v, dtype=np.uint8) for v in (0, 120, 240)]
    gif = save_animation(frames, tmp_path / "a.gif", fps=5)
    assert iio.imread(gif).shape == (3, 32, 32, 3)
    video_plugin = any(importlib.util.find_spec(m) is not None for m in ("av", "imageio_ffmpeg"))
    if video_plugin:  # the file is written, with every frame
        mp4 = save_animation(frames, tmp_path / "a.mp4", fps=5)
        assert mp4.stat().st_size > 0
        assert len(iio.imread(mp4, plugin="pyav" if importlib.util.find_spec("av") else "FFMPEG")) == 3
    else:  # no video plugin installed: the message names the install, and no file is left
        with pytest.raises(ValueError, match=r"imageio\[ffmpeg\]"):
            save_animation(frames, tmp_path / "a.mp4", fps=5)
        assert not (tmp_path / "a.mp4").exists()
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        save_animation(frames, tmp_path / "a.avi", fps=5)
