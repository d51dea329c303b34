"""Every console script answers --help; every YAML preset under configs/ parses."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"])


@pytest.mark.parametrize("script", SCRIPTS)
def test_help(script):
    res = subprocess.run([str(BIN / script), "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "usage" in res.stdout.lower()


@pytest.mark.parametrize("path", sorted((ROOT / "configs").rglob("*.yaml")), ids=lambda p: p.name)
def test_presets_parse(path):
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict) and data


def test_record_presets_name_registered_tasks():
    from sim_tasks import TASKS

    for path in (ROOT / "configs" / "record").glob("*.yaml"):
        assert yaml.safe_load(path.read_text())["task"] in TASKS
