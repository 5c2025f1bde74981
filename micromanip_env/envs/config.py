"""Configuration of ``MicroHand-v0``: one frozen dataclass, every field with its unit.

The dataclass is the one source of defaults. Load it from YAML (``configs/env/*.yaml``),
override fields with keyword arguments (``gym.make("MicroHand-v0", object="a", mu=0.4)``);
unknown keys are rejected with the list of known ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..geometry import BUILTIN_OBJECTS, PlanarObject
from ..lattice import GOAL_LIMIT
from ..params import HandParams

__all__ = ["DISTURBANCE_FIELDS", "INFEASIBLE_POLICIES", "REWARD_MODES", "MicroHandConfig"]

REWARD_MODES = ("sparse", "dense", "planner")
INFEASIBLE_POLICIES = ("terminate", "noop")
#: the disturbance settings (all 0 = off, the default); see ``docs/disturbances.md``
DISTURBANCE_FIELDS = ("slip_probability", "loss_probability", "theta_noise", "contact_noise")

_HAND = HandParams()


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return float(value)


@dataclass(frozen=True)
class MicroHandConfig:
    """Everything that defines a ``MicroHand-v0`` environment.

    :param object: a built-in object name (``square120``, ``a``, ``b``, ``c``), the path of a
        ``.yaml``/``.json`` vertex list or a ``.dxf`` drawing, a :class:`PlanarObject`, or a
        vertex list ``[[x, y], ...]`` in µm (made a ``PlanarObject`` named ``"custom"``).
    :param n_samples: contour samples ``l`` (≥ 8); ``None`` = the object's default.
    :param finger_radius: finger radius ``r``, µm.
    :param mu: friction coefficient.
    :param pull_off: finger–object pull-off force ``f_po``, µN.
    :param max_push: largest finger push ``f_max``, µN.
    :param hold_wrench: disturbance a stable grasp resists ``w_hold``, µN.
    :param substrate_pull_off: object–substrate pull-off force ``f_sub``, µN.
    :param clearance: smallest finger gap, µm.
    :param vertex_margin: no contact closer than this to a vertex, µm.
    :param substrate_band: inaccessible band above the substrate while resting, µm.
    :param detach_distance: back-off ``C`` and cost of a detach, µm; ``None`` = ``finger_radius``.
    :param w_rot: rotation weight of the cost, ``w_rot·ρ·|Δθ|`` µm (≥ 0).
    :param detours: an attaching finger's path keeps ``2r`` from the other two fingers too and
        costs the way around them (``inf``, an illegal attach, where there is none), the default;
        ``False``: the path around the part alone (:class:`~micromanip_env.lattice.LatticeRules`).
        The masks tell from the geometry whether such a path exists wherever they can
        (:func:`~micromanip_env._path_kernels.attach_possible`); an attach taken, or one they
        cannot tell, is priced once per process (about 1 ms). The priced attaches are shared by
        every env of the model in the process, so step such envs from one thread at a time.
    :param goal_range: ``(low, high)``, rad: ``θ_goal`` is drawn uniformly from it at reset.
    :param goal_tolerance: success when held within this of ``θ_goal``, rad (0 ≤ tol ≤ π/4).
    :param reward_mode: ``"sparse"``, ``"dense"`` or ``"planner"`` (dense + shaping).
    :param travel_weight: dense reward lost per ``ρ`` µm of cost (finger travel).
    :param progress_weight: dense reward per rad of progress toward ``θ_goal``, 1/rad.
    :param success_bonus: dense reward on success (the default outweighs the optimal plans'
        costs to goals in [−π, π] on the built-ins, a few ``ρ``, so that succeeding pays).
    :param drop_penalty: dense penalty when the object is dropped or the hand is stuck.
    :param infeasible_action: ``"terminate"`` (an infeasible action drops the object: the episode
        ends, failure) or ``"noop"`` (nothing happens, ``infeasible_penalty`` is subtracted).
    :param infeasible_penalty: dense penalty of an infeasible action under ``"noop"`` (in
        sparse mode such a step earns the usual ``−1``).
    :param gamma: discount of the potential-based shaping ``γ·Φ(s') − Φ(s)`` (planner mode).
    :param no_plan_potential: ``Φ`` of a state from which the planner finds no plan, in units
        of ``ρ`` of cost-to-go (≤ 0).
    :param max_episode_steps: the environment truncates the episode after this many steps.
        Set it in the configuration (YAML, ``config={...}``): ``gym.make``'s own
        ``max_episode_steps`` keyword never reaches the environment (Gymnasium turns it into a
        ``TimeLimit`` wrapper, which can only shorten episodes).
    :param slip_probability: contact slip: the probability per step, in [0, 1], that one contact
        of the held object slides 1 or 2 samples along its edge (0 = off).
    :param loss_probability: finger loss: the probability per step, in [0, 1], that one contact
        finger of the held object lets go (0 = off).
    :param theta_noise: standard deviation of the Gaussian noise on the observed ``θ``, rad,
        in [0, π] (0 = off).
    :param contact_noise: standard deviation of the Gaussian noise on the observed contact
        positions (arc length along the contour), µm, in [0, 1000] (0 = off).
    """

    object: str | PlanarObject = "b"
    n_samples: int | None = None
    finger_radius: float = _HAND.finger_radius  # µm
    mu: float = _HAND.mu  # 1
    pull_off: float = _HAND.pull_off  # µN
    max_push: float = _HAND.max_push  # µN
    hold_wrench: float = _HAND.hold_wrench  # µN
    substrate_pull_off: float = _HAND.substrate_pull_off  # µN
    clearance: float = _HAND.clearance  # µm
    vertex_margin: float = _HAND.vertex_margin  # µm
    substrate_band: float = _HAND.substrate_band  # µm
    detach_distance: float | None = None  # µm; None -> finger_radius
    w_rot: float = 0.01  # 1
    detours: bool = True
    goal_range: tuple[float, float] = field(default=(-math.pi, math.pi))  # rad
    goal_tolerance: float = 1e-6  # rad
    reward_mode: str = "dense"
    travel_weight: float = 1.0  # reward per ρ of cost
    progress_weight: float = 1.0  # reward per rad
    success_bonus: float = 10.0  # reward
    drop_penalty: float = 10.0  # reward
    infeasible_action: str = "terminate"
    infeasible_penalty: float = 0.1  # reward
    gamma: float = 0.99  # 1
    no_plan_potential: float = -10.0  # ρ of cost-to-go
    max_episode_steps: int = 200  # steps
    slip_probability: float = 0.0  # per step
    loss_probability: float = 0.0  # per step
    theta_noise: float = 0.0  # rad (standard deviation)
    contact_noise: float = 0.0  # µm (standard deviation)

    def __post_init__(self) -> None:
        self._check_model_fields()
        self._check_episode_fields()
        self._check_disturbance_fields()

    def _check_model_fields(self) -> None:
        obj = self.object
        if not isinstance(obj, str | Path | PlanarObject):
            if isinstance(obj, bytes | Mapping) or not hasattr(obj, "__len__"):
                raise TypeError(
                    "object must be a built-in name, a file path, a PlanarObject or a vertex list "
                    f"[[x, y], ...] in µm, got {type(obj).__name__}"
                )
            obj = PlanarObject.from_vertices(obj)  # validates the polygon, ValueError naming the defect
        if isinstance(obj, Path):
            obj = str(obj)
        object.__setattr__(self, "object", obj)
        if isinstance(self.object, str) and self.object not in BUILTIN_OBJECTS and not Path(self.object).is_file():
            raise ValueError(
                f"unknown object {self.object!r}: use a built-in name {sorted(BUILTIN_OBJECTS)} or the path "
                "of an existing object file (.yaml, .json, .dxf)"
            )
        if self.n_samples is not None:
            if isinstance(self.n_samples, bool) or not isinstance(self.n_samples, int):
                raise TypeError(f"n_samples must be an integer or None, got {self.n_samples!r}")
            if self.n_samples < 8:
                raise ValueError(f"n_samples must be ≥ 8, got {self.n_samples}")
        self.hand_params()  # validates every hand field

    def _check_episode_fields(self) -> None:
        floats = ("w_rot", "goal_tolerance", "travel_weight", "progress_weight", "success_bonus",
                  "drop_penalty", "infeasible_penalty", "gamma", "no_plan_potential")
        for name in floats:
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        if self.w_rot < 0:
            raise ValueError(f"w_rot must be ≥ 0, got {self.w_rot}")
        if not isinstance(self.detours, bool):
            raise TypeError(f"detours must be true or false, got {self.detours!r}")
        goal = self.goal_range
        if isinstance(goal, str) or not hasattr(goal, "__len__") or len(goal) != 2:
            raise ValueError(f"goal_range must be a (low, high) pair in rad, got {goal!r}")
        low, high = (_real("goal_range", v) for v in goal)
        if low > high:
            raise ValueError(f"goal_range low {low} exceeds high {high}")
        if max(abs(low), abs(high)) > GOAL_LIMIT:
            raise ValueError(
                f"goal_range ({low:.6g}, {high:.6g}) rad reaches beyond ±{GOAL_LIMIT:.4f} rad (ten turns), "
                "the largest goal plans may span"
            )
        object.__setattr__(self, "goal_range", (low, high))
        if not 0 <= self.goal_tolerance <= math.pi / 4:
            raise ValueError(f"goal_tolerance must lie in [0, π/4] rad, got {self.goal_tolerance}")
        if self.reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {self.reward_mode!r}")
        if self.infeasible_action not in INFEASIBLE_POLICIES:
            raise ValueError(
                f"infeasible_action must be one of {INFEASIBLE_POLICIES}, got {self.infeasible_action!r}"
            )
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if self.no_plan_potential > 0:
            raise ValueError(f"no_plan_potential must be ≤ 0, got {self.no_plan_potential}")
        steps = self.max_episode_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"max_episode_steps must be an integer ≥ 1, got {steps!r}")

    def _check_disturbance_fields(self) -> None:
        ranges = {"slip_probability": (1.0, ""), "loss_probability": (1.0, ""),
                  "theta_noise": (math.pi, " rad"), "contact_noise": (1000.0, " µm")}
        for name, (high, unit) in ranges.items():
            value = _real(name, getattr(self, name))
            if not 0.0 <= value <= high:
                shown = "π" if high == math.pi else f"{high:g}"
                raise ValueError(f"{name} must lie in [0, {shown}]{unit}, got {value}")
            object.__setattr__(self, name, value)

    # -- derived -----------------------------------------------------------------------------
    @property
    def disturbed(self) -> bool:
        """Some disturbance is on (a nonzero slip or loss probability or noise level)."""
        return any(getattr(self, name) > 0 for name in DISTURBANCE_FIELDS)

    def hand_params(self) -> HandParams:
        """The :class:`HandParams` of this configuration."""
        return HandParams.from_dict({name: getattr(self, name) for name in HandParams.field_names()})

    def planar_object(self) -> PlanarObject:
        """The configured object (built-in, loaded from its file, or the one given)."""
        if isinstance(self.object, PlanarObject):
            return self.object
        return PlanarObject.from_spec(self.object)

    @property
    def object_name(self) -> str:
        """The object's name: the built-in name, the file's stem or the ``PlanarObject``'s name."""
        if isinstance(self.object, PlanarObject):
            return self.object.name
        return self.object if self.object in BUILTIN_OBJECTS else Path(self.object).stem

    @property
    def goal_bound(self) -> float:
        """Largest ``|θ_goal|`` the configuration allows, rad."""
        return max(abs(self.goal_range[0]), abs(self.goal_range[1]))

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def check_keys(cls, keys: Any, where: str = "MicroHandConfig") -> None:
        """Raise ``ValueError`` naming the unknown keys and listing the known ones."""
        known = cls.field_names()
        unknown = sorted(str(k) for k in set(keys) - set(known))
        if unknown:
            raise ValueError(f"unknown {where} key(s) {unknown}; known keys: {list(known)}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> MicroHandConfig:
        """Build from a mapping, rejecting unknown keys with the list of known ones."""
        if not isinstance(values, Mapping):
            raise TypeError(f"a configuration is a mapping, got {type(values).__name__}")
        cls.check_keys(values)
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> MicroHandConfig:
        """Load a YAML file (a mapping of fields), then apply ``overrides``.

        A relative ``object`` path in the file is taken relative to the file's folder.
        """
        import yaml

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"environment config not found: {path}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"cannot parse {path}: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of configuration fields")
        cls.check_keys(data, where=f"{path}")
        obj = data.get("object")
        if isinstance(obj, str) and obj not in BUILTIN_OBJECTS and not Path(obj).is_absolute():
            data["object"] = str(path.parent / obj)
        return cls.from_dict(data).replace(**overrides)

    def replace(self, **overrides: Any) -> MicroHandConfig:
        """A copy with some fields changed (unknown keys rejected)."""
        if not overrides:
            return self
        self.check_keys(overrides)
        return dataclasses.replace(self, **overrides)

    @classmethod
    def resolve(
        cls, config: MicroHandConfig | Mapping[str, Any] | str | Path | None, overrides: Mapping[str, Any]
    ) -> MicroHandConfig:
        """The configuration an environment is built from: ``config`` (a config, a mapping, a
        YAML path, or ``None`` for the defaults) with ``overrides`` applied."""
        if config is None:
            base = cls()
        elif isinstance(config, MicroHandConfig):
            base = config
        elif isinstance(config, Mapping):
            base = cls.from_dict(config)
        elif isinstance(config, str | Path):
            base = cls.from_yaml(config)
        else:
            raise TypeError(f"config must be a MicroHandConfig, a mapping or a YAML path, got {config!r}")
        return base.replace(**dict(overrides))

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain data (a ``PlanarObject`` as ``{"name", "vertices"}``, the file
        format :meth:`PlanarObject.from_file` reads)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if isinstance(self.object, PlanarObject):
            values["object"] = {"name": self.object.name, "vertices": self.object.vertices.tolist()}
        return values
