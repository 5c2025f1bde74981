"""The sample-scoring policy network (agents.sample_policy): geometry read off the shape
encoding, logits and masks, saving, seeding, and bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import micromanip_env  # noqa: F401  (registers the environments)
from micromanip_env.envs.shape_encoding import shape_encoding
from micromanip_env.parts import PartGenerator

pytest.importorskip("torch")

import torch

from agents.bc import BCConfig, BCPolicy, flatten_observation, train_bc
from agents.dagger import rollout_labelled
from agents.features import bounds_scale
from agents.sample_policy import N_FIXED, SampleScoringNetwork, sample_geometry
from agents.tasks import PartsExpert

N_SAMPLES = 64


@settings(max_examples=20, deadline=None)
@given(index=st.integers(0, 400))
def test_sample_points_match_the_contour_on_straight_edges(index):
    """A sample whose two neighbouring encoding points lie on its own edge is read off exactly; any
    other lies within one encoding spacing of the true point."""
    obj = PartGenerator("train", seed=11, check=False).part(index)
    enc = torch.as_tensor(shape_encoding(obj, 0.1))[None]
    point, normal = sample_geometry(enc, N_SAMPLES)
    rho = obj.characteristic_length
    samples = obj.samples(N_SAMPLES)
    n_points = (enc.shape[-1] - 2) // 4
    s_points = (np.arange(n_points) + 0.5) * obj.perimeter / n_points
    _, _, _, point_edges = obj.contour_point(s_points)
    t = (np.arange(N_SAMPLES) + 0.5) * n_points / N_SAMPLES - 0.5
    i0 = np.floor(t).astype(int) % n_points
    i1 = (i0 + 1) % n_points
    same = (point_edges[i0] == samples.edges) & (point_edges[i1] == samples.edges)
    err = np.linalg.norm(point[0].numpy() - samples.points / rho, axis=1)
    assert np.all(err[same] < 1e-5), err[same].max()
    assert np.allclose(normal[0].numpy()[same], samples.normals[same], atol=1e-5)
    assert np.all(err < obj.perimeter / n_points / rho + 1e-5)
    assert np.allclose(np.linalg.norm(normal[0].numpy(), axis=1), 1.0, atol=1e-5)


@pytest.fixture(scope="module")
def parts_setting():
    env = gym.make("MicroHandParts-v0", split="train", num_parts=2, max_episode_steps=30)
    expert = PartsExpert(env)
    demos = rollout_labelled(env, expert, None, 6, beta=1.0, seed_base=0, max_steps=30,
                             rng=np.random.default_rng(0))
    return env, demos


def test_samples_policy_picks_feasible_actions_and_round_trips(parts_setting, tmp_path):
    env, demos = parts_setting
    config = BCConfig(hidden_sizes=(32, 32), epochs=2, batch_size=16, architecture="samples", seed=0)
    policy, _ = train_bc(demos, config, observation_space=env.observation_space, progress=False)
    assert isinstance(policy.network, SampleScoringNetwork)
    n = len(demos)
    flat = torch.as_tensor(flatten_observation(demos.observations, policy.keys))
    with torch.no_grad():
        logits = policy.logits(flat, torch.as_tensor(demos.masks))
    assert logits.shape == (n, env.action_space.n)
    chosen = logits.argmax(-1).numpy()
    assert np.all(demos.masks[np.arange(n), chosen] == 1)
    actions, _ = policy.predict(demos.observations, action_masks=demos.masks)
    assert np.array_equal(actions, chosen)
    loaded = BCPolicy.load(policy.save(tmp_path / "samples.pt"))
    assert loaded.architecture == "samples"
    with torch.no_grad():
        assert torch.equal(loaded.logits(flat), policy.logits(flat))


def test_attach_scores_share_one_head(parts_setting):
    """Two samples with the same features get the same attach score, whatever their index: the head
    is shared, so the network cannot memorise per-index preferences."""
    env, demos = parts_setting
    offset, scale = bounds_scale(env.observation_space)
    keys = sorted(demos.observations)
    sizes = [demos.observations[k].shape[1] for k in keys]
    torch.manual_seed(0)
    net = SampleScoringNetwork(sizes, keys, (16,), env.action_space.n, torch.as_tensor(offset),
                               torch.as_tensor(scale), head_width=8)
    flat = torch.as_tensor(flatten_observation(demos.observations, keys))
    scaled = (flat - net.offset) * net.scale
    feats = net.sample_features(flat)
    context = net.context(net.trunk(scaled))
    by_hand = net.head(net.sample_in(feats) + context[:, None, None, :]).squeeze(-1).reshape(len(flat), -1)
    with torch.no_grad():
        assert torch.allclose(net(scaled)[:, N_FIXED:], by_hand, atol=1e-6)
    # the finger's relative centre is the observed centre minus the sample point
    point, normal = sample_geometry(flat[:, -demos.observations["shape"].shape[1]:], net.n_samples)
    o0 = keys.index("observation")
    obs = flat[:, sum(sizes[:o0]):sum(sizes[:o0 + 1])]
    cos_t, sin_t = obs[:, 0, None], obs[:, 1, None]
    for k in range(3):
        centre = obs[:, 3 + 5 * k + 3:3 + 5 * k + 5]
        assert torch.allclose(feats[:, k, :, 10:12], centre[:, None, :] - point, atol=1e-5)
        # the point and the normal turned into the world frame by θ
        for v, col in ((point, 4), (normal, 6)):
            assert torch.allclose(feats[:, k, :, col], cos_t * v[..., 0] - sin_t * v[..., 1], atol=1e-5)
            assert torch.allclose(feats[:, k, :, col + 1], sin_t * v[..., 0] + cos_t * v[..., 1], atol=1e-5)
        # the other fingers, in the order k + 1, k + 2: flag, centre − point, distance, contact angle
        for slot, other in ((13, (k + 1) % 3), (19, (k + 2) % 3)):
            flag = obs[:, 3 + 5 * other]
            rel = obs[:, 3 + 5 * other + 3:3 + 5 * other + 5][:, None, :] - point
            assert torch.equal(feats[:, k, :, slot], flag[:, None].expand(-1, net.n_samples))
            assert torch.allclose(feats[:, k, :, slot + 1:slot + 3], rel, atol=1e-5)
            assert torch.allclose(feats[:, k, :, slot + 3], rel.norm(dim=-1), atol=1e-5)
            phase = net.phase[None]
            c, s_ = obs[:, 3 + 5 * other + 1, None], obs[:, 3 + 5 * other + 2, None]
            angle = torch.stack([c * phase[..., 0] + s_ * phase[..., 1], s_ * phase[..., 0] - c * phase[..., 1]], -1)
            assert torch.allclose(feats[:, k, :, slot + 4:slot + 6], angle * flag[:, None, None], atol=1e-5)
        assert torch.equal(feats[:, k, :, -3:], torch.eye(3)[k].expand(len(flat), net.n_samples, 3))
    # both fingers' slots hold something: the fixture has states with 0, 1 and 2 contacts
    assert {int(x) for x in obs[:, 3::5][:, :3].sum(1).tolist()} >= {0, 1, 2}


def test_samples_training_is_seeded(parts_setting):
    env, demos = parts_setting
    config = BCConfig(hidden_sizes=(32,), epochs=3, batch_size=8, architecture="samples", seed=5)
    a, ha = train_bc(demos, config, observation_space=env.observation_space, progress=False)
    b, hb = train_bc(demos, config, observation_space=env.observation_space, progress=False)
    assert ha == hb
    for (name, x), (_, y) in zip(a.network.state_dict().items(), b.network.state_dict().items(), strict=True):
        assert torch.equal(x, y), name


def test_samples_training_fits_the_demonstrations(parts_setting):
    env, demos = parts_setting
    config = BCConfig(hidden_sizes=(64, 64), epochs=300, batch_size=16, learning_rate=1e-3, architecture="samples",
                      validation_fraction=0.0, seed=0)
    _, history = train_bc(demos, config, observation_space=env.observation_space, progress=False)
    assert history["train_accuracy"][-1] > 0.9, history["train_accuracy"][-5:]
    assert history["train_accuracy"][-1] > history["train_accuracy"][0]


def test_bad_architecture_is_refused(parts_setting):
    with pytest.raises(ValueError, match="architecture must be one of"):
        BCConfig(architecture="transformer")
    _env, demos = parts_setting
    no_shape = type(demos)({k: v for k, v in demos.observations.items() if k != "shape"}, demos.actions, demos.masks,
                           demos.rewards, demos.episodes)
    with pytest.raises(ValueError, match="'shape'"):
        train_bc(no_shape, BCConfig(architecture="samples", epochs=1), progress=False)
