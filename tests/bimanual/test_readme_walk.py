"""The README walker: every block of the real README parses, every cut still matches its block."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def walk():
    spec = importlib.util.spec_from_file_location("readme_walk", ROOT / "scripts" / "readme_walk.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["readme_walk"] = mod  # dataclasses look their module up by name
    spec.loader.exec_module(mod)
    return mod


def test_the_readme_parses_and_every_cut_matches(walk):
    blocks = walk.parse_blocks((ROOT / "README.md").read_text())
    runnable = [b for b in blocks if b.runnable]
    assert len(runnable) >= 15
    # the set-up block runs as written: the walk never shortens the user's first two commands
    assert runnable[0].cuts == [] and runnable[0].skip is None
    assert "bash scripts/quickstart.sh" in runnable[0].text
    for b in runnable:
        if b.skip is None:
            cmd = b.command()  # raises if a cut no longer matches its block
            assert cmd != b.text or not b.cuts
    # a command the README shows must be runnable as written: no [optional] brackets, no bare python
    for b in runnable:
        if b.lang == "bash" and b.skip is None:
            for line in b.text.splitlines():
                assert " [--" not in line, f"block {b.index}: {line}"
                assert not line.lstrip().startswith("python "), f"block {b.index}: {line}"


def test_annotations_are_checked(walk):
    md = "<!-- walk: --steps=5 => --steps=1 -->\n```bash\necho --steps=5\n```\n\n```\nplain output\n```\n"
    (b, text) = walk.parse_blocks(md)
    assert b.runnable and not text.runnable
    assert b.command() == "echo --steps=1\n"
    stale = walk.parse_blocks("<!-- walk: --steps=9 => --steps=1 -->\n```bash\necho --steps=5\n```\n")[0]
    with pytest.raises(ValueError, match="matches nothing"):
        stale.command()
    with pytest.raises(ValueError, match="right above a fence"):
        walk.parse_blocks("<!-- walk: skip: cluster -->\n\n```bash\nray start\n```\n")
    with pytest.raises(ValueError, match="never closed"):
        walk.parse_blocks("```bash\necho hi\n")
    with pytest.raises(ValueError, match="needs a reason"):
        walk.parse_blocks("<!-- walk: skip: -->\n```bash\nx\n```\n")
    skipped = walk.parse_blocks("<!-- walk: skip: needs GPUs -->\n```bash\nnvidia-smi\n```\n")[0]
    assert skipped.skip == "needs GPUs"


def test_a_walk_runs_blocks_in_order_and_reports_failures(walk, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "README.md").write_text(
        "```bash\necho one > first.txt\n```\n\n"
        "```bash\ncat first.txt\ntest -f missing.txt\n```\n\n"
        "<!-- walk: skip: needs a cluster -->\n```bash\nexit 3\n```\n"
    )
    subprocess.run(["git", "init", "-q", str(src)], check=True)
    subprocess.run(["git", "-C", str(src), "add", "README.md"], check=True)
    subprocess.run(
        ["git", "-C", str(src), "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "r"], check=True
    )
    out = tmp_path / "walk"
    rc = walk.main(["--source", str(src), "--out", str(out)])
    assert rc == 1  # block 2 fails on its second line (bash -e), after block 1 ran in the same clone
    rows = json.loads((out / "walk.json").read_text())["blocks"]
    assert [r["status"] for r in rows] == ["ok", "exit 1", "skipped"]
    assert "one" in (out / "block_02.log").read_text()
    # a second walk into the same directory is refused before any work ...
    assert walk.main(["--source", str(src), "--out", str(out)]) == 2
    # ... unless it walks again on the state the first one left: block 1's file is still there
    (src / "README.md").write_text("```bash\necho one > first.txt\n```\n\n```bash\ncat first.txt\n```\n")
    git = ["git", "-C", str(src), "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*git, "commit", "-qam", "fix"], check=True)
    assert walk.main(["--source", str(src), "--out", str(out), "--again", "--only", "2"]) == 0
    again = json.loads((out / "walk_2.json").read_text())["blocks"]
    assert [r["status"] for r in again] == ["skipped", "ok"]
    assert walk.main(["--source", str(src), "--out", str(tmp_path / "none"), "--again"]) == 2
    # the script runs as a program too
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "readme_walk.py"), "--list"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and "block  1" in proc.stdout
