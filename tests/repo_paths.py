"""Folders of the repository that tests read."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the shipped agent hyper-parameter files (``configs/agents``)
AGENT_CONFIGS = REPO / "configs" / "agents"
