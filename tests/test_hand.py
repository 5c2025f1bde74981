"""HandParams validation and the HandModel API: predicates, rolling, rotation limits."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from micromanip_env import HandModel, HandParams, PlanarObject

from reference_model import ref_contains, ref_pull_wrenches, ref_quality, ref_triangles


def refined_rotation_limits(m, grasp, tol: float = 1e-9) -> tuple[float, float]:
    """Rotation limits ``(θ_lo, θ_hi)`` (rad, relative to the grasp's lattice orientation)
    refined below the lattice step by bisection between the last stable lattice step and the
    first unstable one (a check of :meth:`HandModel.stable_at` against the lattice limits)."""
    g = m.check_grasp(grasp)
    n_cw, n_ccw = m.rotation_limits(g)
    out = []
    for direction, n in ((-1, n_cw), (1, n_ccw)):
        lo, hi = n * m.dtheta, (n + 1) * m.dtheta
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if m.stable_at(g, direction * mid):
                lo = mid
            else:
                hi = mid
        out.append(direction * lo)
    return out[0], out[1]


def test_hand_defaults_and_units():
    p = HandParams()
    assert (p.finger_radius, p.mu, p.pull_off, p.max_push, p.hold_wrench) == (35.0, 0.3, 1.0, 10.0, 0.4)
    assert (p.substrate_pull_off, p.clearance, p.vertex_margin, p.substrate_band) == (1.0, 2.0, 2.0, 2.0)
    assert p.detach_distance == p.finger_radius
    assert HandParams(finger_radius=20).detach_distance == 20
    with pytest.raises(AttributeError):
        p.mu = 0.5  # frozen


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("finger_radius", 0, "finger_radius must be > 0"),
        ("finger_radius", -1, "finger_radius must be > 0"),
        ("mu", -0.1, "mu must be ≥ 0"),
        ("pull_off", -1, "pull_off must be ≥ 0"),
        ("max_push", 0, "max_push must be > 0"),
        ("hold_wrench", 0, "hold_wrench must be > 0"),
        ("substrate_pull_off", -2, "substrate_pull_off must be ≥ 0"),
        ("clearance", -1, "clearance must be ≥ 0"),
        ("vertex_margin", float("nan"), "vertex_margin must be finite"),
        ("substrate_band", float("inf"), "substrate_band must be finite"),
        ("detach_distance", 0, "detach_distance must be > 0"),
    ],
)
def test_impossible_hand_parameters_are_rejected(field, value, message):
    with pytest.raises(ValueError, match=message):
        HandParams(**{field: value})


def test_hand_params_type_and_unknown_keys():
    with pytest.raises(TypeError, match="mu must be a real number"):
        HandParams(mu="0.3")
    with pytest.raises(ValueError, match=r"unknown HandParams key\(s\) \['radius'\].*finger_radius"):
        HandParams.from_dict({"radius": 30})
    assert HandParams.from_dict({"mu": 0.5}).mu == 0.5


def test_model_constructor_validation():
    with pytest.raises(ValueError, match="unknown built-in"):
        HandModel("nope")
    with pytest.raises(TypeError, match="PlanarObject"):
        HandModel(42)
    with pytest.raises(ValueError, match="n_samples must be ≥ 8"):
        HandModel("b", n_samples=4)
    with pytest.raises(TypeError, match="HandParams"):
        HandModel("b", params={"mu": 0.3})


def test_bad_grasps_are_rejected(models):
    m = models["b"]
    with pytest.raises(ValueError, match="tuple of 3"):
        m.is_stable((1, 2))
    with pytest.raises(ValueError, match=r"sample 72 outside \[0, 71\]"):
        m.is_stable((1, 72, None))
    with pytest.raises(ValueError, match="same sample"):
        m.is_stable((5, 5, None))
    with pytest.raises(TypeError, match="int sample or None"):
        m.is_stable((1.5, 2, None))
    with pytest.raises(ValueError, match="finger must be 0, 1 or 2"):
        m.can_detach((1, 20, 40), 3)


def test_model_dtheta_and_public_calls(models):
    m = models["b"]
    assert math.degrees(m.dtheta) == pytest.approx(22.67, abs=0.01)
    g = (24, 38, None)
    assert m.grasp_quality(g) == pytest.approx(ref_quality(m.triangles[[24, 38]]), rel=1e-9)
    assert m.is_stable(g) == (m.grasp_quality(g) >= m.params.hold_wrench and m.is_admissible(g))
    assert m.can_pick_up(g)


def _stable_grasps(m, k, rng, n):
    idx = np.argwhere(m.tables.stable2 if k == 2 else m.tables.stable3)
    return [tuple(int(x) for x in idx[i]) for i in rng.choice(len(idx), n)]


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_predicates_follow_their_definitions(models, name):
    m = models[name]
    rng = np.random.default_rng(11)
    tri_ref = ref_triangles(m.samples.points, m.samples.normals, m.params.mu, m.params.pull_off,
                            m.params.max_push, m.rho)
    pulls = ref_pull_wrenches(m.samples.points, m.samples.normals, m.params.pull_off, m.rho)
    for a, b, c in _stable_grasps(m, 3, rng, 40):
        g = (a, b, c)
        assert m.is_stable(g)
        for finger in range(3):
            rest = [j for f, j in enumerate(g) if f != finger]
            pull = pulls[g[finger]]
            want = m.is_stable((*rest, None)) and ref_contains(tri_ref[rest], pull)
            assert m.can_detach(g, finger) == want
            two = tuple(None if f == finger else j for f, j in enumerate(g))
            assert m.can_attach(two, finger, g[finger]) == m.is_stable(two)
    # attaching never applies to a resting-only or 3-finger grasp
    assert not m.can_attach((a, b, c), 0, (a + 1) % m.n_samples)


def test_pick_up_grasps_are_stable_and_accessible(models):
    m = models["b"]
    for i, j in np.argwhere(m.tables.pickup2):
        g = (int(i), int(j), None)
        assert m.is_stable(g) and m.is_accessible(int(i)) and m.is_accessible(int(j))
    assert m.tables.pickup2.sum() < m.tables.stable2.sum()  # the substrate pull rules some out


def test_roll_moves_every_contact_one_sample_clockwise(models):
    m = models["b"]
    assert m.roll((0, 10, None), 1) == (71, 9, None)
    assert m.roll((0, 10, None), -3) == (3, 13, None)
    with pytest.raises(TypeError):
        m.roll((0, 10, None), 1.0)


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_rotation_limits_are_lattice_maximal_and_refined_inside_the_next_step(models, name):
    m = models[name]
    rng = np.random.default_rng(5)
    for g in [(*x, None) for x in _stable_grasps(m, 2, rng, 15)] + _stable_grasps(m, 3, rng, 15):
        n_cw, n_ccw = m.rotation_limits(g)
        for direction, n in ((-1, n_cw), (1, n_ccw)):
            cur = g
            for _ in range(n):
                assert m.can_roll(cur, direction)
                cur = m.roll(cur, direction)
                assert m.is_stable(cur)
            assert not m.can_roll(cur, direction)
        lo, hi = refined_rotation_limits(m, g)
        assert -(n_cw + 1) * m.dtheta <= lo <= -n_cw * m.dtheta + 1e-9
        assert n_ccw * m.dtheta - 1e-9 <= hi <= (n_ccw + 1) * m.dtheta
        assert m.stable_at(g, hi - 1e-7) or hi - 1e-7 < 0
        assert not m.stable_at(g, hi + 1e-6)


def test_stable_at_lattice_points_matches_tables(models):
    m = models["b"]
    rng = np.random.default_rng(9)
    for g in _stable_grasps(m, 3, rng, 30):
        assert m.stable_at(g, 0.0)
        _, n_ccw = m.rotation_limits(g)
        if n_ccw:
            assert m.stable_at(g, m.dtheta) == m.is_stable(m.roll(g, 1))


def test_rotation_limits_need_a_stable_grasp(models):
    m = models["b"]
    with pytest.raises(ValueError, match="not stable"):
        m.rotation_limits((0, 1, None))


def test_model_pickles_and_shares_tables(models):
    m = models["b"]
    clone = pickle.loads(pickle.dumps(m))
    assert clone.tables is m.tables
    assert HandModel("b", progress=False).tables is m.tables


@given(st.integers(0, 71), st.integers(0, 71), st.integers(0, 71))
def test_grasp_quality_is_symmetric_in_finger_order(a, b, c):
    m = HandModel("b", progress=False)
    if len({a, b, c}) < 3:
        return
    q = m.grasp_quality((a, b, c))
    assert m.grasp_quality((c, a, b)) == pytest.approx(q, rel=1e-12, abs=1e-12)
    assert m.is_stable((a, b, c)) == m.is_stable((b, c, a)) == bool(m.tables.stable3[a, b, c])
    two = m.grasp_quality((a, None, b))
    assert two == pytest.approx(m.grasp_quality((None, b, a)), rel=1e-12, abs=1e-12)


def test_custom_object_model():
    obj = PlanarObject.from_vertices([(0, 0), (250, 0), (250, 180), (0, 180)], name="plate")
    m = HandModel(obj, HandParams(), 40, progress=False)
    assert m.tables.counts()["stable2"] > 0
