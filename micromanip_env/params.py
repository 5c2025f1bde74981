"""Physical parameters of the micro-hand and its adhesive contacts.

Units everywhere: µm, µN, rad.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["HandParams"]


def _check_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if allow_zero and value < 0:
        raise ValueError(f"{name} must be ≥ 0, got {value}")
    if not allow_zero and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")


@dataclass(frozen=True)
class HandParams:
    """Parameters of the three-finger hand and of the adhesion contact model.

    :param finger_radius: radius ``r`` of the cylindrical fingers, µm (> 0).
    :param mu: friction coefficient ``µ`` (≥ 0).
    :param pull_off: finger–object pull-off force ``f_po``, µN (≥ 0): a finger can pull this hard.
    :param max_push: largest normal push ``f_max`` of a finger, µN (> 0).
    :param hold_wrench: ``w_hold``, µN (> 0): a stable grasp resists every disturbance wrench of
        this norm, i.e. its quality is at least ``hold_wrench``.
    :param substrate_pull_off: object–substrate pull-off force ``f_sub``, µN (≥ 0), which the
        grasp that lifts the object must overcome.
    :param clearance: smallest gap between a finger and anything else, µm (≥ 0).
    :param vertex_margin: contacts closer than this to a vertex are not admissible, µm (≥ 0).
    :param substrate_band: while the object rests, samples closer than this to the substrate
        line are inaccessible, µm (≥ 0).
    :param detach_distance: ``C``, how far a detaching finger backs off along the normal and the
        cost of a detach, µm (> 0); ``None`` means ``finger_radius``.
    """

    finger_radius: float = 35.0  # µm
    mu: float = 0.3  # 1
    pull_off: float = 1.0  # µN
    max_push: float = 10.0  # µN
    hold_wrench: float = 0.4  # µN
    substrate_pull_off: float = 1.0  # µN
    clearance: float = 2.0  # µm
    vertex_margin: float = 2.0  # µm
    substrate_band: float = 2.0  # µm
    detach_distance: float | None = field(default=None)  # µm; None -> finger_radius

    def __post_init__(self) -> None:
        _check_positive("finger_radius", self.finger_radius)
        _check_positive("mu", self.mu, allow_zero=True)
        _check_positive("pull_off", self.pull_off, allow_zero=True)
        _check_positive("max_push", self.max_push)
        _check_positive("hold_wrench", self.hold_wrench)
        _check_positive("substrate_pull_off", self.substrate_pull_off, allow_zero=True)
        _check_positive("clearance", self.clearance, allow_zero=True)
        _check_positive("vertex_margin", self.vertex_margin, allow_zero=True)
        _check_positive("substrate_band", self.substrate_band, allow_zero=True)
        if self.detach_distance is None:
            object.__setattr__(self, "detach_distance", float(self.finger_radius))
        _check_positive("detach_distance", self.detach_distance)
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> HandParams:
        """Build from a mapping, rejecting unknown keys with the list of known ones."""
        known = cls.field_names()
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"unknown HandParams key(s) {unknown}; known keys: {list(known)}")
        return cls(**values)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)
