"""``MicroHand-v0`` through the Gymnasium registry: checkers, spaces, determinism, pickling,
vector envs, masks and rewards."""

from __future__ import annotations

import doctest
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import ENV_IDS, micro_hand

from rollouts import masked_rollout

OBJECTS = ("square120", "a", "b", "c")


def _assert_same(x, y) -> None:
    if isinstance(x, dict):
        assert x.keys() == y.keys()
        for k in x:
            _assert_same(x[k], y[k])
    elif isinstance(x, tuple | list):
        assert len(x) == len(y)
        for a, b in zip(x, y, strict=True):
            _assert_same(a, b)
    elif isinstance(x, np.ndarray):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    else:
        assert x == y or (x != x and y != y)


#: the ids made with one ``object`` (``MicroHandParts-v0`` draws its parts: tests/test_env_parts.py)
OBJECT_IDS = sorted(set(ENV_IDS) - {"MicroHandParts-v0"})


# -- registry and checkers ---------------------------------------------------------------------
def test_ids_registered_with_string_entry_points() -> None:
    assert set(ENV_IDS) >= {"MicroHand-v0", "MicroHandSparse-v0", "MicroHandGait-v0"}
    for env_id in ("MicroHand-v0", "MicroHandSparse-v0"):
        spec = gym.spec(env_id)
        assert spec.entry_point == "micromanip_env.envs.micro_hand:MicroHandEnv"
    for env_id in ENV_IDS:
        assert isinstance(gym.spec(env_id).entry_point, str) and ":" in gym.spec(env_id).entry_point
    assert gym.make("MicroHand-v0").unwrapped.config.reward_mode == "dense"
    assert gym.make("MicroHandSparse-v0").unwrapped.config.reward_mode == "sparse"
    assert gym.make("MicroHand-v0", reward_mode="planner").unwrapped.config.reward_mode == "planner"


def test_make_with_module_prefix_in_a_fresh_process() -> None:
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('micromanip_env:MicroHand-v0', object='b')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(env.action_space.n, int(info['action_mask'].sum()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    env = gym.make("MicroHand-v0", object="b")
    _, info = env.reset(seed=0)
    assert out.stdout.split()[-2:] == ["223", str(int(info["action_mask"].sum()))]


@pytest.mark.parametrize("env_id", OBJECT_IDS)
@pytest.mark.parametrize("name", OBJECTS)
def test_gymnasium_check_env(env_id: str, name: str, headless) -> None:
    """Every render mode included (``check_env`` remakes the env from its spec for each)."""
    env = gym.make(env_id, object=name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", OBJECT_IDS)
@pytest.mark.parametrize("name", OBJECTS)
def test_sb3_check_env(env_id: str, name: str, capsys) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, object=name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env.unwrapped, warn=True, skip_render_check=True)
    # the one message SB3 prints: it recognised the goal-env interface, as intended
    assert "detected your env to be a GoalEnv" in capsys.readouterr().out


def test_wrapped_check_env_only_warns_about_the_wrapper(headless) -> None:
    env = gym.make("MicroHand-v0", object="b", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    messages = [str(w.message) for w in caught]
    assert all("different from the unwrapped version" in m for m in messages), messages


def test_class_docstring_doctest() -> None:
    result = doctest.testmod(micro_hand, optionflags=doctest.ELLIPSIS, verbose=False)
    assert result.attempted >= 5 and result.failed == 0


def test_spaces() -> None:
    env = gym.make("MicroHand-v0", object="c")
    n = env.unwrapped.model.n_samples
    assert env.action_space == gym.spaces.Discrete(7 + 3 * n)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    for key, size in (("observation", 19), ("achieved_goal", 4), ("desired_goal", 4)):
        assert space[key].shape == (size,) and space[key].dtype == np.float32
        assert np.all(np.isfinite(space[key].low)) and np.all(np.isfinite(space[key].high))
    _, info = env.reset(seed=0)
    assert info["action_mask"].dtype == np.int8 and info["action_mask"].shape == (7 + 3 * n,)
    np.testing.assert_array_equal(env.unwrapped.action_masks(), info["action_mask"])
    assert set(info) >= {"is_success", "cost_so_far", "grasp_quality", "contacts", "resting", "action_mask"}


# -- determinism, pickling, vector envs ---------------------------------------------------------
@pytest.mark.parametrize("env_id", OBJECT_IDS)
def test_same_seed_same_rollout(env_id: str) -> None:
    one = masked_rollout(gym.make(env_id, object="b"), seed=42, n_steps=300)
    two = masked_rollout(gym.make(env_id, object="b"), seed=42, n_steps=300)
    _assert_same(one, two)
    other = masked_rollout(gym.make(env_id, object="b"), seed=43, n_steps=300)
    assert not np.array_equal(one[0][0]["desired_goal"], other[0][0]["desired_goal"])


def test_pickle_mid_episode_continues_identically() -> None:
    env = gym.make("MicroHand-v0", object="b")
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=5)
    for _ in range(6):
        _, _, terminated, _, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
        assert not terminated
    clone = pickle.loads(pickle.dumps(env))
    assert clone.unwrapped.state == env.unwrapped.state
    assert clone.unwrapped._engine is env.unwrapped._engine  # same process: shared model
    for raw in rng.integers(0, 10**6, 60).tolist():
        legal = np.flatnonzero(info["action_mask"])
        action = int(legal[raw % len(legal)])
        step1, step2 = env.step(action), clone.step(action)
        _assert_same(step1, step2)
        info = step1[4]
        if step1[2] or step1[3]:
            reset1, reset2 = env.reset(), clone.reset()  # the pickled np_random continues too
            _assert_same(reset1, reset2)
            info = reset1[1]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(mode: str) -> None:
    kwargs = {"context": "spawn"} if mode == "async" else {}
    envs = gym.make_vec("micromanip_env:MicroHand-v0", num_envs=2, vectorization_mode=mode,
                        vector_kwargs=kwargs, object="b")
    try:
        obs, infos = envs.reset(seed=[0, 1])
        assert obs["observation"].shape == (2, 19)
        rng = np.random.default_rng(0)
        for _ in range(20):
            masks = infos["action_mask"]
            actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
            obs, rewards, _, _, infos = envs.step(actions)
            assert np.all(np.isfinite(rewards))
            assert envs.observation_space.contains(obs)
    finally:
        envs.close()


def test_envs_of_one_configuration_share_the_model() -> None:
    a = gym.make("MicroHand-v0", object="b").unwrapped
    b = gym.make("MicroHandSparse-v0", object="b", mu=0.3).unwrapped
    c = gym.make("MicroHand-v0", object="b", mu=0.35).unwrapped
    assert a._engine is b._engine and a.rules is b.rules
    assert a.model.tables is b.model.tables
    assert c._engine is not a._engine


def test_maskable_ppo_learns_a_few_steps_through_subproc_safe_masks() -> None:
    sb3_contrib = pytest.importorskip("sb3_contrib")
    from sb3_contrib.common.maskable.utils import get_action_masks
    from stable_baselines3.common.env_util import make_vec_env

    vec = make_vec_env("MicroHand-v0", n_envs=2, seed=0, env_kwargs={"object": "b"})
    vec.reset()
    masks = get_action_masks(vec)
    assert masks.shape == (2, 223)
    np.testing.assert_array_equal(masks, np.stack(vec.env_method("action_masks")).astype(bool))
    assert 0 < masks.sum() < masks.size  # a real mask: some actions feasible, most not
    model = sb3_contrib.MaskablePPO("MultiInputPolicy", vec, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    assert model.num_timesteps == 64
    changed = sum(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(before, model.policy.parameters(),
                                                                                        strict=True))
    assert changed >= len(before) // 2  # a gradient step moved the policy
    vec.close()


def test_bench_env_smoke() -> None:
    from micromanip_env.envs.benchmark import bench_env, format_bench

    rows = bench_env(("b",), n_steps=500, repeats=1, memory=True)
    row = rows["objects"]["b"]
    assert row["steps_per_s"] > 0 and row["step_only_per_s"] > 0 and row["reset_s"] > 0
    assert row["tables_bytes"] > 0 and row["engine_bytes"] > 0
    text = format_bench(rows)
    assert "CartPole-v1" in text and "b " in text


def test_another_process_loads_the_tables_from_the_disk_cache() -> None:
    gym.make("MicroHand-v0", object="b").reset(seed=0)  # the session's cache holds b's tables
    code = (
        "import micromanip_env.tables as tables\n"
        "def refuse(*args, **kwargs):\n"
        "    raise AssertionError('tables recomputed instead of loaded')\n"
        "tables.compute_tables = refuse\n"
        "import gymnasium as gym\n"
        "env = gym.make('micromanip_env:MicroHand-v0', object='b')\n"
        "print(env.reset(seed=0)[0]['observation'].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("(19,)")


@pytest.mark.parametrize(("env_id", "copy_info"), [("MicroHandSparse-v0", False), ("MicroHand-v0", True)])
def test_her_relabels_through_compute_reward(env_id: str, copy_info: bool) -> None:
    from stable_baselines3 import DQN, HerReplayBuffer

    env = gym.make(env_id, object="b", config={"max_episode_steps": 16})
    model = DQN(
        "MultiInputPolicy", env, learning_starts=40, buffer_size=500, batch_size=16, seed=0,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 2, "copy_info_dict": copy_info},
    )
    model.learn(80)
    buffer = model.replay_buffer
    replay = buffer.sample(64)
    rewards = replay.rewards.numpy().reshape(-1)
    assert rewards.shape == (64,) and np.all(np.isfinite(rewards))
    achieved = replay.next_observations["achieved_goal"].numpy()
    desired = replay.observations["desired_goal"].numpy()
    if copy_info:  # dense: the stored infos carry the step's terms
        stored = [info for row in buffer.infos[: buffer.pos] for info in row]
        assert len(stored) == buffer.pos and all("step_cost" in info for info in stored)
    else:  # sparse: each sampled reward, relabelled or not, is compute_reward of its goals
        expected = env.unwrapped.compute_reward(achieved, desired, [{}] * len(rewards))
        assert expected.shape == rewards.shape == (64,)
        np.testing.assert_array_equal(rewards, expected)
        assert set(np.unique(rewards)) <= {-1.0, 0.0}
