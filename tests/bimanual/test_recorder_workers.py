"""Recorder workers and signals: a killed worker, SIGTERM, the worker cap, seeds passed over, help text."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from bimanual.constants import EPISODE_SEED
from bimanual.dataset_store import check_intact, finished_shards, read_record_meta, total_episodes, work_dir
from bimanual.record_pool import plan_workers
from bimanual.recorder import RecordConfig, RecordError, check_same_variant

BIN = Path(sys.executable).parent
SHORT = ["--task", "cube_transfer", "--cameras", "none", "--episode-steps", "40", "--keep-failed", "--quiet"]


def recorder(root: Path, *args: str) -> subprocess.Popen:
    cmd = [str(BIN / "bimanual-record"), *SHORT, "--root", str(root), "--repo-id", "me/w", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def worker_pids(pid: int) -> list[int]:
    """The recorder's worker processes (spawned children; not multiprocessing's resource tracker)."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    pids = []
    for child in map(int, children):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmdline:
            pids.append(child)
    return sorted(pids)


def seeds_in_data_order(root: Path) -> list[int]:
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    table = pq.read_table(files[0], columns=["episode_index", EPISODE_SEED]).to_pydict()
    order: dict[int, int] = {}
    for ep, seed in zip(table["episode_index"], table[EPISODE_SEED], strict=True):
        order.setdefault(ep, seed[0] if isinstance(seed, list) else seed)
    return [order[ep] for ep in sorted(order)]


def test_killed_worker_is_replaced_and_its_episode_redone(tmp_path):
    """kill -9 of a worker hung the recorder forever; now its episode is redone and the run finishes,
    with the episodes in seed order although the redone one finished last."""
    root = tmp_path / "ds"
    proc = recorder(root, "--episodes", "2", "--workers", "2", "--merge-every-s", "0")
    try:
        deadline = time.monotonic() + 120
        while len(worker_pids(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        first = worker_pids(proc.pid)[0]  # started first, so it holds seed 0
        os.kill(first, signal.SIGKILL)
        out, err = proc.communicate(timeout=400)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "died (killed by SIGKILL) on seed 0" in out
    assert "1 worker(s) died and were replaced; redone: seeds 0" in out
    assert total_episodes(root) == 2 and read_record_meta(root)["episode_seeds"] == [0, 1]
    assert seeds_in_data_order(root) == [0, 1]
    assert not work_dir(root).exists()


def test_sigterm_keeps_finished_episodes(tmp_path):
    """SIGTERM used to exit at once without merging; now it stops the workers and merges like Ctrl-C."""
    root = tmp_path / "ds"
    proc = recorder(root, "--episodes", "30", "--workers", "1", "--merge-every-s", "1000")
    try:
        deadline = time.monotonic() + 180
        while not finished_shards(work_dir(root)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, "recorder finished before the signal; make the run longer"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    lines = err.strip().splitlines()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert len(lines) == 1 and "interrupted by SIGTERM" in lines[0], err
    kept = total_episodes(root)
    assert 1 <= kept < 30 and f"has {kept}" in lines[0]
    check_intact(root)
    assert len(read_record_meta(root)["episode_seeds"]) == kept
    assert not work_dir(root).exists()


def test_workers_capped_by_cores_and_memory(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: set(range(64)))
    monkeypatch.setattr("bimanual.record_pool._mem_available", lambda: 3 * 2**30 + 5)
    n, note = plan_workers(1000, 50)
    assert n == 3 and note.startswith("note: --workers 1000 capped to 3") and "3.0 GiB" in note
    assert plan_workers(2, 50) == (2, None)
    assert plan_workers(1000, 2) == (2, None)  # never more than the episodes, and that needs no note
    monkeypatch.setattr(os, "sched_getaffinity", lambda _pid: {0, 1})
    n, note = plan_workers(8, 50)
    assert n == 2 and "2 CPU cores" in note


def test_other_embodiment_refused(tmp_path):
    cfg = RecordConfig(task="cube_transfer", repo_id="me/e", episodes=1, root=tmp_path).resolved()
    assert cfg.embodiment == "aloha"
    check_same_variant(tmp_path, {"task": "cube_transfer", "embodiment": "aloha"}, cfg)
    with pytest.raises(RecordError, match="embodiment 'h1_2'"):
        check_same_variant(tmp_path, {"task": "cube_transfer", "embodiment": "h1_2"}, cfg)


def test_summary_says_which_seeds_were_passed_over(capsys):
    from bimanual.cli.record import print_summary
    from bimanual.recorder import RecordSummary

    summary = RecordSummary(root="/d", repo_id="me/d", kept=2, attempted=2, kept_seeds=[2, 3])
    summary.skipped_seeds = [0, 1]
    print_summary(summary, 2)
    out = capsys.readouterr().out
    assert "seeds: 2-3" in out and "passed over seeds 0-1: the dataset already holds them" in out


def test_help_lists_defaults_tasks_and_embodiments():
    cmd = [str(BIN / "bimanual-record"), "--help"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0
    assert "(default: 240x320)" in res.stdout and "(default: 30.0)" in res.stdout
    assert "--embodiment" in res.stdout
    table = res.stdout.split("tasks and their embodiments")[1]
    assert "cube_transfer" in table and "aloha" in table and "walk" in table and "h1_2" in table


def test_presets_name_a_supported_embodiment(repo_root):
    import yaml

    from sim_tasks import TASKS

    for path in (repo_root / "configs" / "record").glob("*.yaml"):
        preset = yaml.safe_load(path.read_text())
        assert preset["embodiment"] in TASKS.get(preset["task"]).supported_embodiments, path
