"""``micromanip verify``: replay a ``microhand-trajectory/1`` file geometrically.

Independent of the generator: the geometry is recomputed with shapely from the file alone (the
part's vertices, each sample's pose and finger centres). Checks, each with its measured figure:

==========================  ==============================================================
check                       passes when
==========================  ==============================================================
penetration                 no free finger's disc enters the part by more than ``tol``
contact error               every finger flagged in contact is ``r`` from the outline ± ``tol``
finger overlap              finger discs overlap by at most ``tol`` (centres ``≥ 2r − tol``)
substrate                   fingers ``≥ r − tol`` above ``y = 0``, the part above ``−tol``;
                            while resting, the part's lowest point on ``y = 0`` (± ``tol``)
jumps                       no finger moves more than ``max_step`` between samples; ``t`` and
                            ``step`` never decrease
travel vs cost              each attach/detach's object-frame travel is its charged cost
                            within ``rel_travel``
goal                        the last sample is held, ``|θ − θ_goal| ≤ 1e-9`` rad
==========================  ==============================================================
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

__all__ = ["Check", "TrajectoryFormatError", "check_record", "draw_trajectory", "format_report", "load_trajectory",
           "verify_trajectory"]

FORMAT = "microhand-trajectory/1"
_TOP = ("format", "finger_radius", "clearance", "substrate_y", "max_step", "object", "plan", "samples")
_SAMPLE = ("t", "step", "object", "fingers", "contact", "resting")


class TrajectoryFormatError(ValueError):
    """A file that is not a well-formed ``microhand-trajectory/1`` record."""


@dataclass(frozen=True)
class Check:
    """One verified property: its measured ``value``, the ``limit`` it must keep, and where the
    worst case is."""

    name: str
    value: float
    limit: float
    passed: bool
    where: str = ""


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise TrajectoryFormatError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def load_trajectory(path: str | Path) -> dict[str, Any]:
    """Read and validate a trajectory file; raises :class:`TrajectoryFormatError` naming the
    missing or malformed field."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        raise TrajectoryFormatError(f"{path}: a CSV export holds the samples only; verify the JSON export "
                                    f"(micromanip plan --export FILE.json)")
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise TrajectoryFormatError(f"{path}: no such file") from exc
    except json.JSONDecodeError as exc:
        raise TrajectoryFormatError(f"{path}: not JSON ({exc})") from exc
    check_record(data)
    return data


def check_record(data: Any) -> None:
    """Raise :class:`TrajectoryFormatError` unless ``data`` has every field of the format."""
    if not isinstance(data, dict):
        raise TrajectoryFormatError(f"a trajectory is a JSON object, got {type(data).__name__}")
    missing = [k for k in _TOP if k not in data]
    if missing:
        raise TrajectoryFormatError(f"missing field(s) {missing}; a {FORMAT} record has {list(_TOP)}")
    if data["format"] != FORMAT:
        raise TrajectoryFormatError(f"format is {data['format']!r}, expected {FORMAT!r}")
    for k in ("finger_radius", "clearance", "substrate_y", "max_step"):
        _number(data[k], k)
    if data["finger_radius"] <= 0 or data["max_step"] <= 0:
        raise TrajectoryFormatError("finger_radius and max_step must be > 0")
    v = data["object"].get("vertices") if isinstance(data["object"], dict) else None
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryFormatError(f"object.vertices must be a list of [x, y], got {v!r}") from exc
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3 or not np.isfinite(arr).all():
        raise TrajectoryFormatError(f"object.vertices must be ≥ 3 finite [x, y] points, got shape {arr.shape}")
    plan = data["plan"]
    if not isinstance(plan, dict) or "actions" not in plan or "step_costs" not in plan:
        raise TrajectoryFormatError("plan must hold actions and step_costs")
    if len(plan["actions"]) != len(plan["step_costs"]):
        raise TrajectoryFormatError(f"plan.actions ({len(plan['actions'])}) and plan.step_costs "
                                    f"({len(plan['step_costs'])}) differ in length")
    samples = data["samples"]
    if not isinstance(samples, list) or not samples:
        raise TrajectoryFormatError("samples must be a non-empty list")
    for i, s in enumerate(samples):
        if not isinstance(s, dict):
            raise TrajectoryFormatError(f"samples[{i}] must be an object")
        gone = [k for k in _SAMPLE if k not in s]
        if gone:
            raise TrajectoryFormatError(f"samples[{i}] lacks {gone}; a sample has {list(_SAMPLE)}")
        if np.shape(s["fingers"]) != (3, 2) or np.shape(s["object"]) != (3,) or np.shape(s["contact"]) != (3,):
            raise TrajectoryFormatError(f"samples[{i}]: object is [x, y, θ], fingers 3 × [x, y], contact 3 bools")


def _part_at(vertices: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[:2] + vertices @ np.array([[c, -s], [s, c]]).T


def _is_attach_or_detach(action: int) -> bool:
    return action >= 4


def _sample_arrays(samples: list[dict[str, Any]]) -> tuple[np.ndarray, ...]:
    """The samples' fields as arrays: object poses ``(n, 3)``, fingers ``(n, 3, 2)``, contact
    flags ``(n, 3)``, resting ``(n,)``, step indices ``(n,)`` and times ``(n,)``."""
    return (np.array([s["object"] for s in samples], dtype=float),
            np.array([s["fingers"] for s in samples], dtype=float),
            np.array([s["contact"] for s in samples], dtype=bool),
            np.array([bool(s["resting"]) for s in samples]),
            np.array([int(s["step"]) for s in samples]),
            np.array([float(s["t"]) for s in samples]))


def verify_trajectory(data: dict[str, Any], tol: float = 1e-3, rel_travel: float = 0.01) -> list[Check]:
    """The checks of the module table on a validated record (:func:`check_record`)."""
    check_record(data)
    r = float(data["finger_radius"])
    floor = float(data["substrate_y"])
    vertices = np.asarray(data["object"]["vertices"], dtype=float)
    poses, fingers, contact, resting, steps, times = _sample_arrays(data["samples"])
    n = len(poses)
    parts = [Polygon(_part_at(vertices, p)) for p in poses]
    rings = [p.exterior for p in parts]
    # signed distance from each finger centre to the outline (negative inside the part)
    signed = np.empty((n, 3))
    for f in range(3):
        pts = shapely.points(fingers[:, f])
        d = shapely.distance(np.array(rings, dtype=object), pts)
        inside = shapely.contains(np.array(parts, dtype=object), pts)
        signed[:, f] = np.where(inside, -d, d)
    pen = np.where(contact, 0.0, np.maximum(0.0, r - signed))
    err = np.where(contact, np.abs(signed - r), 0.0)
    out = [_worst("penetration", pen, tol)]
    out.append(_worst("contact error", err, tol))
    gaps = np.stack([np.linalg.norm(fingers[:, a] - fingers[:, b], axis=1) for a, b in ((0, 1), (0, 2), (1, 2))],
                    axis=1)
    out.append(_worst("finger overlap", np.maximum(0.0, 2 * r - gaps), tol))
    low_finger = (floor + r) - fingers[:, :, 1]
    low_part = floor - np.array([p.bounds[1] for p in parts])
    rest_gap = np.where(resting, np.abs(low_part), 0.0)
    sub = np.maximum(np.maximum(low_finger.max(axis=1), low_part), rest_gap)
    out.append(_worst("substrate", np.maximum(0.0, sub)[:, None], tol))
    moves = np.linalg.norm(np.diff(fingers, axis=0), axis=2) if n > 1 else np.zeros((0, 3))
    max_step = float(data["max_step"])
    jump = moves.max() if len(moves) else 0.0
    order_ok = bool(np.all(np.diff(times) >= 0) and np.all(np.diff(steps) >= 0))
    where = f"samples {int(np.argmax(moves.max(axis=1)))}→+1" if len(moves) else ""
    out.append(Check("jumps", float(jump), max_step, bool(jump <= max_step * (1 + 1e-9) and order_ok),
                     where if order_ok else "t or step decreases"))
    out.append(_travel(data, poses, fingers, steps, rel_travel))
    goal = data["plan"].get("theta_goal")
    if goal is None:
        out.append(Check("goal", math.nan, 1e-9, False, "plan.theta_goal missing"))
    else:
        miss = abs(poses[-1, 2] - float(goal))
        held = not resting[-1] and contact[-1].sum() >= 2
        out.append(Check("goal", miss, 1e-9, bool(miss <= 1e-9 and held),
                         f"final θ = {math.degrees(poses[-1, 2]):.6f}°, goal {math.degrees(float(goal)):.6f}°"
                         + ("" if held else ", not held")))
    return out


def _worst(name: str, values: np.ndarray, limit: float) -> Check:
    worst = float(values.max()) if values.size else 0.0
    where = ""
    if values.size and worst > 0:
        i, f = np.unravel_index(int(np.argmax(values)), values.shape)
        where = f"sample {i}" + (f", finger {f}" if values.shape[1] == 3 else "")
    return Check(name, worst, limit, worst <= limit, where)


def _travel(data: dict[str, Any], poses: np.ndarray, fingers: np.ndarray, steps: np.ndarray,
            rel: float) -> Check:
    """Largest relative gap between each attach/detach's travel (object frame, the finger
    that moves) and its charged cost."""
    actions = [int(a) for a in data["plan"]["actions"]]
    costs = [float(c) for c in data["plan"]["step_costs"]]
    local = np.empty_like(fingers)
    for i, p in enumerate(poses):
        c, s = math.cos(p[2]), math.sin(p[2])
        local[i] = (fingers[i] - p[:2]) @ np.array([[c, -s], [s, c]])
    worst, where, count = 0.0, "", 0
    for step, (action, cost) in enumerate(zip(actions, costs, strict=True)):
        if not _is_attach_or_detach(action):
            continue
        idx = np.flatnonzero(steps == step)
        if not len(idx):
            return Check("travel vs cost", math.inf, rel, False, f"step {step} has no samples")
        seg = local[max(idx[0] - 1, 0): idx[-1] + 1]
        travel = np.linalg.norm(np.diff(seg, axis=0), axis=2).sum(axis=0).max()
        gap = abs(travel - cost) / max(cost, 1e-12)
        count += 1
        if gap > worst or not where:
            worst, where = gap, f"step {step}: travel {travel:.4f} µm, cost {cost:.4f} µm"
    return Check("travel vs cost", worst, rel, worst <= rel, where + f" ({count} attaches/detaches)")


def format_report(checks: list[Check]) -> list[str]:
    """A table of the checks: name, value, limit, verdict, worst case."""
    units = {"travel vs cost": "(relative)", "goal": "rad"}
    lines = [f"{'check':<16} {'worst':>12} {'limit':>10} {'unit':<10} {'':4}  where", "-" * 78]
    for c in checks:
        lines.append(f"{c.name:<16} {c.value:>12.3e} {c.limit:>10.3g} {units.get(c.name, 'µm'):<10} "
                     f"{'ok' if c.passed else 'FAIL':4}  {c.where}")
    verdict = "all checks pass" if all(c.passed for c in checks) else "FAILED: " + ", ".join(
        c.name for c in checks if not c.passed)
    lines.append(verdict)
    return lines


def draw_trajectory(data: dict[str, Any], path: str | Path, every: int | None = None) -> Path:
    """Draw a trajectory record in the world frame and save it (PNG by the suffix): the
    substrate ``y = 0``, the part's outline at the start of each step, the final outline filled,
    each finger's centre trace in its colour (solid in contact, thin while moving free).

    :param every: also outline the part every ``every`` samples (default: only at step starts).
    """
    check_record(data)
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError("figures need matplotlib: pip install 'microhand[plot]'") from None
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as PolygonPatch

    colours = ("tab:red", "tab:green", "tab:blue")
    r = float(data["finger_radius"])
    vertices = np.asarray(data["object"]["vertices"], dtype=float)
    poses, fingers, contact, _, steps, _ = _sample_arrays(data["samples"])
    fig = Figure(figsize=(7.0, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    starts = sorted({int(np.flatnonzero(steps == k)[0]) for k in np.unique(steps)})
    if every:
        starts = sorted(set(starts) | set(range(0, len(poses), every)))
    for i in starts:
        ax.add_patch(PolygonPatch(_part_at(vertices, poses[i]), fill=False, ec="0.6", lw=0.6))
    ax.add_patch(PolygonPatch(_part_at(vertices, poses[-1]), fc="0.85", ec="k", lw=1.0))
    for f in range(3):
        xy = fingers[:, f]
        free = np.where(contact[:, f], np.nan, 1.0)[:, None]
        held = np.where(contact[:, f], 1.0, np.nan)[:, None]
        ax.plot(*(xy * free).T, color=colours[f], lw=0.9, label=f"finger {f} (free)")
        ax.plot(*(xy * held).T, color=colours[f], lw=2.2, alpha=0.6, label=f"finger {f} (in contact)")
        ax.add_patch(Circle(xy[-1], r, fc=colours[f] if contact[-1, f] else "white", ec=colours[f], alpha=0.8))
    lo = min(fingers[:, :, 0].min(), poses[:, 0].min()) - 2 * r
    hi = max(fingers[:, :, 0].max(), poses[:, 0].max()) + 2 * r
    top = max(fingers[:, :, 1].max(), poses[:, 1].max()) + 2 * r
    floor = float(data["substrate_y"])
    ax.axhspan(floor - 0.08 * (top - floor), floor, color="#e9dcc9")
    ax.axhline(floor, color="saddlebrown", lw=2)
    ax.set_xlim(lo, hi)
    ax.set_ylim(floor - 0.08 * (top - floor), top)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm), substrate y = 0")
    goal = data["plan"].get("theta_goal")
    name = data["object"].get("name", "part")
    ax.set_title(f"{name}: {len(poses)} samples, {len(data['plan']['actions'])} actions"
                 + (f", θ_goal = {math.degrees(goal):.1f}°" if goal is not None else ""), fontsize=10)
    ax.legend(fontsize=7, loc="upper right", ncol=3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
