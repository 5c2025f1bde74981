"""Exported trajectories (``microhand-trajectory/1``) and their independent verifier."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from micromanip_env import PlanarObject
from planner import StableRotationPlanner
from planner.trajectory import FORMAT, save_trajectory
from planner.verify import TrajectoryFormatError, check_record, load_trajectory, verify_trajectory

from strategies import random_planar_object, small_model

#: (object, samples): small lattices, quick to plan
SMALL = [("b", 20), ("square120", 16), ("a", 24), ("c", 28)]
#: concave parts no planner was tuned for: a hook opening low and a T
HOOK = [(0, 0), (300, 0), (300, 70), (100, 70), (100, 180), (300, 180), (300, 250), (0, 250)]
TEE = [(100, 0), (200, 0), (200, 200), (300, 200), (300, 280), (0, 280), (0, 200), (100, 200)]
#: the checks that hold whatever the attach paths: with ``detours=False`` an attach's path may
#: pass another finger, so the finger-overlap check holds only with the default rules
GEOMETRIC = ("penetration", "contact error", "substrate", "jumps", "travel vs cost", "goal")


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def _models():
    rng = np.random.default_rng(20261215)
    out = [small_model(name, l) for name, l in SMALL]
    out += [small_model(PlanarObject.from_vertices(HOOK, name="hook"), 30),
            small_model(PlanarObject.from_vertices(TEE, name="tee"), 32)]
    out += [small_model(random_planar_object(rng), int(rng.integers(16, 24))) for _ in range(3)]
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Trajectories of plans on every small model at two goals (one needing gaits), written to
    disk and read back."""
    folder = tmp_path_factory.mktemp("traj")
    out = []
    for model in _models():
        planner = StableRotationPlanner(model)
        for degrees in (150.0, -400.0):
            plan = planner.plan(math.radians(degrees))
            if not plan.found:
                continue
            path = save_trajectory(plan.trajectory(max_step=2.0, speed=50.0),
                                   folder / f"{model.obj.name}_{degrees:g}.json")
            out.append((model, plan, load_trajectory(path)))
    return out


def test_exported_plans_pass_the_verifier(exported):
    """Every check holds, the finger overlap included: no finger comes within ``2r`` of
    another beyond ``1e-3`` µm (the attach paths keep ``2r`` from the other fingers)."""
    names = set()
    for model, _, data in exported:
        checks = {c.name: c for c in verify_trajectory(data)}
        assert set(checks) == {*GEOMETRIC, "finger overlap"}
        for check in checks.values():
            assert check.passed, (model.obj.name, check)
        assert checks["contact error"].value <= 1e-6
        assert checks["penetration"].value <= 1e-9
        assert checks["travel vs cost"].value <= 1e-9  # the samples follow the charged path exactly
        names.add(model.obj.name)
    assert len(exported) >= 12
    assert {"a", "b", "c", "square120", "hook", "tee"} <= names


def test_trajectory_fields_and_world_frame(exported):
    model, plan, data = exported[0]
    assert data["format"] == FORMAT
    assert data["substrate_y"] == 0.0
    assert data["finger_radius"] == model.params.finger_radius
    assert data["plan"]["actions"] == plan.actions
    assert math.isclose(sum(data["plan"]["step_costs"]), plan.cost, rel_tol=1e-12)
    np.testing.assert_allclose(data["object"]["vertices"], model.obj.vertices)
    first, last = data["samples"][0], data["samples"][-1]
    assert first["resting"] and first["object"][2] == 0.0
    lowest = (np.asarray(data["object"]["vertices"])[:, 1] + first["object"][1]).min()
    assert lowest == pytest.approx(0.0, abs=1e-9)  # the resting part sits on y = 0
    assert last["object"][2] == pytest.approx(plan.thetas[-1], abs=1e-12)
    steps = [s["step"] for s in data["samples"]]
    assert steps == sorted(steps) and set(steps[1:]) == set(range(len(plan.actions)))
    times = np.array([s["t"] for s in data["samples"]])
    assert np.all(np.diff(times) > 0)
    moves = np.diff(np.array([s["fingers"] for s in data["samples"]]), axis=0)
    top = np.linalg.norm(moves, axis=2).max(axis=1)
    np.testing.assert_allclose(np.diff(times), top / 50.0, rtol=1e-9)  # the time law at 50 µm/s


def test_rolling_keeps_contacts_on_the_contour_between_lattice_points(exported):
    """Mid-step samples of rolling (not on lattice orientations) are checked too."""
    rolled = 0
    for model, _, data in exported:
        dtheta = model.dtheta
        for s in data["samples"]:
            k = s["object"][2] / dtheta
            if not s["resting"] and abs(k - round(k)) > 0.1 and sum(s["contact"]) >= 2:
                rolled += 1
        assert verify_trajectory(data)[1].passed
    assert rolled > 100


def _tampered(data, change):
    bad = copy.deepcopy(data)
    change(bad)
    return {c.name: c for c in verify_trajectory(bad)}


def test_verifier_catches_violations(exported):
    _, _, data = next(e for e in exported if any(a >= 7 for a in e[1].actions[3:]))
    n = len(data["samples"])

    def into_part(d):
        s = d["samples"][n // 2]
        s["fingers"][next(i for i, c in enumerate(s["contact"]) if not c)] = s["object"][:2]

    assert not _tampered(data, into_part)["penetration"].passed

    def off_contour(d):
        s = d["samples"][n - 1]
        f = s["contact"].index(True)
        s["fingers"][f][0] += 0.01

    checks = _tampered(data, off_contour)
    assert not checks["contact error"].passed and checks["contact error"].value == pytest.approx(0.01, rel=0.1)

    def overlap(d):
        s = d["samples"][n - 1]
        s["fingers"][1] = [s["fingers"][0][0] + 10.0, s["fingers"][0][1]]

    assert not _tampered(data, overlap)["finger overlap"].passed

    def below(d):
        for s in d["samples"]:
            s["object"][1] -= 5.0
            s["fingers"] = [[x, y - 5.0] for x, y in s["fingers"]]

    assert not _tampered(data, below)["substrate"].passed

    def skip(d):
        del d["samples"][n // 2: n // 2 + 5]

    assert not _tampered(data, skip)["jumps"].passed

    def cheaper(d):
        i = next(i for i, a in enumerate(d["plan"]["actions"]) if a >= 4)
        d["plan"]["step_costs"][i] *= 0.9

    checks = _tampered(data, cheaper)
    assert not checks["travel vs cost"].passed
    assert checks["travel vs cost"].value == pytest.approx(1 / 0.9 - 1, rel=1e-3)

    def elsewhere(d):
        d["plan"]["theta_goal"] += 1e-6

    assert not _tampered(data, elsewhere)["goal"].passed
    assert all(c.passed for name, c in _tampered(data, lambda d: None).items() if name in GEOMETRIC)


def test_malformed_files_are_rejected_with_the_field(exported, tmp_path):
    _, _, data = exported[0]
    for field, match in (("samples", "samples"), ("finger_radius", "finger_radius"), ("plan", "plan")):
        bad = copy.deepcopy(data)
        del bad[field]
        with pytest.raises(TrajectoryFormatError, match=match):
            check_record(bad)
    bad = copy.deepcopy(data)
    bad["format"] = "microhand-trajectory/0"
    with pytest.raises(TrajectoryFormatError, match="microhand-trajectory/1"):
        check_record(bad)
    bad = copy.deepcopy(data)
    del bad["samples"][3]["fingers"]
    with pytest.raises(TrajectoryFormatError, match=r"samples\[3\].*fingers"):
        check_record(bad)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(TrajectoryFormatError, match="not JSON"):
        load_trajectory(broken)
    with pytest.raises(TrajectoryFormatError, match="no such file"):
        load_trajectory(tmp_path / "missing.json")


def test_trajectory_rejects_bad_parameters(exported):
    _, plan, _ = exported[0]
    for kwargs, name in (({"max_step": 0.0}, "max_step"), ({"speed": -1.0}, "speed"),
                         ({"max_step": math.nan}, "max_step"), ({"lift_height": -5.0}, "lift_height")):
        with pytest.raises(ValueError, match=name):
            plan.trajectory(**kwargs)


def test_part_only_plans_pass_the_geometric_checks(tmp_path):
    """With the part-only attach paths (``detours=False``) every check but the finger overlap
    holds; that one is reported with its depth (a path may pass another finger)."""
    count = 0
    for model in _models():
        planner = StableRotationPlanner(model, detours=False)
        for degrees in (150.0, -400.0):
            plan = planner.plan(math.radians(degrees))
            if not plan.found:
                continue
            data = load_trajectory(save_trajectory(plan.trajectory(max_step=2.0, speed=50.0),
                                                   tmp_path / f"{model.obj.name}_{degrees:g}.json"))
            checks = {c.name: c for c in verify_trajectory(data)}
            for name in GEOMETRIC:
                assert checks[name].passed, (model.obj.name, degrees, checks[name])
            overlap = checks["finger overlap"]
            assert overlap.value >= 0.0 and overlap.passed == (overlap.value <= 1e-3)
            count += 1
    assert count >= 12


def test_plan_export_and_verify_commands(tmp_path):
    from agents.cli import main

    out = tmp_path / "b.json"
    assert main(["plan", "--object", "b", "--samples", "20", "--rotate", "120", "--export", str(out),
                 "--max-step", "3"]) == 0
    data = json.loads(out.read_text())
    assert data["max_step"] == 3.0
    code = main(["verify", str(out)])
    checks = {c.name: c.passed for c in verify_trajectory(data)}
    assert code == (0 if all(checks.values()) else 1)
    data["samples"][-1]["fingers"][0] = data["samples"][-1]["object"][:2]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["verify", str(bad)]) == 1
    bad.write_text(json.dumps({"format": FORMAT}))
    assert main(["verify", str(bad)]) == 2
    assert code == 0  # every check, the finger overlap included
    part_only = tmp_path / "b_part_only.json"
    assert main(["plan", "--object", "b", "--samples", "20", "--rotate", "120", "--no-detours", "--export",
                 str(part_only)]) == 0
    checks = {c.name: c.passed for c in verify_trajectory(json.loads(part_only.read_text()))}
    assert all(checks[name] for name in GEOMETRIC)


def test_csv_export_holds_every_sample_and_writes_atomically(exported, tmp_path, monkeypatch):
    import csv

    from planner.trajectory import CSV_COLUMNS

    _, _, data = exported[1]
    path = save_trajectory(data, tmp_path / "plan.csv")
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == len(data["samples"]) + 1
    for row, sample in zip(rows[1:], data["samples"], strict=True):
        values = dict(zip(CSV_COLUMNS, row, strict=True))
        assert float(values["t"]) == sample["t"] and int(values["step"]) == sample["step"]
        assert [float(values[k]) for k in ("x", "y", "theta")] == sample["object"]
        assert [[float(values[f"f{k}x"]), float(values[f"f{k}y"])] for k in range(3)] == sample["fingers"]
        assert [values[f"c{k}"] == "1" for k in range(3)] == sample["contact"]
        assert (values["resting"] == "1") == sample["resting"]
    # a failed write leaves the older file whole, for either format
    before = path.read_bytes()
    broken = copy.deepcopy(data)
    del broken["samples"][-1]["fingers"]
    with pytest.raises(KeyError):
        save_trajectory(broken, path)
    assert path.read_bytes() == before
    good = save_trajectory(data, tmp_path / "plan.json")
    before = good.read_bytes()
    broken["finger_radius"] = object()
    with pytest.raises(TypeError):
        save_trajectory(broken, good)
    assert good.read_bytes() == before
    # a write that fails on the disk (here: the final rename) leaves it whole and no temporary
    import micromanip_env.files as files

    def refuse(*_args):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", refuse)
    with pytest.raises(OSError, match="disk full"):
        save_trajectory(data, good)
    monkeypatch.undo()
    assert good.read_bytes() == before
    assert oct(good.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv", "plan.json"]  # no temporary left
    with pytest.raises(ValueError, match=r"suffix must be one of \['.json', '.csv'\]"):
        save_trajectory(data, tmp_path / "plan.txt")
    with pytest.raises(TrajectoryFormatError, match="CSV export holds the samples only"):
        load_trajectory(path)


def test_storyboard_draws_each_attach_and_detach_path(exported):
    from planner.storyboard import build_storyboard

    _, plan, data = next(e for e in exported if sum(a >= 4 for a in e[1].actions) >= 3)
    fig = build_storyboard(plan.rules, plan)
    lines = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == "finger-path"]
    moves = [(a, c) for a, c in zip(plan.actions, data["plan"]["step_costs"], strict=True) if a >= 4]
    assert len(lines) == len(moves)
    for line, (_, cost) in zip(lines, moves, strict=True):
        xy = np.column_stack(line.get_data())
        assert np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() == pytest.approx(cost, rel=1e-9)


def test_frames_follow_the_finger_along_its_path(headless):
    import gymnasium as gym

    import micromanip_env  # noqa: F401
    from planner.animation import plan_frames

    env = gym.make("MicroHand-v0", object="b", n_samples=20)
    env.reset(seed=0)
    u = env.unwrapped
    plan = StableRotationPlanner(u.rules.model).plan(u.theta_goal)
    moves = sum(a >= 4 for a in plan.actions)
    frames, _ = plan_frames(env, plan.actions, size=120, path_frames=4)
    env.reset(seed=0)
    plain, _ = plan_frames(env, plan.actions, size=120, path_frames=0)
    assert moves >= 2 and len(frames) == len(plain) + 3 * moves
    env.close()
