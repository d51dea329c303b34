"""Every console script answers --help; every YAML preset under configs/ parses."""

from __future__ import annotations

import re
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


def test_train_help_lists_policies_presets_and_own_flags():
    res = subprocess.run([str(BIN / "bimanual-train"), "--help"], capture_output=True, text=True, timeout=120)
    out = res.stdout
    assert res.returncode == 0 and out.startswith("usage: bimanual-train --config=PRESET --dataset.repo_id=")
    assert "act | act_sync | diffusion" in out and "configs/train/cube_transfer_act_sync.yaml" in out
    for flag in ("--embodiment", "--threads", "--verbose", "--resume", "--obs_mode"):
        assert flag in out
    assert "(default 5000" in out  # lerobot flags show bimanual's defaults


def test_eval_help_shows_defaults_and_tasks():
    res = subprocess.run([str(BIN / "bimanual-eval"), "--help"], capture_output=True, text=True, timeout=120)
    out = " ".join(res.stdout.split())  # argparse wraps lines
    assert res.returncode == 0 and "episodes to roll out (default: 50)" in out
    assert re.search(r"envs run at once \(.*?\) \(default: 10\)", out) and "(default: 1000000)" in out
    from sim_tasks import TASKS

    assert all(t in out for t in TASKS.names()) and "--embodiment" in out and "--threads" in out
