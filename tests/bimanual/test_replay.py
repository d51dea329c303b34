"""bimanual-replay: a recorded episode replayed from its seed and actions into an mp4 / contact sheet."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from itertools import islice
from pathlib import Path

import numpy as np
import pytest

from bimanual.cli.replay import main as replay_main
from bimanual.recorder import record
from bimanual.replay import Replay, ReplayError, load_episode, render_episode, sheet_indices

STEPS = 100  # short episodes (kept even when the expert has not finished: --keep-failed)
SIZE = (96, 128)


@pytest.fixture(scope="module")
def state_only(tmp_path_factory, demo_config) -> Path:
    """Two short state-only cube-transfer episodes (no video in the dataset)."""
    root = tmp_path_factory.mktemp("replay") / "local" / "cube_state"
    cfg = demo_config(root, episodes=2, seed=3, task_options={"episode_steps": STEPS})
    record(cfg, progress=False, log=lambda *_: None)
    return root


def decode(path: Path) -> tuple[list[np.ndarray], float]:
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
        return frames, float(stream.average_rate)


def robot_hidden_render(rp: Replay) -> np.ndarray:
    """The replay's current state rendered with every geom of the robot made invisible.

    Robot geoms: those whose top-level body carries an actuated joint (the arm bases and their links).
    """
    model = rp.env.model
    joints = model.actuator_trnid[:, 0]
    roots = set(model.body_rootid[model.jnt_bodyid[joints]].tolist())
    robot = np.isin(model.body_rootid[model.geom_bodyid], list(roots))
    assert robot.sum() > 10  # both arms have links, fingers ...
    saved = model.geom_rgba.copy()
    model.geom_rgba[robot, 3] = 0.0
    try:
        return rp.render()
    finally:
        model.geom_rgba[:] = saved


def test_state_only_episode_to_mp4_shows_the_moving_robot(state_only, tmp_path):
    out = tmp_path / "videos" / "ep1.mp4"  # a parent that does not exist yet
    cmd = [sys.executable, "-m", "bimanual.cli.replay", "--root", str(state_only), "--episode", "1"]
    cmd += ["--out", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "matches the recording at every frame" in res.stdout and "max deviation 0 " in res.stdout
    frames, fps = decode(out)
    assert fps == 50 and len(frames) == STEPS + 1  # every recorded frame plus the state after the last action
    assert frames[0].shape == (*SIZE, 3)
    # the arms move: frames differ from each other, more so the further apart they are
    diff = [float(np.abs(frames[0].astype(int) - f.astype(int)).mean()) for f in frames[::25]]
    assert diff[0] == 0 and all(b > a for a, b in zip(diff[1:], diff[2:], strict=False)) and diff[-1] > 3
    # the video shows the episode's robot: it matches a render of the replayed state, and not one of the
    # same state with the robot's geoms hidden (the robot covers a good part of the picture)
    ep = load_episode(state_only, 1)
    assert ep.seed == 4  # seeds 3 and 4, in order
    with Replay(ep, size=SIZE) as rp:
        rp.env.reset(seed=ep.seed)
        for action in ep.actions[:50]:
            rp.env.step(action)
        seen, hidden = rp.render().astype(int), robot_hidden_render(rp).astype(int)
    video = frames[50].astype(int)
    codec_error = np.abs(video - seen).mean()
    assert codec_error < 4 and codec_error < 0.5 * np.abs(frames[25].astype(int) - seen).mean()
    robot_pixels = np.abs(hidden - seen).max(axis=2) > 30
    assert robot_pixels.mean() > 0.05
    assert np.abs(video - hidden).max(axis=2)[robot_pixels].mean() > 30
    assert not list(out.parent.glob(".*tmp*"))  # no scratch file left beside it


def test_contact_sheet(state_only, tmp_path):
    from PIL import Image

    assert sheet_indices(STEPS, 5) == [0, 25, 50, 75, 100]
    assert sheet_indices(3, 10) == [0, 1, 2, 3]
    res = render_episode(load_episode(state_only, 0), sheet=tmp_path / "s.png", size=(48, 64), sheet_frames=6)
    assert res.video is None and res.camera == "top" and res.size == (48, 64)
    img = np.asarray(Image.open(tmp_path / "s.png").convert("RGB"))
    # 6 tiles in 4 columns: 2 rows of 64-wide tiles with 4 px gaps and a 16 px label above each
    assert img.shape == (2 * (48 + 16 + 4) + 4, 4 * (64 + 4) + 4, 3)
    tiles = [
        img[4 + r * 68 + 16 : 4 + r * 68 + 64, 4 + c * 68 : 4 + c * 68 + 64] for r in (0, 1) for c in range(4)
    ]
    assert np.abs(tiles[0].astype(int) - tiles[5].astype(int)).mean() > 3  # first and last frames differ
    assert (tiles[7] == 255).all()  # the empty slot stays blank


def test_replay_reports_drift(state_only):
    ep = load_episode(state_only, 0)
    with Replay(ep) as rp:
        clean = rp.run()
    assert clean.frames == STEPS + 1 and not clean.drifted
    assert clean.max_state_dev == 0.0 and clean.max_env_state_dev == 0.0
    assert clean.replayed_success == clean.recorded_success
    # a recording the env no longer reproduces (here: one action changed after the fact) is reported
    actions = ep.actions.copy()
    actions[40, :6] += 0.2
    with Replay(dataclasses.replace(ep, actions=actions)) as rp:
        drift = rp.run()
    assert drift.first_drift_frame == 41 and drift.max_state_dev > 0.01


def test_dataset_with_videos_replays_at_its_video_size(recorded, tmp_path):
    """A dataset with cameras: the replay's frames are the recorded video's (same states, same size)."""
    import av

    ep = load_episode(recorded["root"], 0)
    assert set(ep.video_sizes) == {"top", "left_wrist"} and ep.video_sizes["top"] == (64, 64)
    with Replay(ep, camera="left_wrist") as rp:
        assert rp.size == (64, 64)  # the recorded video's size, for any camera the dataset has
    frames: dict[int, np.ndarray] = {}
    with Replay(ep) as rp:
        assert rp.camera == "top" and rp.size == (64, 64)
        stats = rp.run(on_frame=frames.__setitem__, render_frames={0, 150})
    assert sorted(frames) == [0, 150] and not stats.drifted and stats.replayed_success
    video = recorded["root"] / "videos" / "observation.images.top" / "chunk-000" / "file-000.mp4"
    with av.open(str(video)) as c:
        recorded_frames = [f.to_ndarray(format="rgb24") for f in islice(c.decode(video=0), 151)]

    def err(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.abs(a.astype(int) - b.astype(int)).mean())

    # lerobot's encoder shifts colours a little (a few levels); the scene's content is what must match
    assert err(frames[0], frames[150]) > 4
    for i, j in ((0, 150), (150, 0)):
        assert err(recorded_frames[i], frames[i]) < 0.6 * err(recorded_frames[i], frames[j])


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = replay_main(argv)
    except SystemExit as exc:
        code = int(exc.code)
    out, err = capsys.readouterr()
    return code, out, err


def test_bad_input_is_one_line_and_exit_2(state_only, tmp_path, capsys, monkeypatch):
    good = ["--root", str(state_only)]
    foreign = tmp_path / "foreign"
    (foreign / "meta").mkdir(parents=True)
    (foreign / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v3.0", "features": {}}))
    cases = {
        "is not in": [*good, "--episode", "7", "--out", str(tmp_path / "a.mp4")],
        "does not exist": ["--root", str(tmp_path / "nope"), "--out", str(tmp_path / "a.mp4")],
        "is not a LeRobotDataset": ["--root", str(tmp_path), "--out", str(tmp_path / "a.mp4")],
        "not recorded by bimanual-record": ["--root", str(foreign), "--out", str(tmp_path / "a.mp4")],
        "is not writable": [*good, "--out", "/proc/bimanual-test/a.mp4"],
        "must end in .mp4": [*good, "--out", str(tmp_path / "a.gif")],
        "must end in .png": [*good, "--sheet", str(tmp_path / "a.jpg")],
        "unknown camera 'nose'": [*good, "--camera", "nose", "--out", str(tmp_path / "a.mp4")],
        "--size": [*good, "--size", "big", "--out", str(tmp_path / "a.mp4")],
        "nothing to do": good,
        "--frames must be at least 1": [*good, "--frames", "0", "--sheet", str(tmp_path / "a.png")],
    }
    for needle, argv in cases.items():
        code, out, err = _run(argv, capsys)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (needle, err)
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob(".*"))  # nothing half-written
    # lerobot's viewer without rerun installed: one line naming the package to install
    import importlib.util

    real = importlib.util.find_spec
    hide_rerun = lambda name, *a: None if name == "rerun" else real(name, *a)  # noqa: E731
    monkeypatch.setattr(importlib.util, "find_spec", hide_rerun)
    code, _, err = _run([*good, "--viewer", "lerobot"], capsys)
    assert code == 2 and "pip install rerun-sdk" in err and len(err.strip().splitlines()) == 1


def test_not_a_replayable_episode_raises(state_only):
    with pytest.raises(ReplayError, match=r"it has 2 episode\(s\): 0-1"):
        load_episode(state_only, -1)


def test_lerobot_viewer_gets_the_episode(state_only, monkeypatch):
    """With rerun installed, --viewer lerobot hands lerobot's viewer that one episode (pyav decoding)."""
    import importlib.util

    import lerobot.scripts.lerobot_dataset_viz as viz

    from bimanual.replay import open_lerobot_viewer

    real = importlib.util.find_spec
    fake_rerun = lambda name, *a: object() if name == "rerun" else real(name, *a)  # noqa: E731
    monkeypatch.setattr(importlib.util, "find_spec", fake_rerun)
    calls = []
    monkeypatch.setattr(viz, "visualize_dataset", lambda ds, **kw: calls.append((ds, kw)))
    open_lerobot_viewer(state_only, 1)
    (ds, kw), = calls
    assert kw["episode_index"] == 1 and ds.episodes == [1] and ds.num_frames == STEPS
    assert ds._video_backend == "pyav" and ds.repo_id == "local/cube_state"
