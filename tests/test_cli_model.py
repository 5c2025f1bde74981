"""The model commands: grasp-map and bench model."""

from __future__ import annotations

import json

import pytest

from agents.cli import build_parser, main


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "grasp-map" in out and "bench" in out


def test_grasp_map_writes_a_png(tmp_path, capsys):
    out = tmp_path / "map.png"
    assert main(["grasp-map", "--object", "b", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "stable 2-finger grasps: 606 of 1709" in capsys.readouterr().out


def test_grasp_map_rejects_unknown_objects(capsys):
    assert main(["grasp-map", "--object", "zzz"]) == 2
    assert "unknown object 'zzz'" in capsys.readouterr().err


def test_bench_model_prints_table(tmp_path, capsys):
    report = tmp_path / "bench.json"
    assert main(["bench", "model", "--objects", "square120", "--grasps", "300", "--no-cold", "--detours", "20",
                 "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "| square120 | 48 |" in out and "kernel µs/grasp |" in out
    rows = json.loads(report.read_text())["rows"]
    assert len(rows) == 1 and rows[0]["kernel_us"] > 0
    assert rows[0]["detours"] > 0 and rows[0]["detour_held_us"] > 0  # blocked held attaches were timed
    assert "detour µs held / resting |" in out
    assert "reference_us" not in rows[0]  # the library times itself only (the twin is in the tests)


def test_bench_model_rejects_impossible_counts(capsys):
    assert main(["bench", "model", "--objects", "square120", "--no-cold", "--detours", "-1"]) == 2
    assert "--detours must be an integer ≥ 0, got -1" in capsys.readouterr().err
    assert main(["bench", "model", "--objects", "square120", "--no-cold", "--grasps", "1"]) == 2
    assert "--grasps must be an integer ≥ 2, got 1" in capsys.readouterr().err


def test_parser_rejects_unknown_bench_object():
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "model", "--objects", "q"])
