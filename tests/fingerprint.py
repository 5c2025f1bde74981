"""A fingerprint of the model's behaviour: plans, costs, transitions, masks and rewards.

Run ``python -m tests.fingerprint OUT.json`` before and after a change that must not change
behaviour, then ``python -m tests.fingerprint --compare BEFORE.json AFTER.json``. Every section
is a SHA-256 digest of the values it covers (floats by their exact bits) and a count of the
items covered, so two fingerprints agree only if every value agrees.

Sections, for the objects ``a``, ``b``, ``c`` at their default sample counts:

- ``transitions``: ``LatticeRules`` masks and ``apply`` (next state, cost) of every legal action
  from the states a seeded random masked walk visits;
- ``plans-rest`` / ``plans-mid``: stable-rotation plans (found, cost, actions) from the rest start
  and from mid-walk states, and the stable-grasp plans from the rest start for short goals;
- ``oracle``: ``cost_to_go`` on the mid-walk states;
- ``env-<mode>``: single ``MicroHand-v0`` random masked rollouts per reward mode (observations,
  rewards, terminations, masks, infos) and ``compute_reward`` on batches;
- ``vector-<mode>``: the batched env's rollouts per reward mode;
- ``env-disturbed`` / ``vector-disturbed``: the same with every disturbance on.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import sample_masked_actions

OBJECTS = ("a", "b", "c")
REWARD_MODES = ("sparse", "dense", "planner")
#: every disturbance on (``docs/disturbances.md``), for the ``*-disturbed`` sections
DISTURBED = {"slip_probability": 0.1, "loss_probability": 0.05, "theta_noise": 0.01, "contact_noise": 0.5}


class Digest:
    """SHA-256 over canonical encodings of nested values, with a count of the leaves."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()
        self.count = 0

    def add(self, value: Any) -> None:
        h = self._h
        if isinstance(value, dict):
            h.update(b"{")
            for key in sorted(value):
                h.update(repr(key).encode())
                self.add(value[key])
            h.update(b"}")
        elif isinstance(value, list | tuple):
            h.update(b"[")
            for item in value:
                self.add(item)
            h.update(b"]")
        elif isinstance(value, np.ndarray):
            array = np.ascontiguousarray(value)
            h.update(f"{array.dtype.str}{array.shape}".encode())
            if array.dtype == object:
                self.add(array.tolist())
            else:
                h.update(array.tobytes())
            self.count += max(1, array.size)
        elif isinstance(value, float | np.floating):
            h.update(np.float64(value).tobytes())
            self.count += 1
        elif value is None or isinstance(value, bool | int | str | np.integer | np.bool_):
            h.update(repr(value if not isinstance(value, np.generic) else value.item()).encode())
            self.count += 1
        else:
            self.add(vars(value) if hasattr(value, "__dict__") else repr(value))

    def result(self) -> dict[str, Any]:
        return {"sha256": self._h.hexdigest(), "count": self.count}


def _state_key(state: Any) -> tuple:
    return (state.k, tuple(state.contacts), tuple(state.parks), bool(state.resting), float(state.theta))


def walk_states(rules: Any, seed: int, n_walks: int, n_steps: int, goal_range: float) -> list[tuple]:
    """``(state, goal)`` pairs from seeded random walks over the legal actions of ``rules``."""
    from micromanip_env.lattice import LatticeState  # noqa: F401 - the states' type

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_walks):
        goal = float(rng.uniform(-goal_range, goal_range))
        state = rules.initial_state()
        for _ in range(n_steps):
            mask = rules.action_mask(state, goal)
            legal = np.flatnonzero(mask)
            if len(legal) == 0:
                break
            state, _ = rules.apply(state, int(rng.choice(legal)), goal)
            if rules.at_goal(state, goal):
                break
            out.append((state, goal))
    return out


def _plan_record(plan: Any) -> dict[str, Any]:
    return {"found": bool(plan.found), "reason": plan.reason if not plan.found else "",
            "cost": float(plan.cost), "actions": [int(a) for a in plan.actions]}


def _unlimited_reward_budget() -> None:
    """Give the planner reward's oracle a per-query time budget no query reaches: its default
    (1 s) makes a query on a loaded machine count as "no plan" where it would answer on an idle
    one, and the digest must depend on the code alone."""
    from micromanip_env.envs import rewards

    init = rewards.PlannerPotential.__init__
    defaults = list(init.__defaults__)
    defaults[init.__code__.co_varnames[1 : init.__code__.co_argcount].index("time_budget") - (
        init.__code__.co_argcount - 1 - len(defaults))] = 3600.0
    init.__defaults__ = tuple(defaults)


def fingerprint_objects(objects: Iterable[str]) -> dict[str, dict[str, Any]]:
    from planner import StableGraspPlanner, StableRotationPlanner

    _unlimited_reward_budget()

    sections: dict[str, Digest] = {}

    def section(name: str) -> Digest:
        return sections.setdefault(name, Digest())

    for name in objects:
        env = gym.make("MicroHand-v0", object=name)
        rules = env.unwrapped.rules
        model = rules.model
        pairs = walk_states(rules, seed=7, n_walks=30, n_steps=10, goal_range=2 * np.pi)
        digest = section("transitions")
        for state, goal in pairs:
            mask = rules.action_mask(state, goal)
            digest.add([name, _state_key(state), goal, mask])
            for action in np.flatnonzero(mask):
                nxt, cost = rules.apply(state, int(action), goal)
                digest.add([int(action), _state_key(nxt), cost])
        rot = StableRotationPlanner(model, time_budget=600.0)
        grasp = StableGraspPlanner(model, time_budget=600.0)
        digest = section("plans-rest")
        for goal in np.radians([-200.0, -90.0, -20.0, 0.0, 35.0, 120.0, 229.0, 400.0, 720.0]):
            digest.add([name, float(goal), _plan_record(rot.plan(float(goal)))])
        for goal in np.radians([-40.0, 25.0, 60.0]):
            digest.add([name, "grasp", float(goal), _plan_record(grasp.plan(float(goal)))])
        digest = section("plans-mid")
        chosen = pairs[:: max(1, len(pairs) // 40)][:40]
        for state, goal in chosen:
            digest.add([name, _state_key(state), goal, _plan_record(rot.plan(goal, start=state))])
        digest = section("oracle")
        states = [s for s, _ in chosen]
        goals = np.array([g for _, g in chosen])
        digest.add([name, rot.cost_to_go(states, goals)])
        env.close()

        for mode in REWARD_MODES:
            _single_rollouts(section(f"env-{mode}"), name, mode)
            _vector_rollouts(section(f"vector-{mode}"), name, mode)
        _single_rollouts(section("env-disturbed"), name, "dense", **DISTURBED)
        _vector_rollouts(section("vector-disturbed"), name, "dense", **DISTURBED)
    return {key: digest.result() for key, digest in sorted(sections.items())}


def _single_rollouts(digest: Digest, name: str, mode: str, n_steps: int = 300, **config: Any) -> None:
    env = gym.make("MicroHand-v0", object=name, reward_mode=mode, **config)
    rng = np.random.default_rng(11)
    obs, info = env.reset(seed=11)
    digest.add([name, mode, obs, info])
    achieved, desired = [], []
    for _ in range(n_steps):
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        obs, reward, terminated, truncated, info = env.step(action)
        digest.add([action, obs, float(reward), bool(terminated), bool(truncated), info])
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        if terminated or truncated:
            obs, info = env.reset()
            digest.add(["reset", obs, info])
    batch_info = [{}] * len(achieved)
    digest.add(env.unwrapped.compute_reward(np.array(achieved), np.array(desired)[::-1], batch_info))
    env.close()


def _vector_rollouts(digest: Digest, name: str, mode: str, n_envs: int = 16, n_steps: int = 60,
                     **config: Any) -> None:
    env = gym.make_vec("MicroHand-v0", num_envs=n_envs, vectorization_mode="vector_entry_point",
                       object=name, reward_mode=mode, **config)
    rng = np.random.default_rng(13)
    obs, info = env.reset(seed=13)
    digest.add([name, mode, obs, info])
    for _ in range(n_steps):
        actions = sample_masked_actions(info["action_mask"], rng)
        obs, reward, terminated, truncated, info = env.step(actions)
        digest.add([actions, obs, reward, terminated, truncated, info])
    env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", help="write the fingerprint (JSON) here")
    parser.add_argument("--objects", nargs="+", default=list(OBJECTS))
    parser.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args(argv)
    if args.compare:
        before, after = (json.loads(Path(p).read_text(encoding="utf-8")) for p in args.compare)
        same = True
        for key in sorted(set(before) | set(after)):
            a, b = before.get(key), after.get(key)
            verdict = "same" if a == b else "DIFFERENT"
            same &= a == b
            count = (a or b or {}).get("count")
            print(f"{key:16s} {verdict:9s} ({count} values)")
        print("identical" if same else "fingerprints differ")
        return 0 if same else 1
    result = fingerprint_objects(args.objects)
    text = json.dumps(result, indent=1, sort_keys=True)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
