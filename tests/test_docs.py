"""The README's and the part-file guide's code blocks run as written.

Each document is run in a fresh folder, block after block, as a reader would copy them:
- a ``python`` block runs in a fresh interpreter; when the text after it says ``prints`` and a
  ``text`` block follows, the output must be that text exactly;
- a ``bash`` block's commands run (``pip install`` steps are checked against ``pyproject.toml``
  instead of run, and the test command against ``.ci/run``: it is this very run);
- a ``yaml`` block whose first line is ``# NAME.yaml …`` is written to ``NAME.yaml`` first, a
  ``json`` block must parse.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

from repo_paths import REPO

DOCS = ("README.md", "docs/objects.md")
_BLOCK = re.compile(r"^```(\w*)\n(.*?)^```\n(?:\nprints\n\n```text\n(.*?)^```\n)?", re.S | re.M)
TEST_COMMAND = 'pip install -e ".[test]" && python -m pytest -n 2'


def blocks(doc: str) -> list[tuple[str, str, str | None]]:
    """``(language, code, expected output or None)`` of every fenced block of ``doc``, in order
    (a ``text`` block that shows a ``python`` block's output is not listed on its own)."""
    return [(m.group(1), m.group(2), m.group(3)) for m in _BLOCK.finditer((REPO / doc).read_text())]


def _extras() -> set[str]:
    return set(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def _run_bash(code: str, cwd: Path) -> int:
    """Run the commands of a ``bash`` block; returns how many ran."""
    ran = 0
    for line in code.splitlines():
        line = line.split(" #")[0].strip()
        if not line or line.startswith("#"):
            continue
        if line == TEST_COMMAND:
            ci = (REPO / ".ci" / "run").read_text()
            assert f"cmd='{TEST_COMMAND}'" in ci, ".ci/run must run the README's test command verbatim"
            continue
        for step in (s.strip() for s in line.split("&&")):
            words = shlex.split(step)
            if words[:2] == ["pip", "install"]:
                spec = words[-1]
                named = set(re.findall(r"\[([^\]]*)\]", spec)[0].split(",")) if "[" in spec else set()
                assert named <= _extras(), f"{step!r} names extras that pyproject.toml lacks"
                continue
            assert words[0] == "micromanip", f"unexpected command {step!r} in a documentation block"
            out = subprocess.run([sys.executable, "-m", "agents.cli", *words[1:]], cwd=cwd, env=_env(),
                                 capture_output=True, text=True, timeout=600)
            assert out.returncode == 0, f"{step!r} failed:\n{out.stdout}\n{out.stderr}"
            ran += 1
    return ran


@pytest.mark.parametrize("doc", DOCS)
def test_code_blocks_run_as_written(doc, tmp_path):
    found = blocks(doc)
    counts = {"python": 0, "checked output": 0, "bash": 0, "yaml": 0, "json": 0}
    for language, code, expected in found:
        if language == "python":
            out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(),
                                 capture_output=True, text=True, timeout=600)
            assert out.returncode == 0, f"a python block of {doc} failed:\n{code}\n{out.stderr}"
            counts["python"] += 1
            if expected is not None:
                assert out.stdout == expected, f"a python block of {doc} printed\n{out.stdout}\nnot\n{expected}"
                counts["checked output"] += 1
        elif language == "bash":
            counts["bash"] += _run_bash(code, tmp_path)
        elif language == "yaml":
            name = re.match(r"# (\S+\.ya?ml)", code)
            if name:
                (tmp_path / name.group(1)).write_text(code)
            assert yaml.safe_load(code) is not None
            counts["yaml"] += 1
        elif language == "json":
            json.loads(code)
            counts["json"] += 1
        else:
            pytest.fail(f"{doc}: a block of language {language!r} that this test does not run")
    if doc == "README.md":
        assert counts["python"] == 3 and counts["checked output"] == 3
        assert counts["bash"] >= 2  # the main job and `micromanip objects`
        assert (tmp_path / "plan.png").is_file()  # the main job's storyboard
    else:
        assert counts["python"] == 2 and counts["checked output"] == 2 and counts["bash"] == 2
        assert counts["yaml"] == 1 and counts["json"] == 1
        assert (tmp_path / "tee.png").is_file() and (tmp_path / "plate.dxf").is_file()


def test_readme_opens_with_the_two_setup_commands():
    found = [code for language, code, _ in blocks("README.md") if language == "bash"]
    assert found[0].startswith('pip install -e ".[plot]" && micromanip plan ')
    assert found[1].strip() == TEST_COMMAND


def test_readme_is_short_and_links_resolve():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\(([^)#]+)\)", text)
    local = [link for link in links if not link.startswith("http")]
    assert local, "the README links its documentation"
    for link in local:
        assert (REPO / link).exists(), f"README links {link}, which does not exist"
