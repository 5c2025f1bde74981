"""The environment's model: hand model, lattice rules and the flat arrays of the step kernels.

One :class:`LatticeEngine` per (object, hand, sample count, ``w_rot``, detours) per process: every
environment of the same configuration shares it (the stability tables come from the disk
cache across processes, see :mod:`micromanip_env.tables`).
"""

from __future__ import annotations

import math
import threading
from typing import NamedTuple

import numpy as np

from ..hand import N_FINGERS, HandModel
from ..lattice import LatticeRules, LatticeState, n_actions
from ..tables import table_key
from . import _step_kernels as kern
from .config import MicroHandConfig
from .rewards import PlannerPotential

__all__ = ["OBS_SIZE", "LatticeEngine", "StepModel", "engine_for"]

#: Length of the ``observation`` vector: cos θ, sin θ, resting, 5 per finger, quality.
OBS_SIZE = 3 + 5 * N_FINGERS + 1
GOAL_SIZE = 4

class StepModel(NamedTuple):
    """The model tables of the step kernels (:mod:`._env_kernels`), named and ordered as their
    parameters ``flags3 … scalars`` (a test holds the two orders together)."""

    flags3: np.ndarray
    flags2: np.ndarray
    per_sample: np.ndarray
    attach_cost: np.ndarray | kern.AttachCosts
    near: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    features: np.ndarray
    scalars: np.ndarray

    @property
    def refresh_tables(self) -> tuple[np.ndarray, ...]:
        """The tables of a refresh or a reset (all of them: the attach masks read which attaches
        have a path), in parameter order."""
        return tuple(self)


_ENGINES: dict[tuple[str, float, bool], LatticeEngine] = {}
_LOCK = threading.Lock()


def engine_for(config: MicroHandConfig) -> LatticeEngine:
    """The shared engine of ``config``'s object, hand, sample count, ``w_rot`` and detours."""
    obj = config.planar_object()
    params = config.hand_params()
    n_samples = obj.default_samples if config.n_samples is None else config.n_samples
    key = (table_key(obj, params, n_samples), config.w_rot, config.detours)
    with _LOCK:
        engine = _ENGINES.get(key)
        if engine is None:
            model = HandModel(obj, params, n_samples, progress=False)
            engine = LatticeEngine(LatticeRules(model, w_rot=config.w_rot, detours=config.detours))
            _ENGINES[key] = engine
    return engine


class LatticeEngine:
    """Flat, read-only arrays of one :class:`LatticeRules` for the step kernels.

    :param rules: the reference lattice rules (costs, tables, park points).
    """

    def __init__(self, rules: LatticeRules) -> None:
        model = rules.model
        t = model.tables
        l = model.n_samples
        self.rules = rules
        self.model = model
        self.n_samples = l
        self.n_actions = n_actions(l)
        self.rho = model.rho
        self.dtheta = model.dtheta
        flags3 = t.stable3.astype(np.uint8) * kern.STABLE
        flags3 |= rules.detach3.astype(np.uint8) * kern.DETACH_OK
        flags3 |= t.pickup3.astype(np.uint8) * kern.PICKUP
        flags2 = t.stable2.astype(np.uint8) * kern.STABLE
        flags2 |= t.pickup2.astype(np.uint8) * kern.PICKUP
        flags2 |= rules.separated.astype(np.uint8) * kern.SEPARATED
        self.flags3 = np.ascontiguousarray(flags3)
        self.flags2 = np.ascontiguousarray(flags2)
        self.per_sample = np.ascontiguousarray(
            np.column_stack([t.accessible.astype(np.int64), model.samples.edges.astype(np.int64),
                             rules.detach_clear_resting.astype(np.int64)])
        )
        #: ``[resting, park row, j]`` (µm); with detours wrapped in an :class:`AttachCosts`
        self.attach_table = np.ascontiguousarray(
            np.stack([rules.attach_cost_held, rules.attach_cost_resting]).astype(np.float64))
        self.attach_cost: np.ndarray | kern.AttachCosts = self.attach_table
        if rules.finger_detours:  # attaches priced around the other fingers, as the planners
            self.attach_cost = kern.AttachCosts(self.attach_table, True, rules.detour_model(False),
                                                rules.detour_model(True))
        self.near = np.ascontiguousarray(rules.near, dtype=np.uint8)
        self.quality2 = np.ascontiguousarray(t.quality2, dtype=np.float64)
        self.quality3 = np.ascontiguousarray(t.quality3, dtype=np.float64)
        self.features = self._features()
        #: disturbance arrays (:mod:`._disturb_kernels`): admissible samples, contact frames
        self.admissible = np.ascontiguousarray(t.admissible.astype(np.uint8))
        phase_rate = 2 * np.pi / model.obj.perimeter
        self.frames = np.ascontiguousarray(np.column_stack([
            phase_rate * model.samples.s, np.full(l, phase_rate), model.samples.tangents / self.rho,
        ]))
        params = model.params
        force = max(params.pull_off, math.hypot(params.max_push, params.mu * (params.max_push + params.pull_off)))
        #: |quality| ≤ Σ over 3 contacts of the largest wrench norm (|moment/ρ| ≤ |force|)
        self.quality_bound = float(np.float32(3 * math.sqrt(2) * force / params.hold_wrench * 1.001))
        self.centre_bound = float(np.float32(np.abs(self.features[:, 3:]).max() * 1.001))
        self._potentials: dict[float, PlannerPotential] = {}

    def planner_potential(self, no_plan_potential: float) -> PlannerPotential:
        """The planner potential of this model, shared by every env using it (the planner's
        graph and the memoised cost-to-go are built once)."""
        with _LOCK:
            potential = self._potentials.get(no_plan_potential)
            if potential is None:
                potential = PlannerPotential(self.model, self.rules.w_rot, no_plan_potential,
                                             detours=self.rules.finger_detours)
                self._potentials[no_plan_potential] = potential
        return potential

    def _features(self) -> np.ndarray:
        """Rows ``[flag, cos 2πs/L, sin 2πs/L, x/ρ, y/ρ]``: ``j`` in contact at sample ``j``,
        ``l + j`` parked after sample ``j``, ``2l + f`` finger ``f`` at home."""
        model, rules, l = self.model, self.rules, self.n_samples
        phase = 2 * np.pi * model.samples.s / model.obj.perimeter
        rows = np.zeros((2 * l + N_FINGERS, 5))
        rows[:l, 0] = 1.0
        rows[:l, 1] = np.cos(phase)
        rows[:l, 2] = np.sin(phase)
        rows[:l, 3:] = model.centres / self.rho
        rows[l:, 3:] = rules.park_points / self.rho  # park_points: l after-detach rows, 3 homes
        return np.ascontiguousarray(rows)

    def scalars(self, theta_max: float) -> np.ndarray:
        """The ``scalars`` array of the kernels for a goal bound ``theta_max`` (rad)."""
        out = np.zeros(kern.N_SCALARS)
        out[kern.SC_DTHETA] = self.dtheta
        out[kern.SC_RHO] = self.rho
        out[kern.SC_W_ROT] = self.rules.w_rot
        out[kern.SC_DETACH] = self.rules.detach_cost
        out[kern.SC_Q_SCALE] = 1.0 / self.model.params.hold_wrench
        out[kern.SC_Q_LOW] = -self.quality_bound
        out[kern.SC_Q_HIGH] = self.quality_bound
        out[kern.SC_THETA_MAX] = theta_max
        return out

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the ``observation`` vector (float32)."""
        high = np.ones(OBS_SIZE, dtype=np.float32)
        for f in range(N_FINGERS):
            high[3 + 5 * f + 3 : 3 + 5 * f + 5] = self.centre_bound
        high[-1] = self.quality_bound
        low = -high
        low[2] = 0.0
        low[3::5][:N_FINGERS] = 0.0
        return low, high

    def step_model(self, theta_max: float) -> StepModel:
        """The kernels' model tables for a goal bound ``theta_max`` (rad)."""
        return StepModel(self.flags3, self.flags2, self.per_sample, self.attach_cost, self.near, self.quality2,
                         self.quality3, self.features, self.scalars(theta_max))

    # -- state conversion --------------------------------------------------------------------
    @staticmethod
    def to_state(st: np.ndarray, fs: np.ndarray) -> LatticeState:
        """The :class:`LatticeState` of kernel arrays."""
        contacts = tuple(None if j < 0 else j for j in st[kern.C0 : kern.C0 + 3].tolist())
        parks = tuple(None if p == kern.IN_CONTACT else p for p in st[kern.P0 : kern.P0 + 3].tolist())
        return LatticeState(int(st[kern.K]), contacts, parks, bool(st[kern.RESTING]),  # type: ignore[arg-type]
                            float(fs[kern.THETA]))

    def nbytes(self) -> int:
        """Bytes of the arrays this engine adds to its hand model's tables."""
        return int(sum(a.nbytes for a in (self.flags3, self.flags2, self.per_sample,
                                          self.attach_table, self.near, self.features)))
