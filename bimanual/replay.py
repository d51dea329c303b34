"""Watch a recorded demo: replay an episode of a bimanual-record dataset in its env and render it.

Datasets store, per frame, the episode's seed, the action the env was given and the observations it
returned (``observation.state``, ``observation.environment_state``); the envs are deterministic, so
``reset(seed)`` followed by the recorded actions reproduces the episode, with or without videos in
the dataset. The env is rebuilt from ``meta/bimanual_record.json`` (task, task options, embodiment
when stored, else the dataset's ``robot_type`` or the task's default). Every replayed frame's
observations are compared with the recorded ones, so a replay that drifts from the recording (a
changed task or physics since it was recorded) is reported, not silently shown.

Rendering: any camera of the scene at any size, to an H.264 mp4 (every frame) or a PNG contact sheet
(K frames spread over the episode). Only the frames written are rendered.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.artifacts import TaskSpec
from bimanual.constants import ACTION, EPISODE_SEED, OBS_ENV_STATE, OBS_STATE, RECORD_META_FILE, SUCCESS
from bimanual.errors import StageError
from bimanual.paths import check_writable

#: absolute deviation (in the state's units: rad, m) above which a replayed frame counts as drifted;
#: a faithful replay matches to the last bit of the stored float32 values
DRIFT_TOLERANCE = 1e-5
#: image size when the dataset has no video of the chosen camera
DEFAULT_SIZE = (240, 320)


class ReplayError(StageError):
    """A dataset, episode, camera or output that cannot be replayed (reported as one line)."""


@dataclass(frozen=True)
class RecordedEpisode:
    """One episode of a dataset: how to rebuild its env and what was recorded at every frame."""

    root: Path
    index: int
    #: task, embodiment and options the episode was recorded with
    spec: TaskSpec
    seed: int
    fps: int
    actions: np.ndarray
    states: np.ndarray
    env_states: np.ndarray | None
    success: np.ndarray | None
    #: (H, W) of each camera the dataset stores as video
    video_sizes: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.actions)


@dataclass
class ReplayStats:
    """How closely a replay followed its recording."""

    frames: int = 0
    max_state_dev: float = 0.0
    max_env_state_dev: float = 0.0
    #: first frame whose observations deviate by more than ``DRIFT_TOLERANCE`` (None: none did)
    first_drift_frame: int | None = None
    recorded_success: bool | None = None
    replayed_success: bool = False
    final_info: dict[str, Any] = field(default_factory=dict)

    @property
    def drifted(self) -> bool:
        return self.first_drift_frame is not None


# ---------------------------------------------------------------------------------------------
# reading a dataset (LeRobotDataset v3 files, read directly: no decoding, no network)
# ---------------------------------------------------------------------------------------------


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ReplayError(f"cannot read {path}: {exc}") from None


def dataset_episodes(root: Path) -> list[dict[str, Any]]:
    """Rows of ``meta/episodes/*/*.parquet``: index, length and where each episode's frames are."""
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    cols = ["episode_index", "length", "data/chunk_index", "data/file_index"]
    rows: list[dict[str, Any]] = []
    for f in files:
        try:
            rows += pq.read_table(f, columns=cols).to_pylist()
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for damaged files
            raise ReplayError(f"cannot read {f}: {exc}") from None
    return sorted(rows, key=lambda r: r["episode_index"])


def _embodiment_for(task: str, meta: dict[str, Any], info: dict[str, Any]) -> str:
    """The embodiment to rebuild: the record metadata's, else the dataset's robot type if the task
    supports it, else the task's first."""
    from sim_tasks import TASKS

    supported = TASKS.get(task).supported_embodiments
    for cand in (meta.get("embodiment"), info.get("robot_type")):
        if isinstance(cand, str) and cand in supported:
            return cand
    return supported[0]


def load_episode(root: Path, episode: int) -> RecordedEpisode:
    """Read episode ``episode`` of the dataset at ``root``; ReplayError if it cannot be replayed."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    root = Path(root)
    if not root.exists():
        raise ReplayError(f"--root {root} does not exist")
    if not (root / "meta" / "info.json").is_file():
        raise ReplayError(f"--root {root} is not a LeRobotDataset (no meta/info.json)")
    info = _read_json(root / "meta" / "info.json")
    meta_path = root / "meta" / RECORD_META_FILE
    meta = _read_json(meta_path) if meta_path.is_file() else {}
    task = meta.get("task")
    if not isinstance(task, str):
        raise ReplayError(
            f"--root {root} was not recorded by bimanual-record (no task in meta/{RECORD_META_FILE}); "
            "only our datasets can be replayed"
        )
    from sim_tasks import TASKS

    if task not in TASKS:
        raise ReplayError(f"dataset {root} is a {task!r} dataset, a task this install does not have")
    features = info.get("features", {})
    missing = [k for k in (ACTION, OBS_STATE, EPISODE_SEED) if k not in features]
    if missing:
        raise ReplayError(f"dataset {root} has no {', '.join(missing)} feature(s); it cannot be replayed")
    rows = dataset_episodes(root)
    known = [r["episode_index"] for r in rows]
    if episode not in known:
        span = f"0-{len(known) - 1}" if known == list(range(len(known))) else ", ".join(map(str, known))
        raise ReplayError(f"episode {episode} is not in {root} (it has {len(known)} episode(s): {span})")
    row = rows[known.index(episode)]
    data_path = root / info["data_path"].format(
        chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
    )
    wanted = (ACTION, OBS_STATE, OBS_ENV_STATE, SUCCESS, EPISODE_SEED, "frame_index")
    cols = [c for c in wanted if c in features]
    try:
        table = pq.read_table(data_path, columns=[*cols, "episode_index"])
    except Exception as exc:  # noqa: BLE001
        raise ReplayError(f"cannot read {data_path}: {exc}") from None
    table = table.filter(pc.equal(table["episode_index"], episode))
    if "frame_index" in cols:
        table = table.sort_by("frame_index")
    if table.num_rows != row["length"]:
        raise ReplayError(
            f"{data_path} holds {table.num_rows} frames of episode {episode}, not {row['length']} (damaged?)"
        )

    def column(key: str) -> np.ndarray:
        return np.asarray(table[key].to_pylist(), dtype=np.float32 if key != SUCCESS else bool)

    seeds = set(table[EPISODE_SEED].to_pylist())
    if len(seeds) != 1:
        raise ReplayError(f"episode {episode} of {root} has {len(seeds)} seeds, not one; cannot replay it")
    video_sizes = {
        key.split(".", 2)[2]: (int(ft["shape"][0]), int(ft["shape"][1]))
        for key, ft in features.items()
        if key.startswith("observation.images.") and ft.get("dtype") == "video"
    }
    return RecordedEpisode(
        root=root,
        index=episode,
        spec=TaskSpec(task, _embodiment_for(task, meta, info), dict(meta.get("task_options") or {})),
        seed=int(seeds.pop()),
        fps=int(info["fps"]),
        actions=column(ACTION),
        states=column(OBS_STATE),
        env_states=column(OBS_ENV_STATE) if OBS_ENV_STATE in cols else None,
        success=column(SUCCESS) if SUCCESS in cols else None,
        video_sizes=video_sizes,
    )


# ---------------------------------------------------------------------------------------------
# replaying
# ---------------------------------------------------------------------------------------------


def make_env(ep: RecordedEpisode):
    """The episode's env (state observations; frames are rendered on demand)."""
    from sim_tasks.env import BimanualEnv

    try:
        return BimanualEnv(**ep.spec.env_kwargs(), obs_type="state", render_mode=None)
    except (KeyError, ValueError, TypeError) as exc:
        raise ReplayError(f"cannot rebuild the env of {ep.root}: {str(exc).strip(chr(39))}") from None


def default_camera(available: tuple[str, ...]) -> str:
    """``top`` where the scene has one (every task scene does), else the scene's first camera."""
    return "top" if "top" in available else available[0]


class Replay:
    """An episode's env, rebuilt, with the camera and image size its frames are rendered with.

    ``camera`` defaults to ``default_camera``; ``size`` to the dataset's video size of that camera,
    else ``DEFAULT_SIZE``. Use as a context manager (it holds a renderer).
    """

    def __init__(
        self, ep: RecordedEpisode, camera: str | None = None, size: tuple[int, int] | None = None
    ) -> None:
        self.ep = ep
        self.env = make_env(ep)
        cams = self.env.available_cameras
        self.camera = camera or default_camera(cams)
        if self.camera not in cams:
            self.env.close()
            known = ", ".join(cams)
            raise ReplayError(f"unknown camera {self.camera!r} for {ep.spec.name} (available: {known})")
        h, w = size or ep.video_sizes.get(self.camera, DEFAULT_SIZE)
        self.size = (int(h), int(w))
        self._renderer = None

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.env.close()

    def render(self) -> np.ndarray:
        """The current state from the replay's camera, (H, W, 3) uint8."""
        from sim_tasks.rendering import CameraRenderer

        if self._renderer is None:
            self._renderer = CameraRenderer(self.env.model, *self.size)
        return self._renderer.render(self.env.data, self.camera)

    def run(
        self,
        on_frame: Callable[[int, np.ndarray], None] | None = None,
        render_frames: set[int] | None = None,
        tolerance: float = DRIFT_TOLERANCE,
    ) -> ReplayStats:
        """Replay the episode from its seed, comparing every frame with the recording.

        Frames are numbered 0..n_frames: frame i is the state before recorded action i (what the
        dataset's frame i observed), frame n_frames the state after the last action. Rendered frames go
        to ``on_frame(index, rgb)``; ``render_frames`` limits rendering to those indices (None: all).
        """
        ep, env = self.ep, self.env
        stats = ReplayStats(recorded_success=bool(ep.success[-1]) if ep.success is not None else None)

        def emit(i: int) -> None:
            if on_frame is not None and (render_frames is None or i in render_frames):
                on_frame(i, self.render())

        obs, info = env.reset(seed=ep.seed)
        for i, action in enumerate(ep.actions):
            dev = float(np.max(np.abs(obs["agent_pos"] - ep.states[i])))
            stats.max_state_dev = max(stats.max_state_dev, dev)
            if ep.env_states is not None:
                env_dev = float(np.max(np.abs(obs["environment_state"] - ep.env_states[i]), initial=0.0))
                stats.max_env_state_dev = max(stats.max_env_state_dev, env_dev)
                dev = max(dev, env_dev)
            if dev > tolerance and stats.first_drift_frame is None:
                stats.first_drift_frame = i
            emit(i)
            obs, _, _, _, info = env.step(action)
            stats.replayed_success = bool(info["is_success"])
        emit(ep.n_frames)
        stats.frames = ep.n_frames + 1
        stats.final_info = info
        return stats


# ---------------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------------


def check_output(path: Path, suffix: str, flag: str) -> None:
    """ReplayError unless ``path`` is a ``suffix`` file name that can be written (parents may be made)."""
    path = Path(path)
    if path.suffix.lower() != suffix:
        raise ReplayError(f"{flag} {path} must end in {suffix}")
    if path.is_dir():
        raise ReplayError(f"{flag} {path} is a directory")
    check_writable(path.parent, flag, ReplayError)


@contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it on success and is removed on failure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


class Mp4Writer:
    """Streams RGB frames into an H.264 mp4 (PyAV); odd sizes are cropped to even (yuv420p)."""

    def __init__(self, path: Path, fps: int, height: int, width: int) -> None:
        import av

        self._container = av.open(str(path), mode="w")
        self._stream = self._container.add_stream("libx264", rate=fps)
        self._stream.height, self._stream.width = height - height % 2, width - width % 2
        self._stream.pix_fmt = "yuv420p"
        # visually lossless and fast: a demo viewer, not an archive
        self._stream.options = {"crf": "18", "preset": "veryfast"}

    def write(self, rgb: np.ndarray) -> None:
        import av

        h, w = self._stream.height, self._stream.width
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb[:h, :w]), format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()


def sheet_indices(n_frames: int, k: int) -> list[int]:
    """``k`` frame indices spread evenly over 0..n_frames (both ends included)."""
    if k < 1:
        raise ReplayError(f"--frames must be at least 1, got {k}")
    k = min(k, n_frames + 1)
    if k == 1:
        return [0]
    return sorted({round(j * n_frames / (k - 1)) for j in range(k)})


def contact_sheet(frames: dict[int, np.ndarray], fps: int, columns: int | None = None) -> np.ndarray:
    """Tiles of the frames in index order, each labelled with its frame index and time, as one image."""
    from PIL import Image, ImageDraw, ImageFont

    order = sorted(frames)
    h, w = frames[order[0]].shape[:2]
    cols = columns or min(len(order), 4)
    rows = math.ceil(len(order) / cols)
    pad, label_h = 4, 16
    sheet = Image.new("RGB", (cols * (w + pad) + pad, rows * (h + label_h + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(size=12)
    for n, i in enumerate(order):
        x = pad + (n % cols) * (w + pad)
        y = pad + (n // cols) * (h + label_h + pad)
        draw.text((x, y + 1), f"frame {i}  t={i / fps:.2f} s", fill="black", font=font)
        sheet.paste(Image.fromarray(frames[i]), (x, y + label_h))
    return np.asarray(sheet)


@dataclass
class ReplayOutputs:
    """What ``render_episode`` wrote, with the replay's statistics."""

    stats: ReplayStats
    camera: str
    size: tuple[int, int]
    video: Path | None = None
    sheet: Path | None = None


def render_episode(
    ep: RecordedEpisode,
    out: Path | None = None,
    sheet: Path | None = None,
    camera: str | None = None,
    size: tuple[int, int] | None = None,
    sheet_frames: int = 8,
) -> ReplayOutputs:
    """Replay ``ep`` once into an mp4 (``out``) and / or a PNG contact sheet of ``sheet_frames`` frames.

    Files appear complete or not at all (written beside the target and renamed into place).
    """
    from PIL import Image

    if out is None and sheet is None:
        raise ReplayError("nothing to write: give --out FILE.mp4 and / or --sheet FILE.png")
    if out is not None:
        check_output(out, ".mp4", "--out")
    if sheet is not None:
        check_output(sheet, ".png", "--sheet")
    picks = set(sheet_indices(ep.n_frames, sheet_frames)) if sheet is not None else set()
    tiles: dict[int, np.ndarray] = {}
    with Replay(ep, camera, size) as rp, _atomic(out) if out is not None else nullcontext() as tmp:
        writer = Mp4Writer(tmp, ep.fps, *rp.size) if tmp is not None else None

        def on_frame(i: int, rgb: np.ndarray) -> None:
            if writer is not None:
                writer.write(rgb)
            if i in picks:
                tiles[i] = rgb

        try:
            stats = rp.run(on_frame, render_frames=None if writer is not None else picks)
        finally:
            if writer is not None:
                writer.close()
        if sheet is not None:
            with _atomic(sheet) as sheet_tmp:
                Image.fromarray(contact_sheet(tiles, ep.fps)).save(sheet_tmp, format="PNG")
    return ReplayOutputs(stats=stats, camera=rp.camera, size=rp.size, video=out, sheet=sheet)


def open_lerobot_viewer(root: Path, episode: int) -> None:
    """Open lerobot's dataset viewer (rerun) on one episode; ReplayError naming the package if missing."""
    import importlib.util

    if importlib.util.find_spec("rerun") is None:
        raise ReplayError("--viewer lerobot needs the rerun viewer: pip install rerun-sdk")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.scripts.lerobot_dataset_viz import visualize_dataset

    from bimanual.constants import VIDEO_BACKEND

    load_episode(root, episode)  # the same one-line errors as a replay for a bad root or episode
    repo_id = f"{Path(root).parent.name}/{Path(root).name}"
    dataset = LeRobotDataset(repo_id, root=root, episodes=[episode], video_backend=VIDEO_BACKEND)
    visualize_dataset(dataset, episode_index=episode, num_workers=0)
