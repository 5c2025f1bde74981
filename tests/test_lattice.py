"""The shared lattice semantics (DESIGN §3.1): action vocabulary, legality, effects, costs."""

from __future__ import annotations

import numpy as np
import pytest

from micromanip_env.lattice import (
    ATTACH,
    DETACH,
    LIFT,
    ROTATE_CCW,
    ROTATE_CW,
    ROTATE_TO_GOAL,
    IllegalActionError,
    LatticeRules,
    LatticeState,
    attach_action,
    decode_action,
    n_actions,
)


@pytest.fixture(scope="module")
def rules(models):
    return LatticeRules(models["b"])


def _pickup(rules):
    i, j = (int(x) for x in np.argwhere(rules.tables.pickup2)[0])
    return i, j


def _lifted(rules, theta_goal=1.0):
    i, j = _pickup(rules)
    s = rules.initial_state()
    s, _ = rules.apply(s, attach_action(0, i, rules.n_samples), theta_goal)
    s, _ = rules.apply(s, attach_action(1, j, rules.n_samples), theta_goal)
    s, _ = rules.apply(s, LIFT, theta_goal)
    return s


def test_action_numbering_is_the_design_vocabulary():
    l = 72
    assert n_actions(l) == 7 + 3 * l
    assert decode_action(0, l).kind == "lift"
    assert decode_action(1, l).kind == "rotate+"
    assert decode_action(2, l).kind == "rotate-"
    assert decode_action(3, l).kind == "rotate-to-goal"
    assert decode_action(5, l) == ("detach", 1, None)
    assert decode_action(7 + 2 * l + 5, l) == ("attach", 2, 5)
    assert attach_action(1, 3, l) == 7 + l + 3
    for bad in (-1, 7 + 3 * l):
        with pytest.raises(ValueError, match=r"outside the action space \[0, 222\]"):
            decode_action(bad, l)
    with pytest.raises(TypeError):
        decode_action(1.0, l)


def test_w_rot_validation(models):
    for bad in (-0.1, float("nan"), float("inf"), "x"):
        with pytest.raises(ValueError, match="w_rot must be a finite number ≥ 0"):
            LatticeRules(models["b"], w_rot=bad)


def test_initial_state_and_resting_rules(rules):
    s = rules.initial_state()
    assert s == LatticeState(0, (None, None, None), (-1, -1, -1), True, 0.0)
    mask = rules.action_mask(s, 1.0)
    assert mask.dtype == np.int8 and mask.shape == (rules.n_actions,)
    assert mask[[LIFT, ROTATE_CCW, ROTATE_CW, ROTATE_TO_GOAL]].sum() == 0
    for f in range(3):
        block = mask[ATTACH + f * rules.n_samples: ATTACH + (f + 1) * rules.n_samples].astype(bool)
        np.testing.assert_array_equal(block, rules.tables.accessible)
    # an inaccessible sample (on the resting edge) cannot be touched
    low = int(np.flatnonzero(~rules.tables.accessible)[0])
    with pytest.raises(IllegalActionError):
        rules.apply(s, attach_action(0, low, rules.n_samples), 1.0)


def test_resting_attach_costs_and_free_detach(rules):
    i, _ = _pickup(rules)
    s = rules.initial_state()
    s1, cost = rules.apply(s, attach_action(2, i, rules.n_samples), 1.0)
    assert cost == pytest.approx(rules.attach_cost_resting[rules.n_samples + 2, i])
    assert s1.contacts == (None, None, i) and s1.parks == (-1, -1, None)
    # resting: detach is always allowed and parks the finger off the contact
    s2, cost = rules.apply(s1, DETACH + 2, 1.0)
    assert cost == rules.detach_cost and s2.parks[2] == i and s2.contacts[2] is None
    assert s2.resting
    # a single contact cannot lift, nor can an empty hand
    assert not rules.is_legal(s1, LIFT, 1.0)
    # fingers may not attach too close to one another
    mask = rules.attach_mask(s1, 0)
    assert not mask[rules.separated[i] == 0].any()


def test_lift_then_rotation_rules(rules):
    s = _lifted(rules)
    assert not s.resting
    assert not rules.is_legal(s, LIFT, 1.0)
    rolled = 0
    for action, direction in ((ROTATE_CCW, 1), (ROTATE_CW, -1)):
        assert rules.model.can_roll(s.contacts, direction)  # this grasp rolls both ways
        assert rules.is_legal(s, action, 1.0)
        new, cost = rules.apply(s, action, 1.0)
        assert new.k == direction and new.theta == pytest.approx(direction * rules.dtheta)
        assert new.contacts == rules.model.roll(s.contacts, direction)
        assert cost == pytest.approx(rules.w_rot * rules.rho * rules.dtheta)
        rolled += 1
    assert rolled == 2
    # held with two fingers: no detach
    assert not rules.is_legal(s, DETACH + 0, 1.0)


def test_held_attach_needs_a_stable_three_finger_result(rules):
    s = _lifted(rules)
    mask = rules.attach_mask(s, 2)
    a, b = s.contacts[0], s.contacts[1]
    np.testing.assert_array_equal(mask, rules.tables.stable3[a, b])
    j = int(np.flatnonzero(mask)[0])
    s3, cost = rules.apply(s, attach_action(2, j, rules.n_samples), 1.0)
    assert cost == pytest.approx(rules.attach_cost_held[rules.n_samples + 2, j])
    for f in range(3):
        assert rules.is_legal(s3, DETACH + f, 1.0) == rules.model.can_detach(s3.contacts, f)
    # a finger already in contact cannot attach again
    with pytest.raises(IllegalActionError, match="already in contact"):
        rules.apply(s3, attach_action(0, (j + 5) % rules.n_samples, rules.n_samples), 1.0)


def _lifted_at(rules, i, j, theta_goal=1.0):
    s = rules.initial_state()
    s, _ = rules.apply(s, attach_action(0, i, rules.n_samples), theta_goal)
    s, _ = rules.apply(s, attach_action(1, j, rules.n_samples), theta_goal)
    s, _ = rules.apply(s, LIFT, theta_goal)
    return s


def test_rotate_toward_goal_stops_exactly_at_the_goal_or_at_the_limit(rules):
    s = _lifted(rules)
    n_cw, n_ccw = rules.model.rotation_limits(s.contacts)
    assert n_ccw >= 1 and n_cw >= 1  # this grasp rolls both ways
    goal = (n_ccw - 0.5) * rules.dtheta
    end, cost = rules.apply(s, ROTATE_TO_GOAL, goal)
    assert end.theta == goal and end.k == n_ccw - 1
    assert cost == pytest.approx(rules.w_rot * rules.rho * goal)
    assert rules.at_goal(end, goal)
    far = (n_ccw + 3.3) * rules.dtheta
    end, _ = rules.apply(s, ROTATE_TO_GOAL, far)
    assert end.k == n_ccw and end.theta == pytest.approx(n_ccw * rules.dtheta)
    assert not rules.is_legal(end, ROTATE_TO_GOAL, far)  # at its limit
    far_cw = -(n_cw + 2.5) * rules.dtheta
    end, _ = rules.apply(s, ROTATE_TO_GOAL, far_cw)
    assert end.k == -n_cw
    # a grasp that cannot roll counter-clockwise: rotate-toward a goal that way is illegal
    blocked = [(int(i), int(j)) for i, j in np.argwhere(rules.tables.pickup2)
               if rules.model.rotation_limits((int(i), int(j), None))[1] == 0]
    assert blocked
    stuck = _lifted_at(rules, *blocked[0], theta_goal=far)
    assert not rules.is_legal(stuck, ROTATE_TO_GOAL, far)


def test_mask_equals_legality_on_random_walks(rules):
    rng = np.random.default_rng(0)
    for episode in range(15):
        s = rules.initial_state()
        goal = float(rng.uniform(-np.pi, np.pi))
        for _ in range(25):
            mask = rules.action_mask(s, goal)
            sample = rng.choice(rules.n_actions, 40, replace=False)
            for a in sample:
                assert bool(mask[a]) == rules.is_legal(s, int(a), goal), (episode, s, a)
            legal = np.flatnonzero(mask)
            if not len(legal):
                break
            s, cost = rules.apply(s, int(rng.choice(legal)), goal)
            assert np.isfinite(cost) and cost >= 0
            if not s.resting:
                assert rules.model.is_stable(s.contacts)


def test_finger_positions(rules):
    s = rules.initial_state()
    np.testing.assert_allclose(rules.finger_positions(s), rules.home)
    s = _lifted(rules)
    pos = rules.finger_positions(s)
    np.testing.assert_allclose(pos[0], rules.model.centres[s.contacts[0]])
    np.testing.assert_allclose(pos[2], rules.home[2])
