"""The batched ``MicroHand-v0`` (``vectorization_mode="vector_entry_point"``) against a
``SyncVectorEnv`` of single environments: the same seeds and actions give the same
trajectories (observations, rewards, terminations, truncations, masks, infos) across
autoresets, in every reward mode; seeding, options, action checks and spaces."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import MicroHandVectorEnv, sample_masked_actions
from micromanip_env.envs._vector_kernels import sample_masked


def _pair(env_id: str, n: int, **kwargs):
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kwargs)
    return batched, sync


def _contacts_of_sync(column: np.ndarray) -> np.ndarray:
    return np.array([[-1 if j is None else j for j in grasp] for grasp in column], dtype=np.int64)


def _assert_same_infos(batched: dict, sync: dict) -> None:
    assert list(batched) == list(sync)
    for key, value in sync.items():
        expected = _contacts_of_sync(value) if key == "contacts" else value
        got = batched[key]
        assert got.dtype == expected.dtype, key
        np.testing.assert_array_equal(got, expected, err_msg=key)


def _assert_same_obs(batched: dict, sync: dict) -> None:
    assert list(batched) == list(sync)
    for key in sync:
        assert batched[key].dtype == sync[key].dtype == np.float32
        np.testing.assert_array_equal(batched[key], sync[key], err_msg=key)


def _actions(infos: dict, rng: np.random.Generator, n_actions: int, wild: float) -> np.ndarray:
    """Masked random actions, a fraction ``wild`` of them anywhere in the action space."""
    actions = sample_masked_actions(infos["action_mask"], rng)
    anywhere = rng.integers(0, n_actions, size=actions.shape)
    actions = np.where(rng.random(actions.shape) < wild, anywhere, actions)
    return np.where(actions < 0, 0, actions)


def _compare(env_id: str, n: int, n_steps: int, seed: int, wild: float = 0.0, all_pending: bool = False,
             counts: dict | None = None, **kwargs) -> int:
    """Step both vector envs with the same actions; returns the number of episode ends.
    ``all_pending``: the batched env decides every success on the float32 goals; ``counts``
    receives the rows so decided (``decided``) and the successes (``successes``)."""
    batched, sync = _pair(env_id, n, **kwargs)
    counts = {} if counts is None else counts
    counts.update(decided=0, successes=0)
    if all_pending:
        rules = batched.unwrapped._rules
        rules["sure_success"], rules["sure_failure"] = -1.0, np.inf
        finish = batched.unwrapped._finish_pending

        def counting(rows: np.ndarray) -> None:
            counts["decided"] += len(rows)
            finish(rows)

        batched.unwrapped._finish_pending = counting
    rng = np.random.default_rng(seed)
    obs_b, infos_b = batched.reset(seed=seed)
    obs_s, infos_s = sync.reset(seed=seed)
    _assert_same_obs(obs_b, obs_s)
    _assert_same_infos(infos_b, infos_s)
    n_actions = int(batched.single_action_space.n)
    ends = 0
    for _ in range(n_steps):
        np.testing.assert_array_equal(batched.unwrapped.action_masks(), infos_s["action_mask"])
        actions = _actions(infos_b, rng, n_actions, wild)
        obs_b, rew_b, term_b, trunc_b, infos_b = batched.step(actions)
        obs_s, rew_s, term_s, trunc_s, infos_s = sync.step(actions)
        _assert_same_obs(obs_b, obs_s)
        assert rew_b.dtype == rew_s.dtype == np.float64
        np.testing.assert_array_equal(rew_b, rew_s)
        np.testing.assert_array_equal(term_b, term_s)
        np.testing.assert_array_equal(trunc_b, trunc_s)
        _assert_same_infos(infos_b, infos_s)
        ends += int(np.sum(term_b | trunc_b))
        counts["successes"] += int(np.sum(infos_b["is_success"]))
    batched.close()
    sync.close()
    return ends


@pytest.mark.parametrize("env_id", ["MicroHand-v0", "MicroHandSparse-v0"])
@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_same_trajectories_as_sync_vector_env(env_id: str, name: str) -> None:
    ends = _compare(env_id, 6, 240, seed=10, object=name, config={"max_episode_steps": 40})
    assert ends >= 30  # many autoresets


@pytest.mark.parametrize("policy", ["terminate", "noop"])
def test_same_trajectories_with_infeasible_actions(policy: str) -> None:
    ends = _compare("MicroHand-v0", 5, 200, seed=3, wild=0.1, object="b", infeasible_action=policy,
                    config={"max_episode_steps": 50})
    assert ends >= 10


def test_same_trajectories_with_time_limit_and_loose_tolerance() -> None:
    # the max_episode_steps keyword is gym.make's TimeLimit; a loose tolerance succeeds off-lattice
    _compare("MicroHand-v0", 5, 150, seed=5, object="b", max_episode_steps=25, goal_tolerance=0.05)


@pytest.mark.parametrize("tolerance", [1e-6, 0.05])
def test_success_on_the_float32_goals_matches(tolerance: float) -> None:
    """Every held step's success decided on the float32 goals, successes among them (short
    goals, so that random masked steps reach them)."""
    counts: dict = {}
    _compare("MicroHand-v0", 5, 150, seed=8, all_pending=True, counts=counts, object="b",
             goal_tolerance=tolerance, goal_range=(-0.2, 0.2), config={"max_episode_steps": 40})
    assert counts["decided"] >= 100
    assert counts["successes"] >= 3


def test_same_trajectories_in_planner_mode() -> None:
    _compare("MicroHand-v0", 3, 50, seed=1, object="b", reward_mode="planner", config={"max_episode_steps": 20})


def test_reset_mask_and_goal_options_match_sync() -> None:
    batched, sync = _pair("MicroHand-v0", 4, object="b")
    batched.reset(seed=0)
    sync.reset(seed=0)
    rng = np.random.default_rng(0)
    batched.step(a := sample_masked_actions(batched.unwrapped.action_masks(), rng))
    sync.step(a)
    mask = np.array([True, False, True, False])
    obs_b, infos_b = batched.reset(seed=[None, None, 9, None], options={"reset_mask": mask.copy()})
    obs_s, infos_s = sync.reset(seed=[None, None, 9, None], options={"reset_mask": mask.copy()})
    _assert_same_obs(obs_b, obs_s)
    np.testing.assert_array_equal(infos_b["_action_mask"], mask)
    for key in ("action_mask", "theta", "resting", "cost_so_far"):
        np.testing.assert_array_equal(infos_b[key][mask], infos_s[key][mask])
    obs_b, _ = batched.reset(options={"theta_goal": 1.0})
    obs_s, _ = sync.reset(options={"theta_goal": 1.0})
    _assert_same_obs(obs_b, obs_s)
    np.testing.assert_array_equal(batched.unwrapped.theta_goal, np.full(4, 1.0))
    batched.reset(options={"theta_goal": [0.1, 0.2, 0.3, 0.4]})
    np.testing.assert_array_equal(batched.unwrapped.theta_goal, [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(ValueError, match="outside"):
        batched.reset(options={"theta_goal": 10.0})
    with pytest.raises(ValueError, match="unknown reset option"):
        batched.reset(options={"goal": 1.0})
    with pytest.raises(ValueError, match="reset_mask"):
        batched.reset(options={"reset_mask": np.zeros(4, dtype=bool)})


# -- seeding -------------------------------------------------------------------------------------
def test_env_i_plays_the_single_env_episode_of_seed_plus_i() -> None:
    envs = gym.make_vec("MicroHand-v0", num_envs=5, vectorization_mode="vector_entry_point", object="b")
    single = gym.make("MicroHand-v0", object="b")
    obs, _ = envs.reset(seed=100)
    for i in range(5):
        single_obs, _ = single.reset(seed=100 + i)
        assert envs.unwrapped.theta_goal[i] == single.unwrapped.theta_goal
        np.testing.assert_array_equal(obs["desired_goal"][i], single_obs["desired_goal"])
    envs.reset(seed=[7, None, 8, None, 9])
    for i, seed in ((0, 7), (2, 8), (4, 9)):
        single.reset(seed=seed)
        assert envs.unwrapped.theta_goal[i] == single.unwrapped.theta_goal
    assert envs.unwrapped.np_random_seed[0] == 7


def _trajectory(seed: int, threads: int = 1) -> list[np.ndarray]:
    envs = gym.make_vec("MicroHand-v0", num_envs=64, vectorization_mode="vector_entry_point", object="b",
                        config={"max_episode_steps": 15}, threads=threads)
    rng = np.random.default_rng(seed)
    obs, infos = envs.reset(seed=seed)
    out = [obs["observation"]]
    for _ in range(60):
        obs, rewards, terminated, truncated, infos = envs.step(sample_masked_actions(infos["action_mask"], rng).clip(0))
        out += [obs["observation"], obs["desired_goal"], rewards, terminated, truncated]
    return out


def test_seeded_runs_are_reproducible_and_thread_independent() -> None:
    first = _trajectory(4)
    for again in (_trajectory(4), _trajectory(4, threads=2)):
        for x, y in zip(first, again, strict=True):
            np.testing.assert_array_equal(x, y)
    other = _trajectory(5)
    assert any(not np.array_equal(x, y) for x, y in zip(first, other, strict=True))


# -- actions -------------------------------------------------------------------------------------
def test_out_of_range_and_malformed_actions_raise() -> None:
    envs = gym.make_vec("MicroHand-v0", num_envs=3, vectorization_mode="vector_entry_point", object="b")
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros(3, dtype=np.int64))
    envs.reset(seed=0)
    n = envs.single_action_space.n
    with pytest.raises(ValueError, match=r"action\(s\) \[-1\] of environment\(s\) \[1\] outside"):
        envs.step(np.array([0, -1, 0]))
    with pytest.raises(ValueError, match=f"Discrete\\({n}\\)"):
        envs.step(np.array([n, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.array([0, 0]))
    with pytest.raises(TypeError, match="integers"):
        envs.step(np.array([0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="num_envs"):
        MicroHandVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="unknown"):
        MicroHandVectorEnv(num_envs=2, colour="red")


def test_actions_of_autoresetting_envs_are_ignored_as_by_sync() -> None:
    batched, sync = _pair("MicroHand-v0", 2, object="b", infeasible_action="terminate")
    batched.reset(seed=0)
    sync.reset(seed=0)
    bad = np.array([5, 5])  # detach a free finger: infeasible, the object drops
    _, _, term_b, _, _ = batched.step(bad)
    _, _, term_s, _, _ = sync.step(bad)
    assert term_b.all() and term_s.all()
    obs_b, rew_b, _, _, infos_b = batched.step(np.array([-1, 10**6]))  # both autoreset
    obs_s, rew_s, _, _, infos_s = sync.step(np.array([-1, 10**6]))
    _assert_same_obs(obs_b, obs_s)
    _assert_same_infos(infos_b, infos_s)
    np.testing.assert_array_equal(rew_b, rew_s)


def test_sample_masked_matches_its_reference() -> None:
    rng = np.random.default_rng(3)
    masks = (rng.random((200, 31)) < 0.1).astype(np.int8)
    masks[0] = 0
    uniforms = rng.random(200)
    out = np.empty(200, dtype=np.int64)
    sample_masked(masks, uniforms, out)
    for mask, u, got in zip(masks, uniforms, out, strict=True):
        legal = np.flatnonzero(mask)
        assert got == (legal[int(u * legal.size)] if legal.size else -1)


# -- spaces and registry -------------------------------------------------------------------------
def test_spaces_dtypes_and_registry() -> None:
    spec = gym.spec("MicroHandSparse-v0")
    assert spec.vector_entry_point == "micromanip_env.envs.vector:MicroHandVectorEnv"
    envs = gym.make_vec("MicroHandSparse-v0", num_envs=3, object="a")  # the vector entry point by default
    assert isinstance(envs.unwrapped, MicroHandVectorEnv)
    assert envs.unwrapped.config.reward_mode == "sparse"
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = gym.make("MicroHandSparse-v0", object="a")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.action_space == gym.spaces.MultiDiscrete([single.action_space.n] * 3)
    obs, infos = envs.reset(seed=0)
    assert obs in envs.observation_space
    masks = envs.unwrapped.action_masks()
    assert masks.dtype == np.int8 and masks.shape == (3, single.action_space.n)
    np.testing.assert_array_equal(masks, infos["action_mask"])
    rng = np.random.default_rng(0)
    ended = np.zeros(3, dtype=bool)
    for _ in range(30):
        obs, rewards, terminated, truncated, infos = envs.step(sample_masked_actions(masks, rng).clip(0))
        masks = envs.unwrapped.action_masks()
        assert obs in envs.observation_space
        assert terminated.dtype == truncated.dtype == np.bool_ and rewards.shape == (3,)
        recomputed = envs.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
        np.testing.assert_array_equal(recomputed[~ended], rewards[~ended])  # not the autoreset rows
        ended = terminated | truncated
    frames = gym.make_vec("MicroHand-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          render_mode="rgb_array", object="b")
    frames.reset(seed=0)
    pictures = frames.render()
    assert len(pictures) == 2 and pictures[0].ndim == 3 and pictures[0].dtype == np.uint8


def test_docstring_example() -> None:
    import doctest

    from micromanip_env.envs import vector

    result = doctest.testmod(vector, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
