"""Observation features shared by the learners: flattening and scaling by the space's bounds.

``MicroHand-v0``'s observation mixes unit-scale components (``cos``, ``sin``, flags) with a
grasp quality bounded by about ±100 ``w_hold`` (and set to its lower bound while fewer than
two fingers touch). Fed raw to an MLP, that one component saturates the first layer and hides
the goal. :class:`BoundsScaledExtractor` maps every component of a ``Dict`` of boxes affinely
from ``[low, high]`` to ``[-1, 1]`` (a fixed normalisation: no running statistics to save),
then concatenates the keys in sorted order; use it as the ``features_extractor_class`` of a
stable-baselines3 policy (``policy_kwargs: {features_extractor_class: bounds_scaled}``).

This module imports torch and stable-baselines3 (the ``agents`` extra).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["EXTRACTORS", "BoundsScaledExtractor", "bounds_scale", "resolve_extractor"]


def bounds_scale(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    """``(offset, scale)`` with ``(x − offset)·scale ∈ [-1, 1]`` for the flattened ``space``
    (keys sorted); unbounded or degenerate components are left as they are."""
    boxes = [space[k] for k in sorted(space.spaces)] if isinstance(space, spaces.Dict) else [space]
    lows, highs = [], []
    for box in boxes:
        if not isinstance(box, spaces.Box):
            raise TypeError(f"bounds scaling needs boxes, got {box}")
        lows.append(np.asarray(box.low, dtype=np.float64).ravel())
        highs.append(np.asarray(box.high, dtype=np.float64).ravel())
    low, high = np.concatenate(lows), np.concatenate(highs)
    finite = np.isfinite(low) & np.isfinite(high) & (high > low)
    offset = np.where(finite, 0.5 * (low + high), 0.0)
    scale = np.where(finite, 2.0 / np.where(finite, high - low, 1.0), 1.0)
    return offset.astype(np.float32), scale.astype(np.float32)


class BoundsScaledExtractor(BaseFeaturesExtractor):
    """Stable-baselines3 features extractor: flatten a ``Dict`` of boxes (keys sorted) and map
    each component from its bounds to ``[-1, 1]``.

    :param observation_space: the environment's observation space.
    """

    def __init__(self, observation_space: spaces.Space) -> None:
        offset, scale = bounds_scale(observation_space)
        super().__init__(observation_space, features_dim=int(offset.size))
        self.keys = sorted(observation_space.spaces) if isinstance(observation_space, spaces.Dict) else None
        self.register_buffer("offset", torch.as_tensor(offset))
        self.register_buffer("scale", torch.as_tensor(scale))

    def forward(self, observations: Any) -> torch.Tensor:
        if self.keys is None:
            flat = observations.flatten(1).float()
        else:
            flat = torch.cat([observations[k].flatten(1).float() for k in self.keys], dim=1)
        return (flat - self.offset) * self.scale


#: names usable for ``features_extractor_class`` in hyper-parameter files
EXTRACTORS: dict[str, Any] = {"bounds_scaled": BoundsScaledExtractor}


def resolve_extractor(name: str | Any) -> Any:
    """The extractor class of a name of :data:`EXTRACTORS` or a ``module:Class`` path."""
    if not isinstance(name, str):
        return name
    if name in EXTRACTORS:
        return EXTRACTORS[name]
    if ":" in name:
        import importlib

        module, _, attr = name.partition(":")
        return getattr(importlib.import_module(module), attr)
    raise ValueError(f"unknown features_extractor_class {name!r}; known: {sorted(EXTRACTORS)} or 'module:Class'")
