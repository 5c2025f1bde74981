"""The step rules of ``MicroHand-v0`` (``micromanip_env.envs._rules``: success, termination,
truncation, reward) against their plain Python twin, and the one definition shared by the
single env, the batched env and ``compute_reward``."""

from __future__ import annotations

import inspect
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import _env_kernels as ekern
from micromanip_env.envs import _rules
from micromanip_env.envs import _step_kernels as kern
from micromanip_env.envs.config import MicroHandConfig
from micromanip_env.envs.engine import StepModel
from micromanip_env.envs.rewards import episode_rules


# -- the twin --------------------------------------------------------------------------------
def ref_reward(p: dict, success: bool, before: float, after: float, goal: float, cost: float, failed: bool,
               noop: bool, shaping: float) -> float:
    if p["sparse"]:
        return 0.0 if success else -1.0
    value = (p["progress_weight"] * ((abs(before - goal) - abs(after - goal)) * p["theta_max"])
             - p["travel_weight"] * cost / p["rho"])
    if success:
        value += p["success_bonus"]
    if failed:
        value -= p["drop_penalty"]
    if noop:
        value -= p["infeasible_penalty"]
    return value + shaping


def ref_finish(p: dict, steps: int, feasible: bool, success: bool, disturbance_drop: bool, n_legal: float,
               before: float, after: float, goal: float, cost: float) -> dict:
    action_drop = not feasible and p["drop_on_infeasible"]
    dropped = action_drop or disturbance_drop
    dead_end = not success and n_legal == 0.0
    terminated = success or dropped or dead_end
    truncated = (not terminated and steps >= p["max_steps"]) or (0 < p["time_limit"] <= steps)
    noop = not feasible and not action_drop
    reward = ref_reward(p, success, before, after, goal, cost, dropped or dead_end, noop, 0.0)
    return {"reward": reward, "success": success, "dropped": dropped, "dead_end": dead_end,
            "terminated": terminated, "truncated": truncated}


def _rules_of(mode: str, infeasible: str, time_limit: int | None) -> np.ndarray:
    cfg = MicroHandConfig.resolve(None, {"reward_mode": mode, "infeasible_action": infeasible,
                                         "max_episode_steps": 50, "progress_weight": 1.5, "travel_weight": 0.7,
                                         "success_bonus": 9.0, "drop_penalty": 4.0, "infeasible_penalty": 0.3})
    return episode_rules(cfg, cfg.goal_bound + 2 * math.pi, 37.5, time_limit)


def _as_dict(record: np.ndarray) -> dict:
    return {name: record[name][0].item() for name in record.dtype.names}


floats = st.floats(-1.0, 1.0, allow_nan=False)
costs = st.sampled_from([0.0, 12.5, 33.0, 100.0])


@settings(max_examples=300, deadline=None)
@given(mode=st.sampled_from(["sparse", "dense"]), infeasible=st.sampled_from(["noop", "terminate"]),
       time_limit=st.sampled_from([None, 20]), steps=st.integers(0, 60), feasible=st.booleans(),
       success=st.booleans(), disturbance_drop=st.booleans(), n_legal=st.sampled_from([0.0, 1.0, 5.0]),
       before=floats, after=floats, goal=floats, cost=costs)
def test_finish_is_its_twin(mode, infeasible, time_limit, steps, feasible, success, disturbance_drop, n_legal,
                            before, after, goal, cost):
    rules = _rules_of(mode, infeasible, time_limit)
    record = _rules.step_records(1)
    record["steps"], record["feasible"], record["previous_scaled_theta"] = steps, feasible, before
    record["step_cost"], record["pending"] = cost, True
    fs = np.zeros(kern.N_FLOATS)
    fs[kern.N_LEGAL], fs[kern.THETA_SCALED], fs[kern.GOAL_SCALED] = n_legal, after, goal
    outcome = np.array([-1, 0, -1, int(disturbance_drop)], dtype=np.int64)
    ekern.settle(rules, record, success, outcome, fs)
    got = _as_dict(record)
    expected = ref_finish(_as_dict(rules), steps, feasible, success, disturbance_drop, n_legal, before, after,
                          goal, cost)
    compared = 0
    for key, value in expected.items():
        assert got[key] == value and math.copysign(1.0, got[key]) == math.copysign(1.0, value), key
        compared += 1
    assert compared == 6
    assert got["pending"] is False


def test_rewards_are_the_twin_elementwise():
    """``compute_reward``'s kernel over random inputs, both modes: every element is the twin's."""
    rng = np.random.default_rng(3)
    n = 500
    compared = 0
    for mode in ("sparse", "dense"):
        rules = _rules_of(mode, "noop", None)
        p = _as_dict(rules)
        success, failed, noop = (rng.random(n) < 0.3 for _ in range(3))
        before, after, goal = (rng.uniform(-1, 1, n) for _ in range(3))
        cost, shaping = rng.choice([0.0, 10.0, 75.0], n), rng.normal(size=n)
        out = np.empty(n)
        _rules.rewards(rules, success, before, after, goal, cost, failed, noop, shaping, out)
        for i in range(n):
            assert out[i] == ref_reward(p, success[i], before[i], after[i], goal[i], cost[i], failed[i], noop[i],
                                        shaping[i])
            compared += 1
    assert compared == 2 * n


def test_step_model_is_named_and_ordered_as_the_kernel_parameters():
    params = list(inspect.signature(ekern.advance.py_func).parameters)
    n = len(StepModel._fields)
    assert list(StepModel._fields) == params[5 : 5 + n] and params[5 + n] == "rules"
    tables = list(inspect.signature(ekern.reset_state.py_func).parameters)[3 : 3 + n]
    assert tables == list(StepModel._fields)
    assert _rules.StepRecord._fields == _rules.STEP.names


def test_rules_record_rejects_missing_and_unknown_fields():
    import pytest

    fields = _as_dict(_rules_of("dense", "noop", None))
    with pytest.raises(ValueError, match="the rules record has the fields"):
        _rules.rules_record(**{k: v for k, v in fields.items() if k != "rho"})
    with pytest.raises(ValueError, match=r"got .*'bogus'"):
        _rules.rules_record(**fields, bogus=1.0)
