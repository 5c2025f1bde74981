"""What a new user meets first: goals out of range, parts in the wrong units, flag names that
match across commands, parts given as objects, and statistics that never read None or nan."""

from __future__ import annotations

import math
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest

import micromanip_env  # noqa: F401  (registers the environments)
from agents.cli import build_parser, main
from micromanip_env import HandModel, HandParams, PlanarObject
from micromanip_env.geometry import MAX_AUTO_SAMPLES, SampleCountWarning
from micromanip_env.hand import PartScaleWarning
from micromanip_env.lattice import GOAL_LIMIT, check_goal
from planner.warmup import search_summary

SQUARE = [[0, 0], [200, 0], [200, 150], [0, 150]]


# -- goals ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ["1e9", "-1e9", "3600.5", "-1e4"])
def test_plan_rejects_goals_beyond_the_bound_at_once(value, capsys):
    assert main(["plan", "--rotate", value]) == 2  # argparse takes "-1e9" as a value, not an option
    err = capsys.readouterr().err
    assert "--rotate" in err and "±3600°" in err and "ten turns" in err


def test_plan_accepts_negative_numbers_in_every_spelling():
    parser = build_parser()
    for text, value in (("-90", -90.0), ("-1e2", -100.0), ("-.5", -0.5), ("-2.5E1", -25.0)):
        assert parser.parse_args(["plan", "--rotate", text]).rotate == value


def test_plan_calls_nan_nan(capsys):
    assert main(["plan", "--rotate", "nan"]) == 2
    assert "--rotate is NaN" in capsys.readouterr().err


def test_check_goal_names_the_problem():
    assert check_goal(GOAL_LIMIT) == GOAL_LIMIT and check_goal(-3) == -3.0
    with pytest.raises(ValueError, match="theta_goal is NaN"):
        check_goal(math.nan)
    with pytest.raises(ValueError, match="theta_goal = -inf is not finite"):
        check_goal(-math.inf)
    with pytest.raises(ValueError, match=r"out of range; accepted: .* ten turns"):
        check_goal(np.nextafter(GOAL_LIMIT, math.inf))
    with pytest.raises(TypeError, match="real number"):
        check_goal("1.0")
    with pytest.raises(TypeError, match="real number"):
        check_goal(True)


def test_env_reset_goal_errors_say_what_is_wrong():
    env = gym.make("MicroHand-v0", object="b")
    with pytest.raises(ValueError, match="theta_goal is NaN"):
        env.reset(options={"theta_goal": math.nan})
    with pytest.raises(ValueError, match=r"outside this env's goal bound ±3\.14159 rad.*goal_range=\(-4, 4\)"):
        env.reset(options={"theta_goal": 4.0})
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"theta_goal": 1e9})
    wide = gym.make("MicroHand-v0", object="b", goal_range=(-4.0, 4.0))
    assert wide.reset(options={"theta_goal": 4.0})[0]["desired_goal"] is not None


def test_goal_range_beyond_ten_turns_is_rejected():
    with pytest.raises(ValueError, match=r"goal_range .* beyond ±62\.8319 rad"):
        gym.make("MicroHand-v0", goal_range=(-100.0, 1.0))


# -- units ---------------------------------------------------------------------------------------
def test_tiny_and_huge_parts_warn_with_the_units():
    tiny = PlanarObject.from_vertices([[0, 0], [1, 0], [1, 1], [0, 1]], name="tiny")
    with pytest.warns(PartScaleWarning, match=r"'tiny' is 1 µm across.*smaller than the 2–50 r \(70–1750 µm\)"):
        HandModel(tiny, n_samples=16, progress=False)
    with pytest.warns(SampleCountWarning, match=rf"would get 1143 samples.*capped at {MAX_AUTO_SAMPLES}"):
        huge = PlanarObject.from_vertices([[0, 0], [4000, 0], [4000, 4000], [0, 4000]], name="huge")
    assert huge.default_samples == MAX_AUTO_SAMPLES
    with pytest.warns(PartScaleWarning, match="larger than"):
        HandModel(huge, HandParams(), n_samples=16, progress=False)


def test_parts_of_the_right_size_draw_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ("square120", "a", "b", "c"):
            HandModel(name, progress=False)
        explicit = PlanarObject.from_vertices([[0, 0], [4000, 0], [4000, 4000], [0, 4000]], default_samples=64)
    assert explicit.default_samples == 64  # an explicit count is never capped


def test_cli_warnings_are_one_line(tmp_path, capsys):
    part = tmp_path / "tiny.yaml"
    part.write_text("vertices: [[0, 0], [1, 0], [1, 1], [0, 1]]\n")
    assert main(["plan", "--object", str(part), "--rotate", "90"]) == 1
    captured = capsys.readouterr()
    warning = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warning) == 1 and warning[0].startswith("micromanip: warning: part 'tiny' is 1 µm across")
    assert "no plan" in captured.out
    assert "None" not in captured.out and "nan" not in captured.out
    assert "search: none run" in captured.out


def test_search_summary_prints_only_what_the_query_produced():
    assert search_summary({}) == "search: none run (the query was answered without a search)"
    unset = {"expansions": None, "nodes": None, "seconds": math.nan}  # what a query without a search reports
    assert search_summary(unset).startswith("search: none run")
    line = search_summary({"expansions": 3, "nodes": 1234, "edges": 5, "seconds": 0.00031})
    assert line == "search: 3 expansions, 1234 nodes, 5 edges, 0.31 ms (query)"


# -- interfaces ----------------------------------------------------------------------------------
def _flags(command: str) -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return {opt for action in sub._actions if action.help != "==SUPPRESS==" for opt in action.option_strings}


@pytest.mark.parametrize("command", ["plan", "grasp-map", "render", "demos"])
def test_one_flag_name_for_the_sample_count(command):
    flags = _flags(command)
    assert "--samples" in flags and "--n-samples" not in flags
    assert build_parser().parse_args([command, "--samples", "40"] + (["--rotate", "1"] if command == "plan"
                                                                         else [])).samples == 40


@pytest.mark.parametrize("command", ["plan", "grasp-map", "render"])
def test_model_commands_take_the_config_and_hand_parameters(command):
    from micromanip_env.commands import _HAND_UNITS

    flags = _flags(command)
    assert {"--config", "--object", "--finger-radius", "--mu", "--pull-off", "--hold-wrench"} <= flags
    assert set(_HAND_UNITS) == set(HandParams.field_names())  # every hand parameter has its unit
    assert {f"--{name.replace('_', '-')}" for name in HandParams.field_names()} <= flags


def test_plan_reads_hand_parameters_and_config(tmp_path, capsys):
    config = tmp_path / "hand.yaml"
    config.write_text("object: square120\nn_samples: 28\nmu: 0.5\n")
    assert main(["plan", "--config", str(config), "--rotate", "45"]) == 0
    out = capsys.readouterr().out
    assert "object square120 (l = 28)" in out
    assert main(["plan", "--config", str(config), "--object", "b", "--samples", "36", "--finger-radius", "30",
                 "--rotate", "45"]) in (0, 1)
    assert "object b (l = 36)" in capsys.readouterr().out
    assert main(["plan", "--mu", "-1", "--rotate", "45"]) == 2
    assert "mu must be ≥ 0, got -1.0" in capsys.readouterr().err


def test_the_flags_reach_the_model():
    from micromanip_env.commands import model_config

    args = build_parser().parse_args(["plan", "--rotate", "1", "--object", "a", "--samples", "50", "--mu", "0.4",
                                      "--finger-radius", "30"])
    config = model_config(args)
    assert (config.object, config.n_samples, config.mu, config.finger_radius) == ("a", 50, 0.4, 30.0)
    assert config.hand_params() == HandParams(finger_radius=30.0, mu=0.4)


def test_objects_lists_the_builtins_with_sizes(capsys, tmp_path):
    assert main(["objects"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if re.match(r"\| (square120|a|b|c) \|", line)]
    assert len(rows) == 4
    assert "| b | 5 | 300 × 280 | 997.0 | 186.5 | 72 | 13.85 | 22.67 |" in out
    part = tmp_path / "plate.json"
    part.write_text('{"name": "plate", "vertices": [[0, 0], [300, 0], [300, 200], [0, 200]]}')
    assert main(["objects", str(part)]) == 0
    assert "| 300 × 200 | 1000.0 |" in capsys.readouterr().out


def test_gym_make_accepts_a_planar_object_and_a_vertex_list():
    part = PlanarObject.from_vertices(SQUARE, name="plate")
    by_object = gym.make("MicroHand-v0", object=part)
    by_list = gym.make("MicroHand-v0", object=SQUARE)
    assert by_object.unwrapped.config.object_name == "plate" and by_list.unwrapped.config.object_name == "custom"
    for env in (by_object, by_list):
        _, info = env.reset(seed=1)
        assert env.unwrapped.model.obj.vertices.shape == (4, 2)
        assert env.action_space.n == 7 + 3 * env.unwrapped.model.n_samples
        assert info["action_mask"].any()
    np.testing.assert_allclose(by_object.unwrapped.model.obj.vertices, by_list.unwrapped.model.obj.vertices)
    assert by_object.unwrapped.config.as_dict()["object"] == {"name": "plate", "vertices": part.vertices.tolist()}
    batched = gym.make_vec("MicroHand-v0", num_envs=3, vectorization_mode="vector_entry_point", object=part)
    assert batched.reset(seed=1)[0]["observation"].shape[0] == 3 and batched.single_action_space.n == 7 + 3 * 50
    with pytest.raises(ValueError, match="self-intersects"):
        gym.make("MicroHand-v0", object=[[0, 0], [1, 1], [0, 1], [1, 0]])
    with pytest.raises(TypeError, match="a PlanarObject or a vertex list"):
        gym.make("MicroHand-v0", object=5)
    with pytest.raises(ValueError, match="unknown object 'zzz'"):
        gym.make("MicroHand-v0", object="zzz")


def test_a_figure_command_writes_only_the_documented_cache_in_a_fresh_home(tmp_path):
    import os
    import subprocess
    import sys

    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("MPLCONFIGDIR", "XDG_CACHE_HOME", "XDG_CONFIG_HOME",
                                                             "MICROMANIP_CACHE")}
    env |= {"HOME": str(home), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-m", "agents.cli", "plan", "--object", "square120", "--samples", "24",
                          "--rotate", "90", "--out", str(tmp_path / "plan.png")],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "plan.png").is_file()
    written = sorted(str(p.relative_to(home)) for p in home.rglob("*"))
    assert written[:2] == [".cache", ".cache/micromanip"], written
    assert all(p.startswith(".cache/micromanip") for p in written[1:]), written
    assert any(p.startswith(".cache/micromanip/matplotlib") for p in written), "matplotlib's cache moved there"
