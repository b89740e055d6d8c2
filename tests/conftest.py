"""Shared fixtures: a small valid scenario as a dict, and a writer for scenario files."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml


def shared_data(name: str) -> Path | None:
    """``shared/data/<name>`` beside the repository or any directory above it (worktrees nest);
    None where it is not present (the tests that need it skip)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared" / "data" / name).is_dir():
            return parent / "shared" / "data" / name
    return None


BASE_SCENARIO = {
    "name": "box-room",
    "description": "a 10 m x 8 m room with one partition",
    "building": {
        "walls": [
            {"start": [0, 0], "end": [10, 0]},
            {"start": [10, 0], "end": [10, 8]},
            {"start": [10, 8], "end": [0, 8]},
            {"start": [0, 8], "end": [0, 0]},
            {"start": [5, 5], "end": [5, 8], "thickness_m": 0.1},
        ],
        "obstacles": [{"name": "rack", "center": [8, 2], "size": [1, 2], "height_m": 2.0}],
    },
    "anchors": [
        {"id": 1, "x": 0.5, "y": 0.5, "z": 2.5},
        {"id": 2, "x": 9.5, "y": 0.5, "z": 2.5},
        {"id": 3, "x": 9.5, "y": 7.5, "z": 2.5},
        {"id": 4, "x": 0.5, "y": 7.5, "z": 2.5},
    ],
    "vehicle": {"start": {"x": 2.0, "y": 2.0, "yaw_deg": 0.0}},
    "route": {"commands": ["move 1.0 0 3", "spin 90", "move 0.5 0 2", "stop 1"]},
}


@pytest.fixture
def scenario_dict() -> dict:
    return copy.deepcopy(BASE_SCENARIO)


@pytest.fixture
def write_scenario(tmp_path: Path):
    def _write(data: dict | str, name: str = "scn.yaml") -> Path:
        p = tmp_path / name
        p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return p

    return _write
