"""``MicroHandParts-v0``: a part per reset (splits, pools, a user's library), the shape encoding in
the observation, one action space for all parts, ``info["part"]``, the per-part cache, bad
input at construction, the episode on a part is ``MicroHand-v0``'s, and the vector env."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs.parts_env import MicroHandPartsEnv, MicroHandPartsVectorEnv
from micromanip_env.envs.shape_encoding import shape_encoding
from micromanip_env.geometry import PlanarObject
from micromanip_env.parts import PART_SAMPLES, PartGenerator

from rollouts import masked_rollout

planner = pytest.importorskip("planner")

POOL = 3  # test parts used here (each is checked once per session: about a second apiece)


@pytest.fixture(scope="module")
def test_env() -> gym.Env:
    return gym.make("MicroHandParts-v0", split="test", num_parts=POOL)


def test_registered_with_string_entry_points(test_env) -> None:
    spec = gym.spec("MicroHandParts-v0")
    assert spec.entry_point == "micromanip_env.envs.parts_env:MicroHandPartsEnv"
    assert spec.vector_entry_point == "micromanip_env.envs.parts_env:MicroHandPartsVectorEnv"
    assert test_env.action_space == gym.spaces.Discrete(7 + 3 * PART_SAMPLES)
    space = test_env.observation_space
    assert sorted(space.spaces) == ["achieved_goal", "desired_goal", "observation", "shape"]
    assert space["shape"].shape == (130,) and space["observation"].shape == (19,)


def test_check_env(test_env) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(test_env.unwrapped)


def test_parts_drawn_per_reset_with_info_part_and_shape(test_env) -> None:
    u = test_env.unwrapped
    expected = {p.name: p for p in PartGenerator("test", 0).parts(POOL)}
    seen: dict[str, int] = {}
    for seed in range(30):
        obs, info = test_env.reset(seed=seed)
        part = expected[info["part"]]
        assert u.part.name == info["part"] == part.name and info["part_index"] == int(part.name.split("-")[2])
        np.testing.assert_array_equal(obs["shape"], shape_encoding(part, u.model.dtheta))
        assert test_env.observation_space.contains(obs)
        assert u.model.n_samples == PART_SAMPLES and info["action_mask"].shape == (7 + 3 * PART_SAMPLES,)
        seen[info["part"]] = seen.get(info["part"], 0) + 1
        _, _, _, _, step_info = test_env.step(int(np.flatnonzero(info["action_mask"])[0]))
        assert step_info["part"] == info["part"]
    assert set(seen) == set(expected)  # every part of the pool drawn
    again = [test_env.reset(seed=s)[1]["part"] for s in range(30)]
    firsts = []
    for s in range(30):
        firsts.append(test_env.reset(seed=s)[1]["part"])
    assert again == firsts  # same seed, same part
    test_env.reset(options={"part_index": 1})
    assert u.part.name == PartGenerator("test", 0).part(1).name


def test_same_seed_same_rollout(test_env) -> None:
    one = masked_rollout(gym.make("MicroHandParts-v0", split="test", num_parts=POOL), seed=4, n_steps=300)
    two = masked_rollout(gym.make("MicroHandParts-v0", split="test", num_parts=POOL), seed=4, n_steps=300)
    assert len(one) == len(two) > 300  # 300 steps and the resets
    assert len({event[-1]["part"] for event in one}) >= 2
    for a, b in zip(one, two, strict=True):
        for x, y in zip(a, b, strict=True):
            if isinstance(x, dict):
                for key in x:
                    np.testing.assert_array_equal(x[key], y[key])
            else:
                np.testing.assert_array_equal(x, y)


def test_an_episode_is_micro_hand_on_that_part(test_env) -> None:
    """Same goal, same actions: the transitions, rewards and infos of ``MicroHand-v0`` on the part."""
    u = test_env.unwrapped
    rng = np.random.default_rng(0)
    compared = 0
    for seed in range(4):
        _, info = test_env.reset(seed=seed)
        plain = gym.make("MicroHand-v0", object=u.part, n_samples=PART_SAMPLES)
        obs_p, info_p = plain.reset(options={"theta_goal": u.theta_goal})
        for _ in range(25):
            action = int(rng.choice(np.flatnonzero(info["action_mask"])))
            obs, reward, terminated, truncated, info = test_env.step(action)
            obs_p, reward_p, terminated_p, truncated_p, info_p = plain.step(action)
            for key in ("observation", "achieved_goal", "desired_goal"):
                np.testing.assert_array_equal(obs[key], obs_p[key])
            assert (reward, terminated, truncated) == (reward_p, terminated_p, truncated_p)
            np.testing.assert_array_equal(info["action_mask"], info_p["action_mask"])
            compared += 1
            if terminated or truncated:
                break
    assert compared >= 20


def test_optimal_plans_run_verbatim_on_test_parts(test_env) -> None:
    u = test_env.unwrapped
    executed = 0
    for index in range(POOL):
        test_env.reset(seed=index, options={"part_index": index})
        search = planner.StableRotationPlanner(u.model, w_rot=u.config.w_rot)
        for goal in (2.5, -3.0):
            test_env.reset(options={"part_index": index, "theta_goal": goal})
            plan = search.plan(goal)
            assert plan.found, (u.part_name, goal, plan.reason)
            info = {}
            for action in plan.actions:
                _, _, terminated, _, info = test_env.step(int(action))
                assert info["feasible"]
            assert terminated and info["is_success"]
            assert math.isclose(info["cost_so_far"], plan.cost, rel_tol=1e-9, abs_tol=1e-9)
            executed += 1
    assert executed == 2 * POOL


def test_a_user_library(tmp_path) -> None:
    path = tmp_path / "bracket.yaml"
    path.write_text(yaml.safe_dump({"vertices": [[0, 0], [260, 0], [260, 80], [90, 80], [90, 240], [0, 240]]}))
    triangle = PlanarObject.from_vertices([(0, 0), (300, 0), (120, 220)], name="wedge")
    env = gym.make("MicroHandParts-v0", parts=[str(path), triangle, "b"])
    names = {env.reset(seed=s)[1]["part"] for s in range(40)}
    assert names == {"bracket", "wedge", "b"}
    assert env.unwrapped.model.n_samples == PART_SAMPLES and env.action_space.n == 7 + 3 * PART_SAMPLES
    coarse = gym.make("MicroHandParts-v0", parts=["a", "c"], n_samples=48)
    assert coarse.action_space.n == 7 + 3 * 48


def test_bad_input_is_caught_at_construction(tmp_path) -> None:
    angles = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    knurled = PlanarObject.from_vertices(np.column_stack([80 * np.cos(angles), 80 * np.sin(angles)]), name="knurled")
    with pytest.raises(ValueError, match=r"parts\[1\]: part 'knurled': no grasp .* picks it up"):
        MicroHandPartsEnv(parts=["b", knurled])
    with pytest.raises(ValueError, match="split must be 'train' or 'test'"):
        gym.make("MicroHandParts-v0", split="validation")
    with pytest.raises(ValueError, match="at least one part"):
        gym.make("MicroHandParts-v0", parts=[])
    with pytest.raises(ValueError, match="instead of object"):
        gym.make("MicroHandParts-v0", object="b")
    with pytest.raises(ValueError, match="not both"):
        MicroHandPartsEnv(split="test", parts=["b"])
    with pytest.raises(ValueError, match="num_parts must be"):
        MicroHandPartsEnv(split="train", num_parts=0)
    with pytest.raises(ValueError, match=r"parts\[0\]: object file not found"):
        MicroHandPartsEnv(parts=[str(tmp_path / "missing.yaml")])
    with pytest.raises(ValueError, match="occur more than once"):
        MicroHandPartsEnv(parts=["b", "b"])
    with pytest.raises(TypeError, match="parts must be a list"):
        MicroHandPartsEnv(parts="b")
    env = MicroHandPartsEnv(parts=["b"])
    with pytest.raises(ValueError, match="part_index 5 outside"):
        env.reset(options={"part_index": 5})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"part": 0})


def test_cache_keeps_recent_parts_and_releases_old_ones() -> None:
    from micromanip_env import hand

    env = MicroHandPartsEnv(parts=["a", "b", "c"], cache_size=2)
    env.reset(options={"part_index": 1})
    inner_b = env.inner
    env.reset(options={"part_index": 1})
    assert env.inner is inner_b  # a cached part: nothing rebuilt
    env.reset(options={"part_index": 0})
    env.reset(options={"part_index": 2})  # b is the oldest of three: released
    assert inner_b.model.key not in hand._SHARED
    env.reset(options={"part_index": 1})
    assert env.inner is not inner_b and env.part_name == "b"


def test_vector_env_a_part_per_copy() -> None:
    envs = gym.make_vec("MicroHandParts-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        split="test", num_parts=POOL)
    assert isinstance(envs, MicroHandPartsVectorEnv)
    obs, infos = envs.reset(seed=11)
    single = gym.make("MicroHandParts-v0", split="test", num_parts=POOL)
    expected = [single.reset(seed=11 + i)[1]["part"] for i in range(3)]
    assert list(infos["part"]) == expected
    assert obs["shape"].shape == (3, 130) and envs.action_masks().shape == (3, 7 + 3 * PART_SAMPLES)
    rng = np.random.default_rng(0)
    for _ in range(30):
        masks = envs.action_masks()
        # a copy whose episode ended (a dead end leaves no feasible action) ignores its next action
        actions = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in masks])
        _, _, _, _, infos = envs.step(actions)
        assert len(infos["part"]) == 3
