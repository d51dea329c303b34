"""Record scripted-expert demonstrations into a LeRobotDataset v3, crash-safely and in parallel.

How a run survives ``kill -9``: every kept episode is written by a worker process into its own small
LeRobotDataset (a *shard*), finalized, then renamed into place; the main process merges finished
shards into the dataset at ``root`` with lerobot's ``aggregate_datasets``, writing the merged copy
beside it and swapping it in with renames. A merged dataset carries ``meta/bimanual_record.json``
(episode seeds, merged shard ids), so a merge interrupted at any point is finished or undone by the
next run on the same root, and a finished shard is never merged twice nor lost. Upstream lerobot
keeps a whole recording session unfinalized until the end and loses it on a hard kill.

Layout next to ``root`` while recording: ``.<name>.bimanual/`` with ``lock``, ``shards/``,
``merging/`` and ``previous/``; it is removed when a run ends cleanly.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import multiprocessing as mp
import os
import queue
import re
import shutil
import signal
import time
import traceback
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.constants import (
    ACTION,
    DEFAULT_DATASETS_DIR,
    EPISODE_SEED,
    EVAL_SEED_START,
    OBS_ENV_STATE,
    OBS_STATE,
    RECORD_META_FILE,
    REWARD,
    SUCCESS,
    image_key,
)
from bimanual.features import comparable, dataset_features
from bimanual.paths import nearest_existing, write_error

REPO_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")
VCODECS = ("h264", "libsvtav1")


class RecordError(Exception):
    """A bad recording request or an unusable output location (reported as a one-line error)."""


@dataclass(frozen=True)
class RecordConfig:
    """One recording run. ``root`` is the dataset directory itself (lerobot's ``root``)."""

    task: str
    repo_id: str
    episodes: int
    root: Path | None = None
    workers: int = 1
    cameras: tuple[str, ...] = ("top", "left_wrist", "right_wrist")
    image_size: tuple[int, int] = (240, 320)
    seed: int | None = None
    keep_failed: bool = False
    noise_m: float = 0.0
    vcodec: str = "h264"
    merge_every_s: float = 30.0
    max_attempts: int | None = None
    task_options: dict[str, Any] = field(default_factory=dict)

    @property
    def dataset_root(self) -> Path:
        return Path(self.root) if self.root is not None else Path(DEFAULT_DATASETS_DIR) / self.repo_id

    def validate(self) -> None:
        """Raise RecordError for any bad value, before anything touches the disk."""
        from sim_tasks import TASKS

        if self.task not in TASKS:
            raise RecordError(f"unknown task {self.task!r} (known: {', '.join(TASKS.names())})")
        if self.episodes < 1:
            raise RecordError(f"--episodes must be at least 1, got {self.episodes}")
        if self.workers < 1:
            raise RecordError(f"--workers must be at least 1, got {self.workers}")
        if not REPO_ID_RE.match(self.repo_id):
            raise RecordError(f"--repo-id must look like ORG/NAME, got {self.repo_id!r}")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise RecordError(f"--image-size must be two positive integers HxW, got {self.image_size}")
        if self.seed is not None and not 0 <= self.seed < EVAL_SEED_START:
            raise RecordError(f"--seed must be in [0, {EVAL_SEED_START}) (higher seeds are for evaluation)")
        if self.noise_m < 0:
            raise RecordError(f"--noise must be >= 0, got {self.noise_m}")
        if self.vcodec not in VCODECS:
            raise RecordError(f"--vcodec must be one of {', '.join(VCODECS)}, got {self.vcodec!r}")
        if self.max_attempts is not None and self.max_attempts < self.episodes:
            raise RecordError("--max-attempts must be at least --episodes")
        check_root(self.dataset_root)


def check_root(root: Path) -> None:
    """Raise RecordError if ``root`` cannot hold a dataset (a file, not writable, not a dataset)."""
    if root.exists() and not root.is_dir():
        raise RecordError(f"root {root} exists and is not a directory")
    if root.is_dir() and any(root.iterdir()) and not (root / "meta" / "info.json").is_file():
        raise RecordError(
            f"root {root} exists, is not empty and is not a LeRobotDataset; choose another --root"
        )
    probe = nearest_existing(root)
    if not probe.is_dir():
        raise RecordError(f"cannot create root {root}: {probe} is not a directory")
    # The merge swaps copies next to the root, so its parent must take writes too.
    target = root.parent if root.exists() else probe
    reason = write_error(target)
    if reason:
        raise RecordError(f"root {root} is not writable ({target}: {reason})")


@dataclass
class RecordSummary:
    """What a run did; ``dropped`` maps a reason to a count."""

    root: str
    repo_id: str
    kept: int = 0
    attempted: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    kept_seeds: list[int] = field(default_factory=list)
    frames_recorded: int = 0
    total_episodes: int = 0
    recovered_shards: int = 0
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# bookkeeping on disk
# ---------------------------------------------------------------------------------------------


def work_dir(root: Path) -> Path:
    """Sibling directory that holds the lock, shards and merge scratch space of ``root``."""
    return root.parent / f".{root.name}.bimanual"


def read_record_meta(root: Path) -> dict[str, Any]:
    """Our bookkeeping of a dataset (seeds per episode, merged shards); empty if absent."""
    path = root / "meta" / RECORD_META_FILE
    if not path.is_file():
        return {"episode_seeds": [], "shards": [], "next_seed": 0}
    return json.loads(path.read_text())


def _write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths with renameat2(RENAME_EXCHANGE); False where unsupported."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        at_fdcwd, rename_exchange = -100, 2
        ok = libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0
    except (OSError, AttributeError):
        return False
    return ok


def recover(root: Path, wdir: Path) -> None:
    """Finish or undo a merge that a crash interrupted, and drop half-written shards."""
    merging, previous, shards = wdir / "merging", wdir / "previous", wdir / "shards"
    merged_complete = (merging / "meta" / RECORD_META_FILE).is_file()
    if not root.exists():
        if merged_complete:
            os.rename(merging, root)
        elif previous.exists():
            os.rename(previous, root)
    for stale in (merging, previous):
        if stale.exists():
            shutil.rmtree(stale)
    if shards.is_dir():
        done = set(read_record_meta(root)["shards"]) if root.exists() else set()
        for shard in shards.iterdir():
            if shard.name.endswith(".tmp") or shard.name in done:
                shutil.rmtree(shard, ignore_errors=True)


def finished_shards(wdir: Path) -> list[Path]:
    """Complete shards waiting to be merged, oldest first."""
    shards = wdir / "shards"
    if not shards.is_dir():
        return []
    return sorted(
        (p for p in shards.iterdir() if p.is_dir() and not p.name.endswith(".tmp")), key=lambda p: p.name
    )


def merge_shards(root: Path, repo_id: str, shards: list[Path], wdir: Path) -> None:
    """Merge finished shards into ``root`` (created if missing) through a copy and an atomic swap."""
    from lerobot.datasets.aggregate import aggregate_datasets

    if not shards:
        return
    merging, previous = wdir / "merging", wdir / "previous"
    if merging.exists():
        shutil.rmtree(merging)
    meta = read_record_meta(root) if root.exists() else {"episode_seeds": [], "shards": [], "next_seed": 0}
    sources = ([root] if root.exists() else []) + shards
    # lerobot's aggregation draws its own progress bars; keep the recorder's output to one bar.
    with open(os.devnull, "w") as sink, contextlib.redirect_stderr(sink):
        aggregate_datasets(
            repo_ids=[repo_id] * len(sources), aggr_repo_id=repo_id, roots=sources, aggr_root=merging
        )
    seeds = list(meta["episode_seeds"])
    variant: dict[str, Any] = {}
    for shard in shards:
        shard_meta = read_record_meta(shard)
        seeds += shard_meta["episode_seeds"]
        for key in ("task", "task_options"):
            if key in shard_meta:
                variant.setdefault(key, shard_meta[key])
    meta = {
        **variant,
        **meta,
        "episode_seeds": seeds,
        "shards": list(meta["shards"]) + [s.name for s in shards],
        "next_seed": max([meta.get("next_seed", 0), *(s + 1 for s in seeds)]),
    }
    # The marker is written last: a merged copy without it is incomplete and is discarded on recovery.
    _write_json_atomic(merging / "meta" / RECORD_META_FILE, meta)
    _fsync_dir(merging / "meta")
    if root.exists():
        if not _exchange(merging, root):
            os.rename(root, previous)
            os.rename(merging, root)
        else:
            os.rename(merging, previous)  # after the exchange, "merging" holds the old copy
    else:
        os.rename(merging, root)
    _fsync_dir(root.parent)
    if previous.exists():
        shutil.rmtree(previous)
    for shard in shards:
        shutil.rmtree(shard, ignore_errors=True)


@contextlib.contextmanager
def locked(wdir: Path):
    """Hold an exclusive lock on ``wdir`` (one recorder per root at a time)."""
    wdir.mkdir(parents=True, exist_ok=True)
    fh = open(wdir / "lock", "w")  # noqa: SIM115 - held for the whole run
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise RecordError(f"another bimanual-record is writing to {wdir.parent}") from None
    try:
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


# ---------------------------------------------------------------------------------------------
# episodes (run inside worker processes)
# ---------------------------------------------------------------------------------------------


@dataclass
class Rollout:
    """An expert episode run without rendering: its actions and how it ended."""

    seed: int
    actions: list[np.ndarray]
    success: bool
    unstable: str | None
    info: dict[str, Any]


def expert_rollout(env, expert_cls, seed: int, noise_m: float) -> Rollout:
    """Run the task's expert for one episode on a state-only env."""
    obs, info = env.reset(seed=seed)
    expert = expert_cls(env, noise_m=noise_m)
    expert.reset(env.np_random)
    actions: list[np.ndarray] = []
    ever_success = False
    unstable = None
    for _ in range(env.episode_steps):
        action = expert.act(obs)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        ever_success |= bool(info["is_success"])
        if info["physics_unstable"]:
            unstable = info.get("physics_error", "physics unstable")
            break
        if terminated or truncated:
            break
    return Rollout(seed, actions, bool(info["is_success"]) and unstable is None, unstable, info)


def drop_reason(r: Rollout) -> str:
    if r.unstable:
        return f"physics unstable ({r.unstable})"
    tags = ",".join(r.info.get("failure_tags", [])) or "no tag"
    return f"expert failed (final stage {r.info.get('stage', '?')}, {tags})"


def write_episode_shard(
    env, rollout: Rollout, repo_id: str, shard_dir: Path, vcodec: str, task_options: dict[str, Any]
) -> int:
    """Replay a rollout with rendering into a new one-episode LeRobotDataset; returns its frame count.

    ``task_options`` (the task config overrides the env was built with) go into the shard's record
    metadata, so that training and evaluation rebuild the same task variant.
    """
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    tmp = shard_dir.with_name(shard_dir.name + ".tmp")
    features = dataset_features(env)
    ds = LeRobotDataset.create(
        repo_id=repo_id,
        fps=round(1.0 / env.control_dt),
        features=features,
        root=tmp,
        robot_type=env.embodiment.name,
        use_videos=bool(env.cameras),
        rgb_encoder=RGBEncoderConfig(vcodec=vcodec),
        streaming_encoding=bool(env.cameras),
    )
    obs, _ = env.reset(seed=rollout.seed)
    success = False
    for action in rollout.actions:
        next_obs, reward, _, _, info = env.step(action)
        success = bool(info["is_success"])
        frame = {
            OBS_STATE: obs["agent_pos"],
            OBS_ENV_STATE: obs["environment_state"],
            ACTION: np.asarray(action, dtype=np.float32),
            REWARD: np.array([reward], dtype=np.float32),
            SUCCESS: np.array([success]),
            EPISODE_SEED: np.array([rollout.seed], dtype=np.int64),
            "task": env.task_description,
        }
        for cam in env.cameras:
            frame[image_key(cam)] = obs["pixels"][cam]
        ds.add_frame(frame)
        obs = next_obs
    if success != rollout.success:
        ds.finalize()
        shutil.rmtree(tmp, ignore_errors=True)
        raise RuntimeError(
            f"seed {rollout.seed}: replay diverged from the expert run (non-deterministic physics)"
        )
    ds.save_episode()
    ds.finalize()
    _write_json_atomic(
        tmp / "meta" / RECORD_META_FILE,
        {
            "episode_seeds": [rollout.seed],
            "shards": [],
            "next_seed": rollout.seed + 1,
            "task": env.task.name,
            "task_options": dict(task_options),
        },
    )
    os.rename(tmp, shard_dir)
    return len(rollout.actions)


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM this worker when the recorder dies (even by SIGKILL)."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _worker(cfg: dict[str, Any], shard_root: str, run_id: str, tasks: mp.Queue, results: mp.Queue) -> None:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    import logging

    logging.disable(logging.WARNING)
    import warnings

    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    from bimanual.runtime import quiet_ffmpeg

    quiet_ffmpeg()
    from sim_tasks import EXPERTS
    from sim_tasks.env import BimanualEnv

    try:
        options = cfg["task_options"]
        dry = BimanualEnv(cfg["task"], obs_type="state", task_options=options)
        if cfg["cameras"]:
            rec = BimanualEnv(
                cfg["task"],
                obs_type="pixels_agent_pos",
                cameras=cfg["cameras"],
                image_size=cfg["image_size"],
                task_options=options,
            )
        else:
            rec = dry
        expert_cls = EXPERTS.get(cfg["task"])
    except Exception as exc:  # report set-up failures instead of dying silently
        results.put(("fatal", None, f"{type(exc).__name__}: {exc}"))
        return
    parent = os.getppid()
    while True:
        try:
            seed = tasks.get(timeout=1.0)
        except queue.Empty:
            if os.getppid() != parent:
                return
            continue
        if seed is None:
            return
        try:
            rollout = expert_rollout(dry, expert_cls, seed, cfg["noise_m"])
            if not rollout.success and not cfg["keep_failed"]:
                results.put(("dropped", seed, drop_reason(rollout)))
                continue
            shard = Path(shard_root) / f"{run_id}-{seed:07d}"
            n = write_episode_shard(rec, rollout, cfg["repo_id"], shard, cfg["vcodec"], cfg["task_options"])
            results.put(("kept", seed, {"frames": n, "success": rollout.success}))
        except Exception:
            results.put(("error", seed, traceback.format_exc(limit=4)))


# ---------------------------------------------------------------------------------------------
# the recording run (main process)
# ---------------------------------------------------------------------------------------------


def probe_features(cfg: RecordConfig) -> dict[str, dict[str, Any]]:
    """Features the run will write (builds the env once, renders nothing); RecordError on bad options.

    The expert is built once on it too, so that an option the expert refuses (``--noise`` for one that
    takes none) fails here with one line, not in every worker.
    """
    from sim_tasks import EXPERTS
    from sim_tasks.env import BimanualEnv

    try:
        env = BimanualEnv(
            cfg.task,
            obs_type="pixels_agent_pos" if cfg.cameras else "state",
            cameras=cfg.cameras,
            image_size=cfg.image_size,
            task_options=cfg.task_options,
        )
        EXPERTS.get(cfg.task)(env, noise_m=cfg.noise_m)
    except (ValueError, TypeError) as exc:
        raise RecordError(str(exc)) from None
    try:
        return dataset_features(env)
    finally:
        env.close()


def check_compatible(root: Path, features: dict[str, dict[str, Any]]) -> None:
    """RecordError if ``root`` holds a dataset whose features differ from this run's."""
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        return
    info = json.loads(info_path.read_text())
    have, want = comparable(info["features"]), comparable(features)
    if have != want:
        diff = sorted(set(have.items()) ^ set(want.items()))
        keys = sorted({k for k, _ in diff})
        raise RecordError(
            f"root {root} holds a dataset with other features ({', '.join(keys)} differ); "
            "record it with the same task, cameras and image size, or choose another --root"
        )


def check_same_variant(root: Path, meta: dict[str, Any], cfg: RecordConfig) -> None:
    """RecordError if ``root`` was recorded for another task or other task options than this run's."""
    if "task" in meta and meta["task"] != cfg.task:
        raise RecordError(
            f"root {root} holds {meta['task']!r} demos, not {cfg.task!r}; choose another --root"
        )
    have = meta.get("task_options")
    if have is not None and have != json.loads(json.dumps(cfg.task_options)):
        raise RecordError(
            f"root {root} was recorded with task options {json.dumps(have, sort_keys=True)}, this run asks "
            f"for {json.dumps(cfg.task_options, sort_keys=True)}; choose another --root"
        )


def record(cfg: RecordConfig, progress: bool = True, log=print) -> RecordSummary:
    """Record ``cfg.episodes`` kept episodes into ``cfg.dataset_root`` (appending to what is there)."""
    from tqdm import tqdm

    cfg.validate()
    features = probe_features(cfg)
    root = cfg.dataset_root
    check_compatible(root, features)
    wdir = work_dir(root)
    start = time.monotonic()
    summary = RecordSummary(root=str(root), repo_id=cfg.repo_id)
    root.parent.mkdir(parents=True, exist_ok=True)
    with locked(wdir):
        recover(root, wdir)
        leftovers = finished_shards(wdir)
        if leftovers:
            for shard in leftovers:
                check_compatible(shard, features)
            merge_shards(root, cfg.repo_id, leftovers, wdir)
            summary.recovered_shards = len(leftovers)
            log(f"recovered {len(leftovers)} finished episode(s) of an interrupted run into {root}")
        meta = read_record_meta(root)
        check_same_variant(root, meta, cfg)
        used = set(meta["episode_seeds"])
        next_seed = cfg.seed if cfg.seed is not None else int(meta.get("next_seed", 0))

        def seeds():
            s = next_seed
            while s < EVAL_SEED_START:
                if s not in used:
                    yield s
                s += 1

        seed_iter = seeds()
        shard_root = wdir / "shards"
        shard_root.mkdir(exist_ok=True)
        run_id = time.strftime("%Y%m%d%H%M%S") + f"-{os.getpid()}"
        max_attempts = cfg.max_attempts or (3 * cfg.episodes + 10)
        payload = {
            "task": cfg.task,
            "repo_id": cfg.repo_id,
            "cameras": list(cfg.cameras),
            "image_size": list(cfg.image_size),
            "noise_m": cfg.noise_m,
            "keep_failed": cfg.keep_failed,
            "vcodec": cfg.vcodec,
            "task_options": dict(cfg.task_options),
        }
        ctx = mp.get_context("spawn")
        tasks: mp.Queue = ctx.Queue()
        results: mp.Queue = ctx.Queue()
        n_workers = min(cfg.workers, cfg.episodes)
        procs = [
            ctx.Process(target=_worker, args=(payload, str(shard_root), run_id, tasks, results), daemon=True)
            for _ in range(n_workers)
        ]
        for p in procs:
            p.start()
        in_flight = 0
        dropped: Counter[str] = Counter()
        errors: list[str] = []
        bar = tqdm(total=cfg.episodes, desc=f"recording {cfg.task}", unit="ep", disable=not progress)
        last_merge = time.monotonic()

        def dispatch() -> None:
            nonlocal in_flight
            while (
                summary.kept + in_flight < cfg.episodes
                and in_flight < 2 * n_workers
                and summary.attempted + in_flight < max_attempts
            ):
                tasks.put(next(seed_iter))
                in_flight += 1

        try:
            dispatch()
            while in_flight > 0:
                try:
                    kind, seed, data = results.get(timeout=1.0)
                except queue.Empty:
                    if not any(p.is_alive() for p in procs):
                        raise RecordError("all recording workers died unexpectedly") from None
                    continue
                if kind == "fatal":
                    raise RecordError(f"recording worker failed to start: {data}")
                in_flight -= 1
                summary.attempted += 1
                if kind == "kept":
                    summary.kept += 1
                    summary.kept_seeds.append(seed)
                    summary.frames_recorded += data["frames"]
                    bar.update(1)
                elif kind == "dropped":
                    dropped[data] += 1
                else:
                    dropped["error"] += 1
                    errors.append(f"seed {seed}: {data.strip().splitlines()[-1]}")
                    if len(errors) >= max(3, cfg.episodes):
                        raise RecordError(f"too many episode errors; last: {errors[-1]}")
                bar.set_postfix(dropped=sum(dropped.values()))
                if time.monotonic() - last_merge >= cfg.merge_every_s:
                    merge_shards(root, cfg.repo_id, finished_shards(wdir), wdir)
                    last_merge = time.monotonic()
                dispatch()
        finally:
            bar.close()
            for _ in procs:
                tasks.put(None)
            for p in procs:
                p.join(timeout=10)
                if p.is_alive():
                    p.terminate()
            # Whatever finished is kept, also after Ctrl-C or an error.
            merge_shards(root, cfg.repo_id, finished_shards(wdir), wdir)
            summary.dropped = dict(dropped)
            summary.elapsed_s = time.monotonic() - start
        for line in errors[:5]:
            log(f"episode error: {line}")
    with contextlib.suppress(OSError):
        shutil.rmtree(wdir / "shards")
        (wdir / "lock").unlink()
        wdir.rmdir()
    if root.exists():
        info = json.loads((root / "meta" / "info.json").read_text())
        summary.total_episodes = int(info["total_episodes"])
    return summary
