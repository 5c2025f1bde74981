"""Optimal-action sets (agents.optimal_sets): Bellman's equation against the planner's
cost-to-go, the replay of a task dataset, the file, and BC on the sets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401  (registers the environments)

pytest.importorskip("torch")
pytest.importorskip("minari")

from agents.bc import BCConfig, train_bc
from agents.demos import Demonstrations, load_demonstrations
from agents.expert import PlannerExpert
from agents.optimal_sets import optimal_action_sets, optimal_actions, read_action_sets, write_action_sets
from agents.tasks import TASK_DATASETS, record_task_dataset


def _random_states(env, n_episodes, steps, seed):
    """Lattice states (with goals and masks) a uniform masked random policy visits."""
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    out = []
    for e in range(n_episodes):
        _, info = env.reset(seed=seed + e)
        for _ in range(steps):
            mask = info["action_mask"]
            out.append((base.state, base.theta_goal, mask.copy()))
            _, _, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(mask))))
            if terminated or truncated:
                break
    return out


@pytest.mark.parametrize("obj", ["b", "c"])
def test_least_q_is_the_cost_to_go_and_the_expert_acts_in_the_set(obj):
    env = gym.make("MicroHandGait-v0", object=obj)
    expert = PlannerExpert(env)
    planner, rules = expert.planner, env.unwrapped.rules
    n_checked = n_ties = 0
    for state, goal, mask in _random_states(env, 12, 10, seed=3):
        optimal, q = optimal_actions(rules, planner, state, goal, mask)
        v = planner.cost_to_go([state], goal)[0]
        if not np.isfinite(v):
            assert not optimal.any() and not np.isfinite(q).any()
            continue
        assert q.min() == pytest.approx(v, rel=1e-9, abs=1e-6)
        assert np.all(mask[optimal] == 1) and np.all(np.isinf(q[mask == 0]))
        plan = planner.plan(goal, start=state)
        assert plan.found and plan.actions and optimal[plan.actions[0]], (state, goal, plan.actions[:3])
        n_checked += 1
        n_ties += int(optimal.sum() > 1)
    assert n_checked >= 30, n_checked
    assert n_ties >= 1, "no state with two optimal actions: the sets were never tested"


@pytest.fixture(scope="module")
def gait_dataset(minari_root):
    record_task_dataset("gait-b", 3, seed=0, progress=False)
    return load_demonstrations(TASK_DATASETS["gait-b"])


def test_dataset_sets_hold_the_demonstrated_actions(gait_dataset, tmp_path):
    demos = gait_dataset
    sets = optimal_action_sets("gait-b", demos, progress=False)
    assert sets.shape == demos.masks.shape and sets.dtype == np.int8
    rows = np.arange(len(demos))
    assert np.all(sets[rows, demos.actions] == 1)
    assert np.all(sets[demos.masks == 0] == 0)
    assert (sets.sum(1) > 1).any()
    # the file: round trip, another dataset, corrupt bytes
    path = write_action_sets(tmp_path / "sets.npz", sets, demos)
    assert np.array_equal(read_action_sets(path, demos), sets)
    other = Demonstrations(demos.observations, np.roll(demos.actions, 1), demos.masks, demos.rewards, demos.episodes)
    assert read_action_sets(path, other) is None
    path.write_bytes(path.read_bytes()[:50])
    assert read_action_sets(path, demos) is None
    assert read_action_sets(tmp_path / "missing.npz", demos) is None


def test_a_replay_that_leaves_the_dataset_is_refused(gait_dataset):
    demos = gait_dataset
    obs = {k: v.copy() for k, v in demos.observations.items()}
    obs["observation"][2, 0] += 0.5
    with pytest.raises(ValueError, match="differs from the dataset"):
        optimal_action_sets("gait-b", Demonstrations(obs, demos.actions, demos.masks, demos.rewards, demos.episodes),
                            progress=False)


def test_bc_on_the_sets(gait_dataset):
    demos = gait_dataset
    sets = optimal_action_sets("gait-b", demos, progress=False)
    space = gym.make("MicroHandGait-v0", object="b").observation_space
    config = BCConfig(hidden_sizes=(64, 64), epochs=150, batch_size=32, validation_fraction=0.0, seed=0)
    policy, history = train_bc(demos, config, observation_space=space, progress=False, targets=sets)
    assert history["loss"][-1] < history["loss"][0]
    assert history["train_accuracy"][-1] > 0.9
    assert policy.metadata["bc_targets"] == "optimal-set"
    bad = sets.copy()
    bad[0] = 0
    with pytest.raises(ValueError, match="transition 0 is empty"):
        train_bc(demos, config, progress=False, targets=bad)
    bad = sets.copy()
    bad[1, demos.actions[1]] = 0
    others = (demos.masks[1] == 1) & (np.arange(bad.shape[1]) != demos.actions[1])
    bad[1, np.flatnonzero(others)[:1]] = 1
    with pytest.raises(ValueError, match="leaves out the demonstrated action"):
        train_bc(demos, config, progress=False, targets=bad)
    bad = sets.copy()
    bad[2, np.flatnonzero(demos.masks[2] == 0)[0]] = 1
    with pytest.raises(ValueError, match="infeasible"):
        train_bc(demos, config, progress=False, targets=bad)
    with pytest.raises(ValueError, match="shape"):
        train_bc(demos, config, progress=False, targets=sets[:-1])
