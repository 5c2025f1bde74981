"""Seeded disturbances of ``MicroHand-v0`` (``docs/disturbances.md``): off by default and then
the old behaviour bit for bit; same seed, same disturbed episode; each disturbance does what
is documented (checked step by step against the lattice rules and a plain Python twin of the
kernels); bad settings rejected; the batched env equals a ``SyncVectorEnv`` of single envs;
the state estimate from observations; the closed-loop expert and its benchmark."""

from __future__ import annotations

import hashlib
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401 - registers the ids
from micromanip_env.envs import MicroHandConfig
from micromanip_env.envs import _disturb_kernels as dkern
from micromanip_env.envs.micro_hand import disturbance_generator
from micromanip_env.lattice import LatticeState

from env_arrays import kernel_arrays
from rollouts import masked_rollout, random_masked_events

ALL_ON = {"slip_probability": 0.2, "loss_probability": 0.05, "theta_noise": 0.05, "contact_noise": 4.0}
INFO = ("is_success", "cost_so_far", "step_cost", "grasp_quality", "contacts", "resting", "theta", "feasible",
        "dropped", "dead_end", "action_mask", "previous_scaled_theta", "shaping")


def _fingerprint(env: gym.Env, seed: int, n_steps: int) -> tuple[str, int]:
    """SHA-256 of a seeded random rollout (observation bytes, rewards' hex, every info key) and
    its number of events."""
    digest, events = hashlib.sha256(), 0
    for event in random_masked_events(env, seed, n_steps):
        if event[0] == "reset":
            obs, info = event[1:]
            extra: tuple = ()
        else:
            _, action, obs, reward, terminated, truncated, info = event[1:]
            extra = (action, float(reward).hex(), terminated, truncated)
        digest.update(repr(extra).encode())
        for key in ("observation", "achieved_goal", "desired_goal"):
            digest.update(np.ascontiguousarray(obs[key]).tobytes())
        for key in INFO:
            v = info[key]
            digest.update(v.tobytes() if isinstance(v, np.ndarray)
                          else repr(v.hex() if isinstance(v, float) else v).encode())
        events += 1
    return digest.hexdigest(), events


# -- off by default ------------------------------------------------------------------------
def test_defaults_are_off() -> None:
    cfg = MicroHandConfig()
    assert (cfg.slip_probability, cfg.loss_probability, cfg.theta_noise, cfg.contact_noise) == (0, 0, 0, 0)
    assert not cfg.disturbed
    assert cfg.replace(contact_noise=1.0).disturbed


def test_disturbances_off_reproduce_the_rollout_of_the_code_before_them() -> None:
    """The digest was recorded with the environment as it was before disturbances existed, and
    again when attach costs became the exact finger paths (only the costs and the rewards that
    count them changed: actions, masks and observations are those of the first recording), with
    those paths around the part alone (``detours=False``: the default rules are checked against
    the lattice rules in ``tests/test_detours.py``)."""
    env = gym.make("MicroHand-v0", object="b", detours=False)
    digest, events = _fingerprint(env, 11, 400)
    assert events > 400
    assert digest == "280e2749163de87b54e2cc9d3586904267cf4c13ffbf5ca49d342bdcf919f215"
    info = env.reset(seed=0)[1]
    assert "disturbance" not in info and "disturbance" not in env.step(int(np.flatnonzero(info["action_mask"])[0]))[4]


def test_goals_do_not_depend_on_disturbances() -> None:
    calm = gym.make("MicroHand-v0", object="b")
    rough = gym.make("MicroHand-v0", object="b", **ALL_ON)
    goals = {}
    for name, env in (("calm", calm), ("rough", rough)):
        goals[name] = [env.unwrapped.theta_goal for event in random_masked_events(env, 5, 300) if event[0] == "reset"]
    assert len(goals["rough"]) > 5  # reseeded once, then autoreset-style resets without a seed
    n = min(len(goals["calm"]), len(goals["rough"]))
    assert goals["calm"][:n] == goals["rough"][:n]


# -- seeding --------------------------------------------------------------------------------
def _events(env: gym.Env, seed: int, n_steps: int) -> list[tuple]:
    return masked_rollout(env, seed, n_steps)


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_same_seed_same_disturbed_episode() -> None:
    first = _events(gym.make("MicroHand-v0", object="b", **ALL_ON), 3, 300)
    second = _events(gym.make("MicroHand-v0", object="b", **ALL_ON), 3, 300)
    assert len(first) == len(second) > 300
    assert all(_same(x, y) for x, y in zip(first, second, strict=True))
    other = _events(gym.make("MicroHand-v0", object="b", **ALL_ON), 4, 300)
    assert not all(_same(x, y) for x, y in zip(first, other, strict=False))


def test_the_disturbance_stream_is_apart_from_the_goal_stream() -> None:
    env = gym.make("MicroHand-v0", object="b", **ALL_ON).unwrapped
    env.reset(seed=9)
    goal_draw = env.np_random.random(4)
    disturb_draw = env.disturbance_random.random(4)
    assert not np.array_equal(goal_draw, disturb_draw)
    reference = disturbance_generator(9)
    reference.random(dkern.N_RESET_DRAWS)  # the reset's draw
    np.testing.assert_array_equal(reference.random(4), disturb_draw)


def test_pickle_mid_episode_continues_identically() -> None:
    env = gym.make("MicroHand-v0", object="b", **ALL_ON).unwrapped
    rng = np.random.default_rng(2)
    info = env.reset(seed=6)[1]
    for _ in range(3):
        _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
        if term or trunc:
            info = env.reset()[1]
    copy = pickle.loads(pickle.dumps(env))
    compared = 0
    for _ in range(40):
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        a, b = env.step(action), copy.step(action)
        assert _same(a, b)
        compared += 1
        info = a[4]
        if a[2] or a[3]:
            reset_a, reset_b = env.reset(), copy.reset()
            assert _same(reset_a, reset_b)
            info = reset_a[1]
    assert compared == 40


# -- what each disturbance does ------------------------------------------------------------
def _reference_disturb(rules, state: LatticeState, u: np.ndarray, p_slip: float, p_loss: float):
    """The plain Python twin of ``_disturb_kernels.disturb`` on a :class:`LatticeState`:
    ``(new state, (slip finger, samples moved, lost finger, dropped))``."""
    model, l = rules.model, rules.n_samples
    nothing = (-1, 0, -1, False)
    present = [f for f in range(3) if state.contacts[f] is not None]
    if state.resting or len(present) < 2:
        return state, nothing
    contacts, parks = list(state.contacts), list(state.parks)
    slip_finger, moved, lost, dropped = -1, 0, -1, False
    edges = model.samples.edges
    if u[0] < p_slip:
        slip_finger = present[min(int(u[1] * len(present)), len(present) - 1)]
        shift = (-2, -1, 1, 2)[min(int(u[2] * 4), 3)]
        j0 = j = contacts[slip_finger]
        for _ in range(abs(shift)):
            nxt = (j + (1 if shift > 0 else -1)) % l
            others = [contacts[g] for g in present if g != slip_finger]
            if edges[nxt] != edges[j0] or not model.tables.admissible[nxt] or not all(
                    rules.separated[nxt, o] for o in others):
                break
            j = nxt
        moved = (j - j0 + 2) % l - 2
        contacts[slip_finger] = j
        if moved and not model.is_stable(contacts):
            dropped = True
    if not dropped and u[3] < p_loss:
        lost = present[min(int(u[4] * len(present)), len(present) - 1)]
        parks[lost], contacts[lost] = contacts[lost], None
        dropped = not model.is_stable(contacts)
    new = LatticeState(state.k, tuple(contacts), tuple(parks), False, state.theta)  # type: ignore[arg-type]
    return new, (slip_finger, moved, lost, dropped)


def _held_states(seed: int, n_steps: int) -> list[LatticeState]:
    env = gym.make("MicroHand-v0", object="b").unwrapped
    seen = []
    for event in random_masked_events(env, seed, n_steps):
        if event[0] == "step" and not env.state.resting and env.state.n_contacts >= 2:
            seen.append(env.state)
    return seen


def test_disturb_kernel_matches_its_reference_twin() -> None:
    env = gym.make("MicroHand-v0", object="b").unwrapped
    e, rules = env._engine, env.rules
    rng = np.random.default_rng(0)
    states = _held_states(1, 1500)
    compared, moved, drops, losses = 0, 0, 0, 0
    outcome = np.zeros(dkern.N_OUTCOME, dtype=np.int64)
    for state in states:
        for _ in range(4):
            u = rng.random(dkern.N_UNIFORMS)
            p_slip, p_loss = rng.choice([0.0, 0.5, 1.0]), rng.choice([0.0, 0.5, 1.0])
            st, fs = kernel_arrays(state, 0.0)
            dparams = np.array([p_slip, p_loss, 0.0, 0.0])
            changed = dkern.disturb(st, u, dparams, e.admissible, e.per_sample, e.flags2, e.flags3, outcome)
            expected, (slip_finger, shift, lost, dropped) = _reference_disturb(rules, state, u, p_slip, p_loss)
            got = e.to_state(st, fs)
            assert (got.contacts, got.parks, got.k, got.resting) == (
                expected.contacts, expected.parks, expected.k, expected.resting)
            assert outcome.tolist() == [slip_finger, shift, lost, int(dropped)]
            assert changed == (shift != 0 or lost >= 0)
            compared += 1
            moved += shift != 0
            drops += dropped
            losses += lost >= 0
    assert compared == 4 * len(states) and len(states) > 200
    assert moved > 50 and drops > 20 and losses > 50


def _rollout_with_reference(env: gym.Env, seed: int, n_steps: int):
    """Each step with the state the action alone leads to (the lattice rules) and the state after."""
    base = env.unwrapped
    rules = base.rules
    rng = np.random.default_rng(seed)
    info = env.reset(seed=seed)[1]
    for _ in range(n_steps):
        action = int(rng.choice(np.flatnonzero(info["action_mask"])))
        undisturbed, _ = rules.apply(base.state, action, base.theta_goal)
        _, _, terminated, truncated, info = env.step(action)
        yield undisturbed, base.state, info, terminated
        if terminated or truncated:
            info = env.reset()[1]


def test_slip_moves_one_contact_one_or_two_samples_along_its_edge() -> None:
    env = gym.make("MicroHand-v0", object="b", slip_probability=1.0)
    model = env.unwrapped.model
    l, edges = model.n_samples, model.samples.edges
    shifts, held_steps, drops = {}, 0, 0
    for undisturbed, after, info, terminated in _rollout_with_reference(env, 0, 1500):
        d = info["disturbance"]
        assert d["lost_finger"] == -1
        if undisturbed.resting:
            assert d == {"slip_finger": -1, "slip": 0, "lost_finger": -1, "dropped": False}
            assert after == undisturbed
            continue
        held_steps += 1
        f = d["slip_finger"]
        assert f >= 0 and undisturbed.contacts[f] is not None and abs(d["slip"]) <= 2
        shifts[d["slip"]] = shifts.get(d["slip"], 0) + 1
        j0, j1 = undisturbed.contacts[f], after.contacts[f]
        assert (j1 - j0) % l == d["slip"] % l and edges[j0] == edges[j1]
        assert [c for g, c in enumerate(after.contacts) if g != f] == [
            c for g, c in enumerate(undisturbed.contacts) if g != f]
        assert (after.k, after.theta, after.parks) == (undisturbed.k, undisturbed.theta, undisturbed.parks)
        assert d["dropped"] == (not model.is_stable(after.contacts)) == info["dropped"]
        if d["dropped"]:
            assert terminated and not info["is_success"]
            drops += 1
    assert held_steps > 200 and drops > 10
    assert all(shifts.get(s, 0) > 10 for s in (-2, -1, 1, 2))
    assert shifts.get(0, 0) > 0  # blocked by a vertex, an inadmissible sample or another finger


def test_finger_loss_detaches_a_finger_and_drops_unless_stable() -> None:
    env = gym.make("MicroHand-v0", object="b", loss_probability=1.0, infeasible_action="noop")
    model = env.unwrapped.model
    two, three, three_kept = 0, 0, 0
    for undisturbed, after, info, terminated in _rollout_with_reference(env, 1, 3000):
        d = info["disturbance"]
        assert d["slip_finger"] == -1
        if undisturbed.resting:
            assert d["lost_finger"] == -1 and after == undisturbed
            continue
        f = d["lost_finger"]
        assert f >= 0 and undisturbed.contacts[f] is not None and after.contacts[f] is None
        assert after.parks[f] == undisturbed.contacts[f]  # parked where a detach would park it
        assert d["dropped"] == (not model.is_stable(after.contacts)) == info["dropped"] == terminated
        if undisturbed.n_contacts == 2:
            assert d["dropped"]  # one contact is never stable
            two += 1
        else:
            three += 1
            three_kept += not d["dropped"]
    assert two > 10 and three > 5 and three_kept > 0


def test_observation_noise_changes_only_the_observation() -> None:
    sigma_theta, sigma_s = 0.05, 4.0
    calm = gym.make("MicroHand-v0", object="b")
    noisy = gym.make("MicroHand-v0", object="b", theta_noise=sigma_theta, contact_noise=sigma_s)
    model = calm.unwrapped.model
    rng = np.random.default_rng(4)
    (obs_c, info_c), (obs_n, info_n) = calm.reset(seed=2), noisy.reset(seed=2)
    theta_errors, phase_errors, compared = [], [], 0
    for _ in range(1500):
        action = int(rng.choice(np.flatnonzero(info_c["action_mask"])))
        step_c, step_n = calm.step(action), noisy.step(action)
        obs_c, obs_n = step_c[0], step_n[0]
        assert step_c[1:4] == step_n[1:4]
        info_n = dict(step_n[4])
        assert info_n.pop("disturbance") == {"slip_finger": -1, "slip": 0, "lost_finger": -1, "dropped": False}
        info_c = step_c[4]
        assert _same(info_c, info_n) and calm.unwrapped.state == noisy.unwrapped.state
        assert noisy.observation_space.contains(obs_n)
        np.testing.assert_array_equal(obs_c["desired_goal"], obs_n["desired_goal"])
        np.testing.assert_array_equal(obs_c["achieved_goal"], obs_n["achieved_goal"])  # compute_reward's input
        vc, vn = obs_c["observation"], obs_n["observation"]
        untouched = [2, 18] + [3 + 5 * f for f in range(3)]  # resting, quality, contact flags
        untouched += [3 + 5 * f + i for f in range(3) if vc[3 + 5 * f] == 0 for i in range(1, 5)]  # free fingers
        np.testing.assert_array_equal(vc[untouched], vn[untouched])
        theta = info_c["theta"]
        observed = math.atan2(vn[1], vn[0])
        theta_errors.append((observed - theta + math.pi) % (2 * math.pi) - math.pi)
        for f in range(3):
            if vc[3 + 5 * f]:
                j = info_c["contacts"][f]
                phase = math.atan2(vn[5 + 5 * f], vn[4 + 5 * f])
                shift = ((phase - 2 * math.pi * model.samples.s[j] / model.obj.perimeter + math.pi) % (2 * math.pi)
                         - math.pi) * model.obj.perimeter / (2 * math.pi)
                phase_errors.append(shift)
                moved = (vn[6 + 5 * f : 8 + 5 * f] - vc[6 + 5 * f : 8 + 5 * f]) * model.rho
                np.testing.assert_allclose(moved, shift * model.samples.tangents[j], atol=2e-3)
        compared += 1
        if step_c[2] or step_c[3]:
            (obs_c, info_c), (obs_n, info_n) = calm.reset(), noisy.reset()
    assert compared == 1500 and len(phase_errors) > 1000
    assert abs(np.std(theta_errors) - sigma_theta) < 0.1 * sigma_theta and abs(np.mean(theta_errors)) < 0.01
    assert abs(np.std(phase_errors) - sigma_s) < 0.1 * sigma_s and abs(np.mean(phase_errors)) < 0.5


def _box_muller(u: np.ndarray) -> np.ndarray:
    radius = np.sqrt(-2 * np.log(1 - u[[0, 0, 2, 2]]))
    angle = 2 * np.pi * u[[1, 1, 3, 3]]
    return radius * np.array([np.cos(angle[0]), np.sin(angle[1]), np.cos(angle[2]), np.sin(angle[3])])


def test_box_muller_normals() -> None:
    u = np.random.default_rng(0).random((20000, 4))
    got = np.array([[dkern.standard_normal(row, i) for i in range(4)] for row in u[:500]])
    np.testing.assert_allclose(got, [_box_muller(row) for row in u[:500]], rtol=1e-12, atol=1e-12)
    z = np.array([_box_muller(row) for row in u])
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1) < 0.02
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 0.03  # the two normals of a pair are independent


def _reference_noisy(engine, st, fs, draws, sigma_theta, sigma_s, theta_max, clean) -> np.ndarray:
    """Plain numpy twin of ``noisy_observation``."""
    normals = _box_muller(draws)
    out = clean.astype(np.float64).copy()
    o = 8
    if sigma_theta > 0:
        theta = fs[0] + sigma_theta * normals[0]
        out[o], out[o + 1] = math.cos(theta), math.sin(theta)
    if sigma_s > 0:
        high = engine.observation_bounds()[1]
        model = engine.model
        for f in range(3):
            j = st[1 + f]
            if j < 0:
                continue
            shift = sigma_s * normals[1 + f]
            phase = 2 * math.pi * (model.samples.s[j] + shift) / model.obj.perimeter
            base = o + 3 + 5 * f
            out[base + 1], out[base + 2] = math.cos(phase), math.sin(phase)
            centre = clean[base + 3 : base + 5] + shift * model.samples.tangents[j] / model.rho
            out[base + 3 : base + 5] = np.clip(centre, -high[base + 3 - o], high[base + 3 - o])
    return out.astype(np.float32)


def test_noise_kernel_matches_its_reference_twin() -> None:
    env = gym.make("MicroHand-v0", object="b").unwrapped
    e = env._engine
    rng = np.random.default_rng(1)
    compared = 0
    high = e.observation_bounds()[1].astype(np.float64)
    for _ in random_masked_events(env, 3, 400):
        st, fs, clean = env._st.copy(), env._fs.copy(), env._obs_buf.copy()
        for sigma_theta, sigma_s in ((0.1, 0.0), (0.0, 30.0), (0.3, 500.0)):
            draws = rng.random(dkern.N_RESET_DRAWS)
            noisy = np.zeros_like(clean)
            dparams = np.array([0.0, 0.0, sigma_theta, sigma_s])
            dkern.noisy_observation(st, fs, draws, dparams, e.frames, high, env._scalars, clean, noisy)
            expected = _reference_noisy(e, st, fs, draws, sigma_theta, sigma_s, env._theta_max, clean)
            np.testing.assert_allclose(noisy, expected, rtol=0, atol=2e-6)
            assert np.all(np.abs(noisy[8:]) <= high.astype(np.float32))
            compared += 1
    assert compared > 1000


def test_disturbed_env_passes_the_gymnasium_and_sb3_checks() -> None:
    """Among others: the step reward is ``compute_reward`` of the returned goals, noise or not."""
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("MicroHand-v0", object="b", **ALL_ON).unwrapped
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    sparse = gym.make("MicroHandSparse-v0", object="b", **ALL_ON)
    compared = 0
    for _, _, obs, reward, _, _, info in (e[1:] for e in random_masked_events(sparse, 0, 300) if e[0] == "step"):
        assert reward == sparse.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        compared += 1
    assert compared == 300


# -- settings -------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ["MicroHandSparse-v0", "MicroHand-v0"])
def test_a_part_dropped_at_the_goal_is_no_success_for_compute_reward(env_id: str) -> None:
    """A finger lost on the step that reaches the goal drops the part: the step fails, and so does
    ``compute_reward`` of the returned goals (the achieved goal's held flag is 0 after a drop)."""
    from agents.expert import PlannerExpert

    env = gym.make(env_id, object="b", loss_probability=0.6)
    base = env.unwrapped
    expert = PlannerExpert(env)
    drops = drops_at_goal = 0
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(expert(obs))
            assert reward == base.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            if info["disturbance"]["dropped"]:
                drops += 1
                assert terminated and not info["is_success"] and obs["achieved_goal"][3] == 0.0
                drops_at_goal += abs(info["theta"] - base.theta_goal) < 1e-6
            done = terminated or truncated
    assert drops_at_goal >= 1 and drops >= drops_at_goal, (drops, drops_at_goal)


def test_a_part_dropped_in_the_vector_env_is_not_held() -> None:
    """The batched env (one compiled call for every row) reports a drop as the single env does."""
    n = 16
    envs = gym.make_vec("MicroHandSparse-v0", num_envs=n, vectorization_mode="vector_entry_point", object="b",
                        loss_probability=0.6, theta_noise=0.05)
    base = envs.unwrapped
    rng = np.random.default_rng(3)
    obs, infos = envs.reset(seed=3)
    drops = 0
    reset = np.zeros(n, dtype=bool)  # rows the next step resets (autoreset NEXT_STEP: reward 0)
    for _ in range(150):
        masks = infos["action_mask"]
        actions = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in masks], dtype=np.int64)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        dropped = infos["disturbance"]["dropped"] & ~reset
        drops += int(dropped.sum())
        assert np.all(obs["achieved_goal"][dropped, 3] == 0.0) and np.all(terminated[dropped])
        expected = base.compute_reward(obs["achieved_goal"], obs["desired_goal"], infos)
        np.testing.assert_array_equal(rewards[~reset], expected[~reset])
        reset = terminated | truncated
    assert drops >= 10, drops


@pytest.mark.parametrize(("field", "value", "accepted"), [
    ("slip_probability", -0.1, "[0, 1]"), ("slip_probability", 1.5, "[0, 1]"),
    ("loss_probability", 2.0, "[0, 1]"), ("theta_noise", -1e-3, "[0, π] rad"), ("theta_noise", 4.0, "[0, π] rad"),
    ("contact_noise", -1.0, "[0, 1000] µm"), ("contact_noise", 2000.0, "[0, 1000] µm"),
    ("slip_probability", math.nan, "finite"), ("contact_noise", math.inf, "finite"),
])
def test_bad_disturbance_settings_are_rejected(field: str, value: float, accepted: str) -> None:
    with pytest.raises(ValueError, match=field) as err:
        gym.make("MicroHand-v0", object="b", **{field: value})
    assert accepted in str(err.value) and (str(value) in str(err.value) or not math.isfinite(value))


@pytest.mark.parametrize("value", ["0.1", True, None])
def test_disturbance_settings_must_be_numbers(value) -> None:
    with pytest.raises(TypeError, match="slip_probability"):
        MicroHandConfig(slip_probability=value)


# -- vector env = SyncVectorEnv ------------------------------------------------------------
def _same_infos(batched: dict, sync: dict, counted: list[int]) -> None:
    assert list(batched) == list(sync)
    for key, value in sync.items():
        if isinstance(value, dict):
            _same_infos(batched[key], value, counted)
            continue
        if key == "contacts":
            value = np.array([[-1 if j is None else j for j in g] for g in value], dtype=np.int64)
        assert batched[key].dtype == value.dtype, key
        np.testing.assert_array_equal(batched[key], value, err_msg=key)
        counted[0] += 1


@pytest.mark.parametrize("settings", [
    {"slip_probability": 0.3},
    {"loss_probability": 0.15, "infeasible_action": "noop"},
    {"theta_noise": 0.1, "contact_noise": 8.0},
    ALL_ON,
], ids=["slip", "loss-noop", "noise", "all"])
def test_vector_env_equals_sync_vector_env_step_by_step(settings: dict) -> None:
    n = 5
    kwargs = {"object": "b", **settings}
    batched = gym.make_vec("MicroHand-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec("MicroHand-v0", num_envs=n, vectorization_mode="sync", **kwargs)
    rng = np.random.default_rng(7)
    (obs_b, infos_b), (obs_s, infos_s) = batched.reset(seed=7), sync.reset(seed=7)
    counted = [0]
    ends = events = 0
    for step in range(250):
        if step == 120:  # reseeding mid-stream drops the buffered draws
            (obs_b, infos_b), (obs_s, infos_s) = batched.reset(seed=11), sync.reset(seed=11)
        for key in obs_s:
            np.testing.assert_array_equal(obs_b[key], obs_s[key], err_msg=key)
        _same_infos(infos_b, infos_s, counted)
        masks = infos_s["action_mask"]
        actions = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in masks], dtype=np.int64)
        wild = rng.random(n) < 0.05
        actions[wild] = rng.integers(0, masks.shape[1], wild.sum())
        obs_b, rew_b, term_b, trunc_b, infos_b = batched.step(actions)
        obs_s, rew_s, term_s, trunc_s, infos_s = sync.step(actions)
        np.testing.assert_array_equal(rew_b, rew_s)
        np.testing.assert_array_equal(term_b, term_s)
        np.testing.assert_array_equal(trunc_b, trunc_s)
        ends += int(np.sum(term_b | trunc_b))
        d = infos_s["disturbance"]
        events += int(np.sum((d["slip"] != 0) | (d["lost_finger"] >= 0)))
    assert counted[0] == 250 * (2 * 13 + 2 * 4 + 1) and ends > 15  # 13 keys, 4 disturbance keys, masks
    if settings.get("slip_probability", 0) or settings.get("loss_probability", 0):
        assert events > 10


# -- state estimate and the closed-loop expert ---------------------------------------------
def test_estimate_state_recovers_the_state_without_noise() -> None:
    env = gym.make("MicroHand-v0", object="c").unwrapped
    compared = 0
    for event in random_masked_events(env, 8, 800):
        obs = event[1] if event[0] == "reset" else event[3]
        state = env.state
        if abs(state.theta - state.k * env.rules.dtheta) > 1e-9:
            continue  # stopped at an off-lattice goal (the episode's end)
        assert env.estimate_state(obs) == state
        compared += 1
    assert compared > 700
    with pytest.raises(ValueError, match="observation"):
        env.estimate_state({"observation": np.zeros(3)})


def test_expert_replans_after_a_disturbance_and_keeps_its_api() -> None:
    from agents import PlannerExpert

    env = gym.make("MicroHand-v0", object="b", slip_probability=0.5, loss_probability=0.1,
                   goal_range=(-4 * math.pi, 4 * math.pi), max_episode_steps=64)
    expert = PlannerExpert(env)
    hits, replans_after_hits = 0, 0
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        done, slipped = False, False
        while not done:
            before = expert.n_replans
            action = expert(obs)
            if slipped:  # the slipped configuration is off the plan: the expert plans again
                replans_after_hits += expert.n_replans == before + 1
            assert info["action_mask"][action] or expert.plan is None
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            slipped = not done and info["disturbance"]["slip"] != 0
            hits += slipped
    assert hits > 3 and replans_after_hits == hits
    with pytest.raises(ValueError, match="observe"):
        PlannerExpert(env, observe="nothing")
    with pytest.raises(ValueError, match="observation"):
        PlannerExpert(env, observe="observation")()


def test_expert_on_observations_plans_from_the_estimate() -> None:
    from agents import PlannerExpert

    env = gym.make("MicroHand-v0", object="b")
    expert = PlannerExpert(env, observe="observation", replan_every_step=False)  # follows one plan
    obs, info = env.reset(seed=0)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert(obs))
        done = terminated or truncated
    assert info["is_success"] and expert.n_plans == 1 and expert.n_replans == 0


def test_bench_closed_loop_smoke(tmp_path) -> None:
    from agents.robustness import bench_closed_loop, disturbance_settings, markdown_table, write_report

    rows = bench_closed_loop(["b"], kinds=["slip", "noise"], levels=[0.0, 0.1], episodes=2, seed=0,
                             time_budget=2.0, goal_range=(-math.pi, math.pi), progress=False)
    assert [(r.kind, r.p) for r in rows] == [("slip", 0.0), ("slip", 0.1), ("noise", 0.0), ("noise", 0.1)]
    calm = [r for r in rows if r.p == 0]
    assert all(r.open_loop_success == r.closed_loop_success == 1.0 and r.replans == 0 for r in calm)
    assert markdown_table(rows).count("\n") == 2 + len(rows)
    paths = write_report(rows, tmp_path, {"episodes": 2})
    assert [p.name for p in paths] == ["closed_loop.md", "closed_loop.json", "closed_loop.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert disturbance_settings("all", 0.1, 0.4, 14.0) == pytest.approx(
        {"slip_probability": 0.1, "loss_probability": 0.1, "theta_noise": 0.4, "contact_noise": 14.0})
    with pytest.raises(ValueError, match="kind"):
        disturbance_settings("wind", 0.1, 0.4, 14.0)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        bench_closed_loop(["b"], levels=[1.5], episodes=1, progress=False)


def test_bench_closed_loop_command_prints_the_table(tmp_path, capsys) -> None:
    from agents.cli import main

    assert main(["bench", "closed-loop", "--objects", "b", "--kinds", "loss", "--levels", "0", "0.1",
                 "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.count("| b | loss |") == 2 and "closed_loop.png" in out
    assert (tmp_path / "closed_loop.json").is_file()
    assert main(["bench", "closed-loop", "--objects", "b", "--levels", "2", "--episodes", "1",
                 "--out", str(tmp_path)]) == 2
    assert "[0, 1]" in capsys.readouterr().err
