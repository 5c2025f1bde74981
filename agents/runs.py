"""Trained agents on disk: one run folder per training, and loading any of them back.

A run folder holds:

=====================  =========================================================
``agent.json``         algorithm, environment id and keyword arguments, seed,
                       training budget and wall time, the hyper-parameter entry
``model.zip``          the stable-baselines3 model (RL), or
``policy.pt``          the :class:`~agents.bc.BCPolicy` (behaviour cloning)
``evaluations.json``   the learning curve: periodic evaluations during training
``checkpoints/``       intermediate models (RL)
``tb/``                TensorBoard logs
=====================  =========================================================
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .evaluation import Policy

__all__ = [
    "AGENT_FILE",
    "CURVE_FILE",
    "LoadedAgent",
    "load_agent",
    "policy_of",
    "read_curve",
    "write_json",
]

AGENT_FILE = "agent.json"
CURVE_FILE = "evaluations.json"
MODEL_FILE = "model.zip"
BC_FILE = "policy.pt"
#: algorithms whose ``predict`` takes the action masks
MASKED = ("maskable_ppo", "bc_maskable_ppo", "bc")


def write_json(path: Path, data: Any) -> Path:
    """Write ``data`` as indented JSON (``nan``/``inf`` written as ``null``)."""

    def clean(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, Mapping):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [clean(v) for v in value]
        if isinstance(value, np.generic):
            return clean(value.item())
        if isinstance(value, Path):
            return str(value)
        if callable(value):
            return getattr(value, "__name__", repr(value))
        return value

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(clean(data), indent=2) + "\n")
    return path


def policy_of(model: Any, algo: str) -> Policy:
    """The evaluation :data:`~agents.evaluation.Policy` of a trained model (greedy)."""
    if algo in MASKED:
        return lambda obs, mask: int(model.predict(obs, deterministic=True, action_masks=mask)[0])
    return lambda obs, mask: int(model.predict(obs, deterministic=True)[0])


@dataclass
class LoadedAgent:
    """A trained agent read from its run folder.

    :param name: display name (the folder's name).
    :param algo: algorithm.
    :param model: the policy object (``predict``-able).
    :param env_id: environment id it was trained on.
    :param env_kwargs: keyword arguments of its training environment.
    :param meta: the whole ``agent.json``.
    :param curve: its learning curve (``timesteps``, ``success_rate``, ``score``), maybe empty.
    """

    name: str
    algo: str
    model: Any
    env_id: str
    env_kwargs: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    curve: dict[str, list[float]] = field(default_factory=dict)

    @property
    def policy(self) -> Policy:
        return policy_of(self.model, self.algo)

    @property
    def train_steps(self) -> int:
        return int(self.meta.get("train_steps") or 0)

    @property
    def demo_steps(self) -> int:
        """Expert transitions learnt from (BC, or the BC pre-training of RL)."""
        pretrain = self.meta.get("bc_pretrain") or {}
        return int(self.meta.get("transitions") or pretrain.get("transitions") or 0)

    @property
    def train_seconds(self) -> float:
        value = self.meta.get("train_seconds")
        return math.nan if value is None else float(value)


def read_curve(folder: Path) -> dict[str, list[float]]:
    """The learning curve of a run folder (empty if it has none)."""
    path = Path(folder) / CURVE_FILE
    if not path.is_file():
        return {}
    data = json.loads(path.read_text())
    return {k: [math.nan if v is None else v for v in vals] for k, vals in data.items() if isinstance(vals, list)}


def load_agent(path: str | Path, name: str | None = None) -> LoadedAgent:
    """Load a trained agent from its run folder (or the model file inside it).

    :param path: a run folder written by ``micromanip train``, or its ``model.zip``/``policy.pt``.
    :param name: display name; default the folder's name.
    """
    from .hyperparams import algorithm_class

    path = Path(path)
    folder = path if path.is_dir() else path.parent
    meta_path = folder / AGENT_FILE
    if not meta_path.is_file():
        raise FileNotFoundError(f"{folder} is not a run folder (no {AGENT_FILE})")
    meta = json.loads(meta_path.read_text())
    algo = meta["algo"]
    if algo == "bc":
        from .bc import BCPolicy

        model = BCPolicy.load(folder / BC_FILE)
    else:
        model_path = folder / MODEL_FILE
        if not model_path.is_file():
            raise FileNotFoundError(f"no {MODEL_FILE} in {folder}")
        model = algorithm_class(algo).load(model_path, device="cpu")
    return LoadedAgent(name or folder.name, algo, model, meta["env_id"], dict(meta.get("env_kwargs") or {}),
                       meta, read_curve(folder))
