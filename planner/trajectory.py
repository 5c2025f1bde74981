"""Executable trajectories of plans: format ``microhand-trajectory/1`` (DESIGN §7).

A plan's key configurations (object frame) become samples in the **world frame**: the substrate
is the line ``y = 0``; units µm, rad, s. The motion:

- **Resting**: the part sits on the substrate at ``θ = 0``, its centroid at ``(0, −y_rest)``
  (``y_rest`` = the object-frame height of its lowest point, negative).
- **Lift**: the whole hand translates the part straight up until its centroid is at height
  ``lift_height`` (default: ``max(ρ, farthest finger place from the centroid + r) + r``, so no
  finger and no point of the part reaches the substrate whatever the orientation).
- **Held**: the centroid stays fixed in the world (translations of the whole hand are free) and
  the part turns about it. While rolling, each contact finger's centre is
  ``p(s) + r·n(s)`` with ``s = s_j − r·(θ − θ_k)`` for every ``θ`` between lattice points (its
  edge's straight piece, so it stays at distance ``r`` from the contour); a parked finger moves
  rigidly with the object frame.
- **Attach / detach**: the moving finger follows the exact path polyline of
  :class:`~micromanip_env.finger_paths.FingerPaths` (the back-off segment for a detach); its
  length is the action's charged cost.

Consecutive samples move no finger more than ``max_step`` µm; the time between them is the
largest finger displacement divided by ``speed`` (µm/s).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from micromanip_env.files import write_atomic
from micromanip_env.lattice import LatticeRules, LatticeState, decode_action

if TYPE_CHECKING:
    from .plan import Plan

__all__ = ["CSV_COLUMNS", "DEFAULT_SPEED", "FORMAT", "SUFFIXES", "build_trajectory", "check_suffix",
           "save_trajectory"]

FORMAT = "microhand-trajectory/1"
#: Default finger speed of the time law, µm/s.
DEFAULT_SPEED = 100.0


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _resample(path: np.ndarray, max_step: float) -> np.ndarray:
    """Points along the polyline ``path`` (first excluded, last included), no two consecutive
    ones (nor the first point and the next) farther apart than ``max_step``."""
    out = []
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / max_step - 1e-12))
        u = np.arange(1, n + 1)[:, None] / n
        out.append(a + u * (b - a))
    return np.vstack(out) if out else np.zeros((0, 2))


class _Writer:
    """Accumulates samples of one plan."""

    def __init__(self, rules: LatticeRules, speed: float) -> None:
        self.rules = rules
        self.speed = speed
        self.samples: list[dict[str, Any]] = []
        self.t = 0.0
        self.last: np.ndarray | None = None

    def add(self, step: int, centre: np.ndarray, theta: float, local: np.ndarray, contact: list[bool],
            resting: bool) -> None:
        world = centre + local @ _rot(theta).T
        if self.last is not None:
            self.t += float(np.linalg.norm(world - self.last, axis=1).max()) / self.speed
        self.last = world
        self.samples.append({
            "t": self.t, "step": step, "object": [float(centre[0]), float(centre[1]), float(theta)],
            "fingers": world.tolist(), "contact": list(contact), "resting": bool(resting),
        })


def _contact_centre(rules: LatticeRules, j: int, dtheta_since: float) -> np.ndarray:
    """Object-frame centre of a finger that touched sample ``j`` and has rolled by
    ``dtheta_since`` since (along ``j``'s edge: ``s = s_j − r·Δθ``)."""
    smp = rules.model.samples
    r = rules.model.params.finger_radius
    return smp.points[j] - r * dtheta_since * smp.tangents[j] + r * smp.normals[j]


def build_trajectory(rules: LatticeRules, plan: Plan, theta_goal: float, max_step: float = 1.0,
                     speed: float = DEFAULT_SPEED, lift_height: float | None = None) -> dict[str, Any]:
    """The ``microhand-trajectory/1`` record of ``plan`` (a JSON-ready ``dict``).

    :param rules: the rules the plan was made with.
    :param plan: a found plan.
    :param theta_goal: the plan's goal, rad.
    :param max_step: largest finger displacement between consecutive samples, µm (> 0).
    :param speed: finger speed of the time law, µm/s (> 0).
    :param lift_height: world height of the centroid once lifted, µm (default: see the module).
    """
    if not plan.found:
        raise ValueError(f"no trajectory for a plan that was not found ({plan.reason})")
    for name, value in (("max_step", max_step), ("speed", speed)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    model = rules.model
    r = model.params.finger_radius
    places = np.vstack([model.centres, rules.park_points])
    auto = max(rules.rho, float(np.linalg.norm(places, axis=1).max()) + r) + r
    if lift_height is None:
        lift_height = auto
    if not (isinstance(lift_height, int | float) and math.isfinite(lift_height) and lift_height > 0):
        raise ValueError(f"lift_height must be a finite number > 0 µm, got {lift_height!r}")
    rest_centre = np.array([0.0, -model.obj.rest_line()])
    held_centre = np.array([0.0, float(lift_height)])
    states = plan.states
    writer = _Writer(rules, float(speed))
    first = states[0]
    centre = rest_centre if first.resting else held_centre
    writer.add(0, centre, first.theta, rules.finger_positions(first), [j is not None for j in first.contacts],
               first.resting)
    step_costs: list[float] = []
    for i, action in enumerate(plan.actions):
        before, after = states[i], states[i + 1]
        step_costs.append(float(rules.apply(before, action, theta_goal)[1]))
        info = decode_action(action, rules.n_samples)
        contact = [j is not None for j in before.contacts]
        local = rules.finger_positions(before)
        if info.kind == "lift":
            rise = float(held_centre[1] - centre[1])
            n = max(1, math.ceil(abs(rise) / max_step - 1e-12))
            for u in range(1, n + 1):
                writer.add(i, centre + np.array([0.0, rise * u / n]), before.theta, local, contact, False)
            centre = held_centre
        elif info.kind.startswith("rotate"):
            _roll(writer, rules, i, centre, before, after, max_step)
        else:
            f = info.finger
            assert f is not None
            if info.kind == "detach":
                j = before.contacts[f]
                assert j is not None
                path = rules.detach_path(j)
            else:
                path = rules.attach_path(before, f, info.sample)
            moving = contact.copy()
            moving[f] = False
            points = _resample(path, max_step)
            for n, p in enumerate(points):
                pos = local.copy()
                pos[f] = p
                arrived = info.kind == "attach" and n == len(points) - 1
                flags = moving.copy()
                flags[f] = arrived
                writer.add(i, centre, before.theta, pos, flags, before.resting)
    v = model.obj.vertices
    return {
        "format": FORMAT,
        "finger_radius": r,
        "clearance": model.params.clearance,
        "substrate_y": 0.0,
        "max_step": float(max_step),
        "speed": float(speed),
        "lift_height": float(lift_height),
        "object": {"name": model.obj.name, "vertices": np.asarray(v, float).tolist()},
        "plan": {
            "actions": [int(a) for a in plan.actions],
            "labels": [str(decode_action(a, rules.n_samples)) for a in plan.actions],
            "step_costs": step_costs,
            "cost": float(plan.cost),
            "theta_goal": float(theta_goal),
            "n_samples": rules.n_samples,
            "w_rot": rules.w_rot,
        },
        "samples": writer.samples,
    }


def _roll(writer: _Writer, rules: LatticeRules, step: int, centre: np.ndarray, before: LatticeState,
          after: LatticeState, max_step: float) -> None:
    """Samples of a rolling from ``before.theta`` to ``after.theta``: contact fingers on their
    edges for every ``θ`` in between, parked fingers rigid with the part."""
    r = rules.model.params.finger_radius
    start, end = before.theta, after.theta
    local0 = rules.finger_positions(before)
    local1 = local0.copy()
    for f, j in enumerate(before.contacts):
        if j is not None:
            local1[f] = _contact_centre(rules, j, end - start)
    # |d(R q)/dθ| ≤ |q| + r for a contact (|dq/dθ| = r), |q| for a parked finger
    reach = float(np.linalg.norm(np.vstack([local0, local1]), axis=1).max()) + r
    n = max(1, math.ceil(abs(end - start) * reach / max_step - 1e-12))
    contact = [j is not None for j in before.contacts]
    for u in range(1, n + 1):
        theta = start + (end - start) * u / n
        pos = local0.copy()
        for f, j in enumerate(before.contacts):
            if j is not None:
                pos[f] = _contact_centre(rules, j, theta - start)
        writer.add(step, centre, theta, pos, contact, False)


#: columns of the CSV export, one row per sample (``fK*``: finger K's centre, ``cK``: in contact)
CSV_COLUMNS = ("t", "step", "x", "y", "theta", "f0x", "f0y", "f1x", "f1y", "f2x", "f2y", "c0", "c1", "c2",
               "resting")
#: the suffixes :func:`save_trajectory` writes
SUFFIXES = (".json", ".csv")


def _csv_text(trajectory: dict[str, Any]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for s in trajectory["samples"]:
        (f0x, f0y), (f1x, f1y), (f2x, f2y) = s["fingers"]
        writer.writerow([repr(float(s["t"])), int(s["step"]), *(repr(float(v)) for v in s["object"]),
                         *(repr(float(v)) for v in (f0x, f0y, f1x, f1y, f2x, f2y)),
                         *(int(bool(c)) for c in s["contact"]), int(bool(s["resting"]))])
    return out.getvalue()


def save_trajectory(trajectory: dict[str, Any], path: str | Path) -> Path:
    """Write a trajectory record and return the path: the whole record as JSON (``.json``, what
    ``micromanip verify`` reads), or its samples as CSV (``.csv``: one row per sample, columns
    :data:`CSV_COLUMNS`; world frame, µm, rad, s; the other fields are only in the JSON). The
    file is replaced atomically: a failed write leaves an older file whole.

    :raises ValueError: for another suffix.
    """
    suffix = check_suffix(path)
    data = (json.dumps(trajectory, indent=1) if suffix == ".json" else _csv_text(trajectory)).encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data))


def check_suffix(path: str | Path) -> str:
    """The suffix of a trajectory file name (lower case); ``ValueError`` naming the accepted ones
    unless :func:`save_trajectory` writes it."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ValueError(f"trajectory file {path}: suffix must be one of {list(SUFFIXES)}, got {Path(path).suffix!r}")
    return suffix
