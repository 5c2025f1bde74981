"""Behaviour cloning from Minari demonstrations: a small torch trainer of the project's own.

The policy is an MLP over the flattened ``Dict`` observation (keys in the observation space's
sorted order: ``achieved_goal``, ``desired_goal``, ``observation``) whose logits are masked
with the feasible-action mask, so it never picks an infeasible action: the mask comes from
the dataset's infos during training and from the environment (``action_masks()``) at
inference. :class:`BCPolicy` follows the stable-baselines3 policy interface (``predict``,
``save``, ``load``).

:func:`pretrain_maskable_ppo` runs the same loss on a ``MaskablePPO`` policy's actor (and
fits its critic to the demonstrations' returns), the BC initialisation of RL.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .demos import Demonstrations

__all__ = ["BCConfig", "BCPolicy", "flatten_observation", "pretrain_maskable_ppo", "train_bc"]

#: logit given to infeasible actions (finite, so an all-infeasible row stays a distribution)
MASKED_LOGIT = -1e9
#: the policy networks: an MLP, or the per-sample attach scorer of :mod:`agents.sample_policy`
ARCHITECTURES = ("mlp", "samples")


def flatten_observation(observation: Mapping[str, Any], keys: Sequence[str] | None = None) -> np.ndarray:
    """Concatenate a (batched or not) ``Dict`` observation along its last axis, float32.

    :param observation: mapping of arrays with the same leading shape.
    :param keys: order of the keys; default sorted (the order of ``gymnasium.spaces.Dict``).
    """
    keys = sorted(observation) if keys is None else list(keys)
    return np.concatenate([np.asarray(observation[k], dtype=np.float32) for k in keys], axis=-1)


@dataclass(frozen=True)
class BCConfig:
    """Hyper-parameters of behaviour cloning.

    :param hidden_sizes: widths of the MLP's hidden layers.
    :param epochs: passes over the training transitions.
    :param batch_size: transitions per gradient step.
    :param learning_rate: Adam step size.
    :param weight_decay: Adam (decoupled) weight decay.
    :param validation_fraction: share of the episodes held out to measure accuracy (0 ≤ f < 1).
    :param seed: seed of the initialisation, the split and the batch order.
    :param architecture: ``"mlp"`` (one output per action) or ``"samples"`` (each attach action
        scored from its sample's contour geometry, :mod:`agents.sample_policy`; needs the
        ``shape`` observation of ``MicroHandParts-v0``).
    """

    hidden_sizes: tuple[int, ...] = (256, 256)
    epochs: int = 200
    batch_size: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    validation_fraction: float = 0.1
    seed: int = 0
    architecture: str = "mlp"

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ValueError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        for name in ("epochs", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer ≥ 1, got {value!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        if not 0 <= self.validation_fraction < 1:
            raise ValueError(f"validation_fraction must lie in [0, 1), got {self.validation_fraction}")
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {self.architecture!r}")


def _network(n_inputs: int, hidden_sizes: Sequence[int], n_actions: int, architecture: str = "mlp",
             keys: Sequence[str] = (), key_sizes: Sequence[int] | None = None, offset: Any = None,
             scale: Any = None) -> Any:
    import torch.nn as nn

    if architecture == "samples":
        from .sample_policy import SampleScoringNetwork

        if key_sizes is None:
            raise ValueError("the 'samples' architecture needs the size of each observation key (key_sizes)")
        return SampleScoringNetwork(key_sizes, keys, hidden_sizes, n_actions, offset, scale)
    if architecture != "mlp":
        raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {architecture!r}")

    layers: list[Any] = []
    width = n_inputs
    for h in hidden_sizes:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, n_actions))
    return nn.Sequential(*layers)


class BCPolicy:
    """A masked-logit MLP policy (the stable-baselines3 ``predict``/``save``/``load`` interface).

    :param n_inputs: length of the flattened observation.
    :param n_actions: size of the ``Discrete`` action space.
    :param hidden_sizes: hidden layer widths.
    :param keys: order of the observation keys in the flattening.
    :param metadata: free JSON-able record (environment id and keyword arguments, training).
    :param offset: subtracted from the flattened observation (default 0).
    :param scale: multiplies it after the offset (default 1); see
        :func:`agents.features.bounds_scale`.
    :param architecture: ``"mlp"`` or ``"samples"`` (:data:`ARCHITECTURES`).
    :param key_sizes: length of each key's entries in the flattening (needed by ``"samples"``).
    """

    def __init__(self, n_inputs: int, n_actions: int, hidden_sizes: Sequence[int] = (256, 256),
                 keys: Sequence[str] = ("achieved_goal", "desired_goal", "observation"),
                 metadata: Mapping[str, Any] | None = None, offset: Sequence[float] | None = None,
                 scale: Sequence[float] | None = None, architecture: str = "mlp",
                 key_sizes: Sequence[int] | None = None) -> None:
        import torch

        self.n_inputs, self.n_actions = int(n_inputs), int(n_actions)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.keys = tuple(keys)
        self.metadata = dict(metadata or {})
        self.architecture = str(architecture)
        self.key_sizes = None if key_sizes is None else tuple(int(n) for n in key_sizes)
        if self.key_sizes is not None and sum(self.key_sizes) != self.n_inputs:
            raise ValueError(f"key_sizes {self.key_sizes} do not add up to n_inputs = {self.n_inputs}")
        self.offset = torch.zeros(self.n_inputs) if offset is None else torch.as_tensor(offset, dtype=torch.float32)
        self.scale = torch.ones(self.n_inputs) if scale is None else torch.as_tensor(scale, dtype=torch.float32)
        self.network = _network(self.n_inputs, self.hidden_sizes, self.n_actions, self.architecture, self.keys,
                                self.key_sizes, self.offset, self.scale)

    def scaled(self, flat: Any) -> Any:
        """The network's input of a batch of flattened observations (torch tensors): offset, then scaled."""
        return (flat - self.offset) * self.scale

    def logits(self, flat: Any, masks: Any | None = None) -> Any:
        """Logits of a batch of flattened observations (torch tensors), infeasible ones masked."""
        out = self.network(self.scaled(flat))
        if masks is not None:
            out = out.masked_fill(masks == 0, MASKED_LOGIT)
        return out

    def predict(
        self,
        observation: Mapping[str, Any],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, None]:
        """``(action, None)`` for an observation (unbatched: a 0-d array) or a batch.

        :param observation: a ``Dict`` observation of the environment.
        :param state: recurrent state (unused).
        :param episode_start: episode-start flags (unused).
        :param deterministic: the most likely feasible action, else a sample.
        :param action_masks: feasible actions (``env.action_masks()``); ``None`` = all allowed.
        """
        import torch

        flat = flatten_observation(observation, self.keys)
        single = flat.ndim == 1
        x = torch.as_tensor(flat.reshape(-1, self.n_inputs))
        masks = None
        if action_masks is not None:
            masks = torch.as_tensor(np.asarray(action_masks).reshape(-1, self.n_actions))
        with torch.no_grad():
            logits = self.logits(x, masks)
            sampled = torch.distributions.Categorical(logits=logits).sample if not deterministic else None
            action = logits.argmax(dim=-1) if sampled is None else sampled()
        out = action.numpy().astype(np.int64)
        return (out[0] if single else out), None

    def save(self, path: str | Path) -> Path:
        """Write the weights and the architecture to one ``torch.save`` file."""
        import torch

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({
            "n_inputs": self.n_inputs, "n_actions": self.n_actions, "hidden_sizes": list(self.hidden_sizes),
            "keys": list(self.keys), "metadata": self.metadata, "state_dict": self.network.state_dict(),
            "offset": self.offset.tolist(), "scale": self.scale.tolist(), "architecture": self.architecture,
            "key_sizes": None if self.key_sizes is None else list(self.key_sizes),
        }, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> BCPolicy:
        """Read a policy written by :meth:`save`."""
        import torch

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no BC policy at {path}")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        policy = cls(blob["n_inputs"], blob["n_actions"], blob["hidden_sizes"], blob["keys"], blob["metadata"],
                     blob.get("offset"), blob.get("scale"), blob.get("architecture", "mlp"), blob.get("key_sizes"))
        policy.network.load_state_dict(blob["state_dict"])
        policy.network.eval()
        return policy


def _split(demos: Demonstrations, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Train and validation rows, split by episode."""
    episodes = np.unique(demos.episodes)
    n_val = round(fraction * episodes.size) if episodes.size > 1 else 0
    held = rng.permutation(episodes)[:n_val]
    val = np.isin(demos.episodes, held)
    return np.flatnonzero(~val), np.flatnonzero(val)


def _accuracy(network: Any, inputs: Any, infeasible: Any, actions: Any, targets: Any = None) -> float:
    """Share of states whose greedy masked action of ``network`` (on scaled ``inputs``) is the
    demonstrated one (``actions``), or lies in the state's target set (``targets``, bool rows)."""
    import torch

    if inputs.shape[0] == 0:
        return math.nan
    with torch.no_grad():
        greedy = network(inputs).masked_fill(infeasible, MASKED_LOGIT).argmax(-1)
    if targets is None:
        return float((greedy == actions).float().mean())
    return float(targets.gather(1, greedy[:, None]).float().mean())


def _set_loss(logits: Any, targets: Any) -> Any:
    """``−log Σ_{a ∈ A*} π(a)`` over the masked logits, ``A*`` the rows of ``targets``."""
    import torch

    return (torch.logsumexp(logits, -1) - torch.logsumexp(logits.masked_fill(~targets, -math.inf), -1)).mean()


def _check_targets(targets: np.ndarray, demos: Demonstrations) -> np.ndarray:
    targets = np.asarray(targets)
    if targets.shape != demos.masks.shape:
        raise ValueError(f"targets must have the masks' shape {demos.masks.shape}, got {targets.shape}")
    sets = targets != 0
    rows = np.arange(len(demos.actions))
    for problem, bad in (("is empty", ~sets.any(1)), ("holds an infeasible action", (sets & (demos.masks == 0)).any(1)),
                         ("leaves out the demonstrated action", ~sets[rows, demos.actions])):
        if bad.any():
            raise ValueError(f"targets: the set of transition {int(np.flatnonzero(bad)[0])} {problem} "
                             f"({int(bad.sum())} such rows)")
    return sets


def train_bc(
    demos: Demonstrations, config: BCConfig | None = None, *, observation_space: Any | None = None,
    metadata: Mapping[str, Any] | None = None, progress: bool = True, log: Any | None = None,
    checkpoint: Any | None = None, init: BCPolicy | None = None, targets: np.ndarray | None = None,
) -> tuple[BCPolicy, dict[str, list[float]]]:
    """Fit a :class:`BCPolicy` to demonstrations (cross-entropy over masked logits).

    With ``targets`` (each transition's optimal actions, :mod:`agents.optimal_sets`) the loss is
    the likelihood of the set, ``−log Σ_{a∈A*} π(a|s)``, and the accuracies count a greedy
    action in the set.

    :param demos: transitions with their action masks (:func:`agents.demos.load_demonstrations`).
    :param config: hyper-parameters (default :class:`BCConfig`).
    :param observation_space: the ``Dict`` observation space; when given, the inputs are mapped
        from its bounds to ``[-1, 1]`` (:func:`agents.features.bounds_scale`).
    :param metadata: stored with the policy.
    :param progress: show a progress bar over the epochs.
    :param log: optional ``callable(epoch, record)`` called after each epoch.
    :param checkpoint: optional ``callable(epoch, policy)`` called after each epoch (the policy
        as trained so far; :meth:`BCPolicy.save` it to keep it).
    :param init: continue training this policy (its network, keys and input scaling; it is
        trained in place) instead of a new one.
    :param targets: ``(n, n_actions)`` sets of optimal actions, each non-empty, feasible and
        holding the demonstrated action (else ``ValueError``).
    :returns: the policy and its history (``loss``, ``train_accuracy``, ``val_accuracy`` per epoch).
    """
    import torch
    from tqdm.auto import tqdm

    config = config or BCConfig()
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    train_rows, val_rows = _split(demos, config.validation_fraction, rng)
    keys = sorted(demos.observations)
    flat = torch.as_tensor(flatten_observation(demos.observations, keys))
    masks = torch.as_tensor(demos.masks)
    actions = torch.as_tensor(demos.actions)
    n_actions = int(demos.masks.shape[1])
    offset = scale = None
    if observation_space is not None:
        from .features import bounds_scale

        offset, scale = bounds_scale(observation_space)
    key_sizes = [int(np.asarray(demos.observations[k]).reshape(len(demos.actions), -1).shape[1]) for k in keys]
    target_kind = "expert" if targets is None else "optimal-set"
    if init is None:
        policy = BCPolicy(flat.shape[1], n_actions, config.hidden_sizes, keys,
                          {**dict(metadata or {}), "bc_config": asdict(config), "bc_targets": target_kind},
                          offset, scale,
                          config.architecture, key_sizes)
    else:
        if init.n_inputs != flat.shape[1] or init.n_actions != n_actions or list(init.keys) != keys:
            raise ValueError(f"init: a policy of {init.n_inputs} inputs and {init.n_actions} actions over keys "
                             f"{list(init.keys)} cannot continue on {flat.shape[1]} inputs, {n_actions} actions, "
                             f"keys {keys}")
        if init.architecture != config.architecture:
            raise ValueError(f"init: a policy of architecture {init.architecture!r} cannot continue as "
                             f"{config.architecture!r}")
        policy = init
        policy.metadata["bc_targets"] = target_kind
    net = policy.network
    inputs = policy.scaled(flat)
    infeasible = masks == 0
    sets = None if targets is None else torch.as_tensor(_check_targets(targets, demos))
    train_set = inputs[train_rows], infeasible[train_rows], actions[train_rows], \
        None if sets is None else sets[train_rows]
    val_set = inputs[val_rows], infeasible[val_rows], actions[val_rows], None if sets is None else sets[val_rows]
    optimiser = torch.optim.AdamW(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    history: dict[str, list[float]] = {"loss": [], "train_accuracy": [], "val_accuracy": []}
    tr = torch.as_tensor(train_rows)
    generator = torch.Generator().manual_seed(config.seed)
    for epoch in tqdm(range(config.epochs), desc="behaviour cloning", unit="epoch", disable=not progress):
        net.train()
        order = tr[torch.randperm(tr.numel(), generator=generator)]
        total = 0.0
        for start in range(0, order.numel(), config.batch_size):
            rows = order[start : start + config.batch_size]
            logits = net(inputs[rows]).masked_fill(infeasible[rows], MASKED_LOGIT)
            if sets is None:
                loss = torch.nn.functional.cross_entropy(logits, actions[rows])
            else:
                loss = _set_loss(logits, sets[rows])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * rows.numel()
        net.eval()
        record = {
            "loss": total / max(1, tr.numel()),
            "train_accuracy": _accuracy(net, *train_set),
            "val_accuracy": _accuracy(net, *val_set),
        }
        for key, value in record.items():
            history[key].append(value)
        if log is not None:
            log(epoch, record)
        if checkpoint is not None:
            checkpoint(epoch, policy)
    return policy, history


def pretrain_maskable_ppo(
    model: Any, demos: Demonstrations, *, epochs: int = 50, batch_size: int = 256, learning_rate: float = 1e-3,
    value_coef: float = 0.5, seed: int = 0, progress: bool = True,
) -> dict[str, list[float]]:
    """Behaviour cloning of a ``MaskablePPO`` policy's actor on demonstrations, in place.

    The actor minimises the negative log-likelihood of the expert's actions under the masked
    distribution (``policy.evaluate_actions(..., action_masks=...)``); the critic is fitted to
    the demonstrations' returns discounted by ``model.gamma`` (weight ``value_coef``; 0 leaves
    it untouched), so that the first PPO updates do not undo the cloned actor. The critic's
    targets are the dataset's rewards: train in an environment with the same reward settings.

    :returns: history of ``loss`` and ``accuracy`` (greedy masked actions) per epoch.
    """
    import torch
    from tqdm.auto import tqdm

    policy = model.policy
    device = policy.device
    obs = {k: torch.as_tensor(v, device=device) for k, v in demos.observations.items()}
    actions = torch.as_tensor(demos.actions, device=device)
    masks = torch.as_tensor(demos.masks, device=device)
    rtg = torch.as_tensor(demos.discounted_returns(float(model.gamma)), device=device)
    optimiser = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    generator = torch.Generator().manual_seed(seed)
    history: dict[str, list[float]] = {"loss": [], "accuracy": []}
    n = actions.numel()
    for _ in tqdm(range(epochs), desc="BC pre-training", unit="epoch", disable=not progress):
        policy.set_training_mode(True)
        total = 0.0
        order = torch.randperm(n, generator=generator).to(device)
        for start in range(0, n, batch_size):
            rows = order[start : start + batch_size]
            batch = {k: v[rows] for k, v in obs.items()}
            values, log_prob, _ = policy.evaluate_actions(batch, actions[rows], action_masks=masks[rows])
            loss = -log_prob.mean()
            if value_coef > 0:
                loss = loss + value_coef * torch.nn.functional.mse_loss(values.flatten(), rtg[rows])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * rows.numel()
        policy.set_training_mode(False)
        with torch.no_grad():
            dist = policy.get_distribution(obs, action_masks=demos.masks)
            greedy = dist.get_actions(deterministic=True)
        history["loss"].append(total / n)
        history["accuracy"].append(float((greedy == actions).float().mean()))
    return history

