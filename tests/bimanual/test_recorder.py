"""Recorder: dataset round-trip with stock LeRobotDataset, resume, crash safety, bad input, local hub."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from bimanual.constants import ACTION, EPISODE_SEED, OBS_ENV_STATE, OBS_STATE, SUCCESS, VIDEO_BACKEND
from bimanual.recorder import RecordConfig, RecordError, read_record_meta, record, work_dir

BIN = Path(sys.executable).parent


def load(root: Path, repo_id: str) -> LeRobotDataset:
    return LeRobotDataset(repo_id, root=root, video_backend=VIDEO_BACKEND)


def test_round_trip_with_stock_lerobot(recorded):
    ds = load(recorded["root"], recorded["repo_id"])
    assert ds.num_episodes == 2 and ds.fps == 50
    assert ds.num_frames == 600  # two full 300-step episodes
    for key in (OBS_STATE, OBS_ENV_STATE, ACTION, "observation.images.top", "observation.images.left_wrist"):
        assert key in ds.features
    assert "observation.images.right_wrist" not in ds.features  # only the cameras asked for
    assert ds.features["observation.images.top"]["dtype"] == "video"
    assert tuple(ds.features["observation.images.top"]["shape"]) == (64, 64, 3)
    assert ds.features[OBS_STATE]["shape"] == (14,) and ds.features[ACTION]["names"][6] == "left_gripper"
    frame = ds[0]
    assert frame["observation.images.top"].shape == (3, 64, 64)
    assert float(frame["observation.images.top"].std()) > 0.01
    assert frame["task"].startswith("Pick up the red cube")
    # seeds are kept per episode (frame feature and our metadata) and match what the summary said
    seeds = sorted({int(ds[i][EPISODE_SEED]) for i in (0, ds.num_frames - 1)})
    assert seeds == sorted(recorded["summary"].kept_seeds) == [10, 11]
    assert read_record_meta(recorded["root"])["episode_seeds"] == [10, 11]  # in seed order
    assert read_record_meta(recorded["root"])["embodiment"] == "aloha"
    # only successful episodes are kept: the last frame of each episode is a success
    lengths = list(ds.meta.episodes["length"])
    assert lengths == [300, 300]
    assert bool(ds[299][SUCCESS]) and bool(ds[599][SUCCESS])
    assert not work_dir(recorded["root"]).exists()  # scratch space is cleaned up


def test_recorded_actions_replay_to_the_same_episode(recorded):
    """Same seed + recorded actions reproduce the recorded states in a fresh env."""
    import gymnasium as gym

    from sim_tasks import gym_id

    ds = load(recorded["root"], recorded["repo_id"])
    ep = ds.meta.episodes
    start, seed = int(ep["dataset_from_index"][0]), int(ds[0][EPISODE_SEED])
    env = gym.make(gym_id("cube_transfer")).unwrapped
    obs, _ = env.reset(seed=seed)
    for i in range(start, start + 50):
        frame = ds.hf_dataset[i]
        np.testing.assert_allclose(np.asarray(frame[OBS_ENV_STATE]), obs["environment_state"], atol=1e-6)
        obs, *_ = env.step(np.asarray(frame[ACTION], dtype=np.float32))


def test_resume_appends_new_seeds(tmp_path):
    root = tmp_path / "ds"
    kw = dict(
        task="cube_transfer", repo_id="me/resume", root=root, workers=1, cameras=(), image_size=(32, 32)
    )
    record(RecordConfig(episodes=1, **kw), progress=False)
    second = record(RecordConfig(episodes=2, seed=0, **kw), progress=False)
    assert second.skipped_seeds == [0] and second.kept_seeds == [1, 2]  # seed 0 was taken: said so
    ds = load(root, "me/resume")
    assert ds.num_episodes == 3 and second.total_episodes == 3
    seeds = read_record_meta(root)["episode_seeds"]
    assert seeds == [0, 1, 2]
    # a clashing run (other features) is refused and changes nothing
    with pytest.raises(RecordError, match="other features"):
        record(RecordConfig(episodes=1, **{**kw, "cameras": ("top",)}), progress=False)
    # so is one of another task variant (same features, other task options)
    with pytest.raises(RecordError, match="task options"):
        record(RecordConfig(episodes=1, **kw, task_options={"cube_half_size_m": 0.018}), progress=False)
    assert load(root, "me/resume").num_episodes == 3
    assert read_record_meta(root)["task"] == "cube_transfer" and read_record_meta(root)["task_options"] == {}


def _episodes_in(root: Path) -> int:
    info = root / "meta" / "info.json"
    return json.loads(info.read_text())["total_episodes"] if info.is_file() else 0


def test_kill_9_keeps_finished_episodes(tmp_path):
    root = tmp_path / "crash"
    cmd = [
        str(BIN / "bimanual-record"),
        "--task",
        "cube_transfer",
        "--episodes",
        "12",
        "--workers",
        "2",
        "--repo-id",
        "me/crash",
        "--root",
        str(root),
        "--cameras",
        "top",
        "--image-size",
        "32x32",
        "--merge-every-s",
        "0",
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while _episodes_in(root) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "recorder finished before it could be killed; make the run longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)
    ds = load(root, "me/crash")  # loads right after the kill, offline
    n_after_kill = ds.num_episodes
    assert 2 <= n_after_kill < 12
    assert len(set(read_record_meta(root)["episode_seeds"])) == n_after_kill
    # workers die with the recorder (no orphans left writing)
    out = subprocess.run(["pgrep", "-f", f"--root {root}"], capture_output=True, text=True)
    assert out.stdout.strip() == ""
    # the next run on the same root recovers finished shards, then appends
    summary = record(
        RecordConfig(
            task="cube_transfer",
            repo_id="me/crash",
            episodes=1,
            root=root,
            workers=1,
            cameras=("top",),
            image_size=(32, 32),
        ),
        progress=False,
        log=lambda *_: None,
    )
    total = load(root, "me/crash").num_episodes
    assert total == n_after_kill + summary.recovered_shards + 1
    seeds = read_record_meta(root)["episode_seeds"]
    assert len(seeds) == total and len(set(seeds)) == total


def run_cli(
    *args: str, prog: str = "bimanual-record", cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Run console script ``prog`` of this environment with ``args``; its output captured as text."""
    return subprocess.run(
        [str(BIN / prog), *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


#: a valid one-episode request, to which each case below adds one bad option
ONE_CUBE = ["--task", "cube_transfer", "--episodes", "1"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "laundry", "--episodes", "1"], "unknown task 'laundry'"),
        (["--task", "cube_transfer", "--episodes", "0"], "--episodes must be at least 1"),
        (["--task", "cube_transfer"], "required"),
        (["--task", "walk", "--episodes", "1", "--noise", "0.003"], "no waypoint noise"),
        *[([*ONE_CUBE, "--image-size", size], "image size") for size in ("240x", "0x32", "axb")],
        ([*ONE_CUBE, "--image-size", "100000x100000"], "at most 4096"),
        *[([*ONE_CUBE, "--noise", noise], "--noise must be a finite") for noise in ("nan", "inf")],
        *[([*ONE_CUBE, "--repo-id", repo], "ORG/NAME") for repo in ("noslash", "")],
        ([*ONE_CUBE, "--cameras", "top,belly"], "unknown camera"),
        ([*ONE_CUBE, "--seed", "2000000"], "--seed"),
        ([*ONE_CUBE, "--merge-every-s", "-1"], "--merge-every-s"),
        ([*ONE_CUBE, "--embodiment", "h1_2"], "does not support"),
        ([*ONE_CUBE, "--embodiment", "r2d2"], "unknown embodiment"),
    ],
)
def test_bad_input_one_line_error_nothing_written(tmp_path, args, message):
    root = tmp_path / "out" / "ds"
    res = run_cli(*args, "--root", str(root), cwd=tmp_path)
    assert res.returncode == 2
    lines = [line for line in res.stderr.strip().splitlines() if line]
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no scratch (.<root>.bimanual) either


def test_bad_roots(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    res = run_cli("--task", "cube_transfer", "--episodes", "1", "--root", str(a_file))
    assert res.returncode != 0 and "not a directory" in res.stderr
    res = run_cli("--task", "cube_transfer", "--episodes", "1", "--root", str(a_file / "sub"))
    assert res.returncode != 0 and "not a directory" in res.stderr
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    res = run_cli("--task", "cube_transfer", "--episodes", "1", "--root", str(other))
    assert res.returncode != 0 and "not a LeRobotDataset" in res.stderr
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    res = run_cli("--task", "cube_transfer", "--episodes", "1", "--root", "/proc/bimanual-test/ds")
    assert res.returncode != 0 and "not writable" in res.stderr
    for r in (res,):
        assert len(r.stderr.strip().splitlines()) == 1


def test_push_to_local_hub_and_load_from_it(recorded, tmp_path):
    from bimanual.hub import HubError, push_local

    hub = tmp_path / "hub"
    dest = push_local(recorded["root"], recorded["repo_id"], hub)
    assert dest == hub / "local" / "cube_small"
    card = (dest / "README.md").read_text()
    assert card.startswith("---") and "LeRobot" in card and "episode seeds 10..11" in card
    ds = LeRobotDataset(recorded["repo_id"], root=dest, video_backend=VIDEO_BACKEND)
    assert ds.num_episodes == 2 and ds[5]["observation.images.top"].shape == (3, 64, 64)
    # pushing again replaces the copy atomically
    push_local(recorded["root"], recorded["repo_id"], hub)
    assert sorted(p.name for p in (hub / "local").iterdir()) == ["cube_small"]
    with pytest.raises(HubError, match="not a finalized"):
        push_local(tmp_path, "a/b", hub)


def test_push_cli_and_hub_without_token(recorded, tmp_path, monkeypatch):
    source = ("--root", str(recorded["root"]), "--repo-id", "local/cube_small")
    res = run_cli(*source, "--to", str(tmp_path / "h"), prog="bimanual-push")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "h" / "local" / "cube_small" / "meta" / "info.json").is_file()
    env = {**os.environ, "HF_HUB_OFFLINE": "0", "HF_TOKEN": "", "HF_HOME": str(tmp_path / "hf")}
    res = run_cli(*source, "--hub", prog="bimanual-push", env=env)
    assert res.returncode != 0 and "no Hugging Face token" in res.stderr


def test_preset_file_and_flag_override(tmp_path, repo_root):
    root = tmp_path / "p"
    res = run_cli(
        "--config",
        str(repo_root / "configs/record/cube_transfer.yaml"),
        "--episodes",
        "1",
        "--workers",
        "1",
        "--cameras",
        "none",
        "--root",
        str(root),
        "--quiet",
    )
    assert res.returncode == 0, res.stderr
    assert "kept 1 of 1 episodes" in res.stdout and "LeRobotDataset('local/cube_transfer'" in res.stdout
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 1 and not any(
        k.startswith("observation.images") for k in info["features"]
    )


def test_task_config_fields_as_flags(tmp_path):
    root = tmp_path / "flags"
    res = run_cli(
        *("--task", "cube_transfer", "--episodes", "1", "--workers", "1", "--cameras", "none"),
        *("--cube-half-size-m", "0.018", "--episode_steps=250", "--root", str(root), "--quiet"),
    )
    assert res.returncode == 0, res.stderr
    meta = read_record_meta(root)
    assert meta["task_options"] == {"cube_half_size_m": 0.018, "episode_steps": 250}
    assert json.loads((root / "meta" / "info.json").read_text())["total_frames"] == 250
    # a flag that is neither the recorder's nor a task field: one line naming the task's options
    res = run_cli(
        "--task", "cube_transfer", "--episodes", "1", "--fold-type", "half", "--root", str(tmp_path / "x")
    )
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "cube_half_size_m" in lines[0], res.stderr
    assert not (tmp_path / "x").exists()
