"""Dataset store: merged stats, file modes, damaged datasets, full disks, empty roots, hub containment."""

from __future__ import annotations

import dataclasses
import errno
import functools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bimanual import dataset_store
from bimanual.dataset_store import (
    StoreError,
    check_intact,
    current_umask,
    merge_shards,
    read_record_meta,
    total_episodes,
    work_dir,
)
from bimanual.recorder import RecordError, record

BIN = Path(sys.executable).parent
VIDEO = "videos/observation.images.top/chunk-000/file-000.mp4"
DATA = "data/chunk-000/file-000.parquet"


@pytest.fixture
def short_cfg(demo_config):
    """State-only cube-transfer episodes of 40 steps, kept whatever the expert does: a few seconds each."""
    return functools.partial(demo_config, repo_id="me/short")


def test_merged_stats_span_the_whole_dataset(recorded):
    """lerobot's merge keeps the first shard's index stats (upstream #3508); ours span all episodes."""
    stats = json.loads((recorded["root"] / "meta" / "stats.json").read_text())
    assert stats["episode_index"]["min"] == [0] and stats["episode_index"]["max"] == [1]
    assert stats["index"]["min"] == [0] and stats["index"]["max"] == [599]
    assert stats["index"]["mean"] == pytest.approx([299.5])
    assert stats["index"]["count"] == [600]


def test_files_readable_like_a_plain_create(recorded, tmp_path):
    """Videos were 0600 (lerobot encodes in tempfiles); every file now gets 0666 & ~umask, hub copies too."""
    from bimanual.hub import push_local

    want = 0o666 & ~current_umask()
    dest = push_local(recorded["root"], recorded["repo_id"], tmp_path / "hub")
    for tree in (recorded["root"], dest):
        modes = {str(p.relative_to(tree)): p.stat().st_mode & 0o777 for p in tree.rglob("*") if p.is_file()}
        assert VIDEO in modes
        assert set(modes.values()) == {want}, modes


@pytest.mark.parametrize("repo_id", ["../evil", "/abs/evil", "a/../../evil", "a/b/c", "", "..", "a/.."])
def test_push_repo_id_never_escapes_the_hub(recorded, tmp_path, repo_id):
    from bimanual.hub import HubError, push_local

    hub = tmp_path / "hub"
    with pytest.raises(HubError, match="ORG/NAME"):
        push_local(recorded["root"], repo_id, hub)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_push_through_a_symlink_out_of_the_hub_is_refused(recorded, tmp_path):
    from bimanual.hub import HubError, push_local

    hub, outside = tmp_path / "hub", tmp_path / "outside"
    hub.mkdir()
    outside.mkdir()
    (hub / "org").symlink_to(outside)
    with pytest.raises(HubError, match="outside the hub"):
        push_local(recorded["root"], "org/name", hub)
    assert list(outside.iterdir()) == []
    res = subprocess.run(
        [str(BIN / "bimanual-push"), "--root", str(recorded["root"]), "--repo-id", "../evil"]
        + ["--to", str(hub)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "ORG/NAME" in lines[0], res.stderr
    assert not (tmp_path / "evil").exists()


@pytest.mark.parametrize(
    ("damage", "named"),
    [
        ("delete_video", f"{VIDEO} is missing"),
        ("truncate_data", f"{DATA} is not a readable parquet file"),
        ("corrupt_info", "meta/info.json is not a readable dataset description"),
    ],
)
def test_damaged_dataset_refused_before_recording(recorded, tmp_path, monkeypatch, damage, named):
    root = tmp_path / "ds"
    shutil.copytree(recorded["root"], root)
    if damage == "delete_video":
        (root / VIDEO).unlink()
    elif damage == "corrupt_info":
        (root / "meta" / "info.json").write_text("{")
    else:
        path = root / DATA
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(StoreError, match="damaged"):
        check_intact(root)

    def no_workers(self):
        raise AssertionError("a worker was started on a damaged dataset")

    monkeypatch.setattr("bimanual.recorder.WorkerPool.spawn", no_workers)
    cfg = recorded["cfg"]
    with pytest.raises(RecordError) as err:
        record(dataclasses.replace(cfg, root=root, episodes=1), progress=False)
    message = str(err.value)
    assert named in message and str(root) in message and "\n" not in message
    assert not work_dir(root).exists()  # no scratch left


def test_deleted_video_is_one_line_from_the_cli(recorded, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(recorded["root"], root)
    (root / VIDEO).unlink()
    res = subprocess.run(
        [str(BIN / "bimanual-record"), "--task", "cube_transfer", "--episodes", "1", "--root", str(root)]
        + ["--repo-id", "local/cube_small", "--cameras", "top,left_wrist", "--image-size", "64x64"]
        + ["--episode-steps", "300", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert f"{VIDEO} is missing" in lines[0] and "Offline" not in lines[0]
    assert not work_dir(root).exists()


def test_empty_root_is_a_new_dataset_and_the_hub_is_never_asked(tmp_path, monkeypatch, short_cfg):
    """An empty directory (left by a failed LeRobotDataset load) was merged as a dataset and sent lerobot
    to the Hub; it is a new dataset now. The merge runs offline even with HF_HUB_OFFLINE unset."""
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    root = tmp_path / "local" / "cube_transfer"
    root.mkdir(parents=True)
    summary = record(short_cfg(root), progress=False, log=lambda *_: None)
    assert summary.kept == 1 and total_episodes(root) == 1
    assert read_record_meta(root)["embodiment"] == "aloha"
    assert not work_dir(root).exists()


def test_full_disk_in_a_merge_leaves_the_dataset_and_no_scratch(tmp_path, monkeypatch, short_cfg):
    """A merge that hits ENOSPC removes its half copy and leaves the dataset as it was."""
    root = tmp_path / "ds"
    record(short_cfg(root), progress=False, log=lambda *_: None)
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    wdir = work_dir(root)
    shard = wdir / "shards" / "20260101000000-1-0000005"
    shutil.copytree(root, shard)
    import lerobot.datasets.aggregate as aggregate

    def full_disk(*, aggr_root, **_):
        (Path(aggr_root) / "data").mkdir(parents=True)
        (Path(aggr_root) / "data" / "part.parquet").write_bytes(b"x" * 100)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(aggregate, "aggregate_datasets", full_disk)
    with pytest.raises(OSError) as err:
        merge_shards(root, "me/short", [shard], wdir)
    assert dataset_store.is_disk_full(err.value)
    assert not (wdir / "merging").exists() and shard.is_dir()
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before
    # the same failure inside a run: one line naming the root and what was kept, no scratch at all
    shutil.rmtree(wdir)
    with pytest.raises(RecordError) as err:
        record(short_cfg(root, episodes=1), progress=False, log=lambda *_: None)
    message = str(err.value)
    assert err.value.exit_code == 1 and "no space left" in message and str(root) in message
    assert "as it was before this run (1 episodes)" in message
    assert not wdir.exists() and total_episodes(root) == 1


def _mount_tmpfs(path: Path, size: str) -> bool:
    path.mkdir()
    if os.geteuid() != 0:
        return False
    cmd = ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)]
    return subprocess.run(cmd, capture_output=True).returncode == 0


def test_full_disk_for_real(tmp_path):
    """Recording into a 400 KB tmpfs: one line, a dataset that loads, nothing else left on the disk."""
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "400k"):
        pytest.skip("needs root to mount a small tmpfs")
    try:
        root = disk / "ds"
        res = subprocess.run(
            [str(BIN / "bimanual-record"), "--task", "cube_transfer", "--episodes", "6", "--root", str(root)]
            + ["--repo-id", "me/full", "--cameras", "none", "--episode-steps", "40", "--keep-failed"]
            + ["--workers", "1", "--merge-every-s", "0", "--quiet"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 1 and len(lines) == 1 and "no space left" in lines[0], res.stderr
        assert str(root) in lines[0]
        assert not work_dir(root).exists()
        assert {p.name for p in disk.iterdir()} <= {"ds"}
        if root.exists():
            check_intact(root)
            assert len(read_record_meta(root)["episode_seeds"]) == total_episodes(root) < 6
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_one_recorder_per_root_and_the_lock_goes_with_its_holder(tmp_path):
    root = tmp_path / "ds"
    busy = r"^another bimanual-record is writing to .*ds$"
    with dataset_store.locked(root), pytest.raises(StoreError, match=busy), dataset_store.locked(root):
        pass
    with dataset_store.locked(root):  # released: the next recorder goes ahead
        pass
