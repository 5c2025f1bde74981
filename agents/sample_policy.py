"""A policy network that scores each attach action from the contour around its sample.

The MLP of :class:`~agents.bc.BCPolicy` gives every action its own output unit, so on
``MicroHandParts-v0`` it must learn, per action index, which sample of *which* part makes a good
contact: what it learns of sample 17 of one part says nothing of sample 17 of another. This
network scores the ``3·l`` attach actions with one shared head over features of the sample
itself, read off the observation:

- the sample's contour point and outward normal in the object frame (ρ units), interpolated
  from the shape encoding (``obs["shape"]``: K points at arc lengths ``(k + ½)·L/K``; sample
  ``j`` lies at ``(j + ½)·L/l``, between two of them), and both turned into the world frame by
  the part's orientation (the substrate is horizontal there);
- the sample's place on the contour, ``(cos, sin)`` of ``2π(j + ½)/l``;
- the finger to attach: its centre relative to the point and the distance;
- each other finger: contact flag, centre relative to the point, distance, and the contour
  angle between its contact and the sample.

A global MLP over the whole (bounds-scaled) observation gives the 7 other logits and a context
vector that enters every sample's score, so the head can still weigh the whole part and the
goal. Every attach action of every part is scored by the same weights: what the network learns
of a concave inner corner on one part carries over to the next.

The network maps the bounds-scaled flattened observation (keys sorted, as
:func:`agents.bc.flatten_observation`) to ``7 + 3·l`` logits; it undoes the scaling where it
needs geometric values.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["SampleScoringNetwork", "sample_geometry"]

N_FIXED = 7  #: actions before the attaches: lift, rotate ±1, rotate toward the goal, detach k
N_FINGERS = 3
FINGER_FIELDS = 5  #: per finger in ``observation``: flag, cos, sin of the contour phase, centre x, y (ρ)
OBS_FINGERS = 3  #: first finger field of ``observation`` (after cos θ, sin θ, resting)
N_SAMPLE_FEATURES = 10 + 3 + 2 * 6 + N_FINGERS


def sample_geometry(shape: torch.Tensor, n_samples: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Contour points and unit outward normals at the ``n_samples`` samples, interpolated from
    batched shape encodings ``(B, 4K + 2)`` (``micromanip_env.envs.shape_encoding``).

    Point ``k`` of the encoding lies at the arc-length fraction ``(k + ½)/K``, sample ``j`` at
    ``(j + ½)/l``: the sample is the linear blend of the two points around it (cyclically),
    exact on a straight edge. Returns ``(B, l, 2)`` points and normals.
    """
    n_points = (shape.shape[-1] - 2) // 4
    pts = shape[..., : 4 * n_points].reshape(*shape.shape[:-1], n_points, 4)
    t = (torch.arange(n_samples, dtype=shape.dtype, device=shape.device) + 0.5) * n_points / n_samples - 0.5
    lo = torch.floor(t)
    w = (t - lo).view(-1, 1)
    i0 = lo.long() % n_points
    i1 = (i0 + 1) % n_points
    blend = pts[..., i0, :] * (1 - w) + pts[..., i1, :] * w
    normal = blend[..., 2:]
    normal = normal / normal.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    return blend[..., :2], normal


def _mlp(n_in: int, sizes: Sequence[int]) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    width = n_in
    for h in sizes:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    return nn.Sequential(*layers), width


class SampleScoringNetwork(nn.Module):
    """Logits ``(B, 7 + 3·l)`` of bounds-scaled flattened observations (module docstring).

    :param key_sizes: length of each observation key, in the flattening's (sorted) order.
    :param keys: the keys; must hold ``observation`` and ``shape``.
    :param hidden_sizes: the global MLP's hidden widths (its last is the context vector).
    :param n_actions: ``7 + 3·l``.
    :param offset: the flattening's scaling offset (the network undoes ``(x − offset)·scale``).
    :param scale: its scale.
    :param head_width: width of the shared per-sample head.
    """

    def __init__(self, key_sizes: Sequence[int], keys: Sequence[str], hidden_sizes: Sequence[int], n_actions: int,
                 offset: torch.Tensor, scale: torch.Tensor, head_width: int = 128) -> None:
        super().__init__()
        keys, key_sizes = list(keys), [int(n) for n in key_sizes]
        missing = {"observation", "shape"} - set(keys)
        if missing:
            raise ValueError(f"the sample-scoring policy needs the observation keys 'observation' and 'shape' "
                             f"(MicroHandParts-v0); missing {sorted(missing)} in {keys}")
        if len(key_sizes) != len(keys):
            raise ValueError(f"key_sizes: {len(key_sizes)} sizes for {len(keys)} keys")
        if (n_actions - N_FIXED) % N_FINGERS or n_actions <= N_FIXED:
            raise ValueError(f"n_actions must be 7 + 3·l with l ≥ 1, got {n_actions}")
        starts = [sum(key_sizes[:i]) for i in range(len(keys))]
        self.obs_slice = (starts[keys.index("observation")], key_sizes[keys.index("observation")])
        self.shape_slice = (starts[keys.index("shape")], key_sizes[keys.index("shape")])
        if self.obs_slice[1] < OBS_FINGERS + FINGER_FIELDS * N_FINGERS or (self.shape_slice[1] - 2) % 4:
            raise ValueError(f"unexpected observation layout: 'observation' of {self.obs_slice[1]} entries, "
                             f"'shape' of {self.shape_slice[1]} (expected 4K + 2)")
        self.n_samples = (n_actions - N_FIXED) // N_FINGERS
        self.register_buffer("offset", torch.as_tensor(offset, dtype=torch.float32).clone())
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32).clone())
        phase = 2 * math.pi * (torch.arange(self.n_samples, dtype=torch.float32) + 0.5) / self.n_samples
        self.register_buffer("phase", torch.stack([torch.cos(phase), torch.sin(phase)], dim=-1))
        self.trunk, width = _mlp(sum(key_sizes), hidden_sizes)
        self.fixed = nn.Linear(width, N_FIXED)
        self.context = nn.Linear(width, head_width)
        self.sample_in = nn.Linear(N_SAMPLE_FEATURES, head_width, bias=False)
        self.head = nn.Sequential(nn.ReLU(), nn.Linear(head_width, head_width), nn.ReLU(), nn.Linear(head_width, 1))

    def sample_features(self, raw: torch.Tensor) -> torch.Tensor:
        """``(B, 3, l, N_SAMPLE_FEATURES)``: the features of attaching finger ``k`` at sample ``j``,
        from unscaled flattened observations ``(B, n)``."""
        o0, n_obs = self.obs_slice
        s0, n_shape = self.shape_slice
        obs = raw[:, o0:o0 + n_obs]
        point, normal = sample_geometry(raw[:, s0:s0 + n_shape], self.n_samples)  # (B, l, 2)
        cos_t, sin_t = obs[:, 0:1, None], obs[:, 1:2, None]

        def world(v: torch.Tensor) -> torch.Tensor:
            return torch.cat([cos_t * v[..., :1] - sin_t * v[..., 1:], sin_t * v[..., :1] + cos_t * v[..., 1:]], -1)

        b, l = raw.shape[0], self.n_samples
        phase = self.phase.expand(b, l, 2)
        own = torch.cat([point, normal, world(point), world(normal), phase], dim=-1)  # (B, l, 10)
        fingers = obs[:, OBS_FINGERS:OBS_FINGERS + FINGER_FIELDS * N_FINGERS].reshape(b, N_FINGERS, FINGER_FIELDS)
        rel = fingers[:, :, None, 3:5] - point[:, None]  # (B, 3, l, 2): finger centre − sample point
        dist = rel.norm(dim=-1, keepdim=True)
        fc, fs = fingers[:, :, None, 1:2], fingers[:, :, None, 2:3]
        pc, ps = phase[:, None, :, :1], phase[:, None, :, 1:]
        turn = torch.cat([fc * pc + fs * ps, fs * pc - fc * ps], dim=-1)  # angle from the sample to the contact
        flag = fingers[:, :, None, 0:1].expand(b, N_FINGERS, l, 1)
        other = torch.cat([flag, rel, dist, turn * flag], dim=-1)  # (B, 3, l, 6)
        rows = []
        eye = torch.eye(N_FINGERS, dtype=raw.dtype, device=raw.device)
        for k in range(N_FINGERS):
            rows.append(torch.cat([own, rel[:, k], dist[:, k], other[:, (k + 1) % 3], other[:, (k + 2) % 3],
                                   eye[k].expand(b, l, N_FINGERS)], dim=-1))
        return torch.stack(rows, dim=1)

    def forward(self, scaled: torch.Tensor) -> torch.Tensor:
        raw = scaled / self.scale + self.offset
        hidden = self.trunk(scaled)
        feats = self.sample_features(raw)  # (B, 3, l, F)
        per = self.sample_in(feats) + self.context(hidden)[:, None, None, :]
        attach = self.head(per).squeeze(-1).reshape(scaled.shape[0], N_FINGERS * self.n_samples)
        return torch.cat([self.fixed(hidden), attach], dim=-1)
