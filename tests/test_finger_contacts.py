"""Fingers as obstacles of each other (DESIGN §3): the rolling stop next to a parked finger, the
detach back-off clear of the other fingers, and no attach ending next to a parked finger — in the
lattice rules, the env's step kernels and the planners."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from micromanip_env import PlanarObject
from micromanip_env.envs import _step_kernels as kern
from micromanip_env.envs.engine import OBS_SIZE, LatticeEngine
from micromanip_env.lattice import (
    BACKOFF,
    CLOSE,
    DETACH,
    HOME,
    ROTATE_CCW,
    ROTATE_CW,
    LatticeRules,
    LatticeState,
    attach_action,
)

from env_arrays import kernel_arrays
from strategies import small_model, star_polygons


@pytest.fixture(scope="module")
def rules() -> LatticeRules:
    return LatticeRules(small_model("b", 24), 0.01)


def _shapely_near(rules: LatticeRules) -> np.ndarray:
    """The ``near`` table from shapely distances (points and back-off line strings), with the
    pairs within 1e-6 µm of ``2r`` marked ``-1`` (either answer is right there)."""
    l, r = rules.n_samples, rules.model.params.finger_radius
    places = [shapely.Point(p) for p in rules.places]
    out = np.zeros((len(places), len(places)), dtype=np.int64)
    undecided = np.zeros_like(out, dtype=bool)
    for p, a in enumerate(places):
        d = np.array([a.distance(b) for b in places])
        out[p] |= np.where(d < 2 * r, CLOSE, 0)
        undecided[p] |= np.abs(d - 2 * r) < 1e-6
        if p < l:
            seg = shapely.LineString([rules.model.centres[p], rules.park_points[p]])
            d = np.array([seg.distance(b) for b in places])
            out[p] |= np.where(d < 2 * r, BACKOFF, 0)
            undecided[p] |= np.abs(d - 2 * r) < 1e-6
    out[undecided] = -1
    return out


@settings(max_examples=8, deadline=None)
@given(star_polygons(4, 8), st.integers(14, 22))
def test_near_table_matches_shapely_on_random_parts(vertices, n_samples):
    rules = LatticeRules(small_model(PlanarObject.from_vertices(vertices, name="star"), n_samples), 0.01)
    want = _shapely_near(rules)
    decided = want >= 0
    np.testing.assert_array_equal(rules.near.astype(np.int64)[decided], want[decided])
    assert (rules.near & CLOSE).any() and (rules.near[: rules.n_samples] & BACKOFF).any()


def _engine_mask(engine: LatticeEngine, state: LatticeState) -> np.ndarray:
    st_, fs = kernel_arrays(state, 1.0)
    mask = np.zeros(engine.n_actions, dtype=np.int8)
    obs = np.zeros(kern.OBS_GOAL + OBS_SIZE, dtype=np.float32)
    kern.refresh(st_, fs, *engine.step_model(4 * math.pi), mask, obs)
    return mask


def _blocked_rolls(rules: LatticeRules):
    """2-finger held states (finger 2 parked) whose rolling one way is stable and stays on its
    edges but brings a contact finger within ``2r`` of finger 2's park point."""
    model, l = rules.model, rules.n_samples
    pairs = np.argwhere(np.triu(model.tables.stable2, 1))
    for a, b in pairs.tolist():
        for d in (1, -1):
            if not model._can_roll((a, b), d):
                continue
            rolled = [(a - d) % l, (b - d) % l]
            for row in range(l):
                here = rules.near[[a, b], l + row] & CLOSE
                there = rules.near[rolled, l + row] & CLOSE
                if not here.any() and there.any():
                    yield LatticeState(0, (a, b, None), (None, None, row), False, 0.0), d


def test_rolling_stops_next_to_a_parked_finger(rules):
    engine = LatticeEngine(rules)
    found = 0
    for state, d in _blocked_rolls(rules):
        action = ROTATE_CCW if d == 1 else ROTATE_CW
        assert not rules.can_roll(state, d)
        assert not rules.is_legal(state, action, 0.0)
        mask = rules.action_mask(state, d * 10.0)
        assert mask[action] == 0
        np.testing.assert_array_equal(_engine_mask(engine, state), rules.action_mask(state, 1.0))
        # the same grasp rolls with the free finger at home
        home = LatticeState(0, state.contacts, (None, None, HOME), False, 0.0)
        if not (rules.near[[(j - d) % rules.n_samples for j in state.contacts[:2]], 2 * rules.n_samples + 2]
                & CLOSE).any():
            assert rules.can_roll(home, d)
        # rotate-to-goal stops before the parked finger
        assert rules.rotate_toward(state, d * 10.0) is None
        found += 1
    assert found >= 10


def test_held_detach_back_off_keeps_clear_of_the_other_contacts():
    """On the L ``a``, 3-finger grasps the stability tables let ``x`` leave while its back-off
    passes within ``2r`` of another contact finger (near the inner corner): not a legal detach."""
    rules = LatticeRules(small_model("a", 60), 0.01)
    model = rules.model
    engine = LatticeEngine(rules)
    blocked = 0
    for a, b, x in np.argwhere(model.tables.detach3 & rules.detach_clear_held[None, None, :]).tolist():
        if a < b and (rules.near[x, [a, b]] & BACKOFF).any():
            assert not rules.detach3[a, b, x]
            state = LatticeState(0, (a, b, x), (None, None, None), False, 0.0)
            assert model.can_detach((a, b, x), 2) and not rules.can_detach(state, 2)
            assert _engine_mask(engine, state)[DETACH + 2] == 0
            blocked += 1
        elif a < b:
            assert rules.detach3[a, b, x]
    assert blocked > 0


def test_resting_detach_back_off_keeps_clear_of_the_other_fingers(rules):
    model, l = rules.model, rules.n_samples
    engine = LatticeEngine(rules)
    # resting: a contact whose back-off passes a finger parked next to it
    acc = np.flatnonzero(model.tables.accessible & rules.detach_clear_resting)
    resting = 0
    for x in acc.tolist():
        rows = np.flatnonzero(rules.near[x, l : 2 * l] & BACKOFF).tolist()
        if rows:
            state = LatticeState(0, (x, None, None), (None, rows[0], HOME), True, 0.0)
            free = LatticeState(0, (x, None, None), (None, HOME, HOME), True, 0.0)
            assert not rules.can_detach(state, 0) and rules.can_detach(free, 0)
            np.testing.assert_array_equal(_engine_mask(engine, state), rules.action_mask(state, 1.0))
            resting += 1
    assert resting > 0


def test_no_attach_ends_next_to_a_parked_finger(rules):
    model, l = rules.model, rules.n_samples
    engine = LatticeEngine(rules)
    checked = 0
    for row in range(l):
        state = LatticeState(0, (None, None, None), (row, HOME, HOME), True, 0.0)
        mask = rules.attach_mask(state, 1)
        close = (rules.near[:l, l + row] & CLOSE) != 0
        free = LatticeState(0, (None, None, None), (HOME, HOME, HOME), True, 0.0)
        assert not (mask & close).any()
        np.testing.assert_array_equal(mask, rules.attach_mask(free, 1) & ~close)
        kmask = _engine_mask(engine, state)
        np.testing.assert_array_equal(kmask, rules.action_mask(state, 1.0))
        checked += int((close & rules.attach_mask(free, 1)).any())
        j = int(np.flatnonzero(close & rules.attach_mask(free, 1))[0]) if (close & rules.attach_mask(free, 1)).any() \
            else None
        if j is not None:
            assert not rules.is_legal(state, attach_action(1, j, l), 0.0)
    assert checked > 0
    assert model.n_samples == l
