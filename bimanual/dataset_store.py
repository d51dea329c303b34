"""The crash-safe store behind bimanual-record: shards, the lock, merges, recovery and the atomic swap.

How a dataset survives ``kill -9``: every kept episode is written by a worker process into its own small
LeRobotDataset (a *shard*, :func:`shard_writer`), finalized, then renamed into place; the main process
merges finished shards into the dataset at ``root`` with lerobot's ``aggregate_datasets``
(:func:`merge_shards`), writing the merged copy beside it and swapping it in with renames. A merged
dataset carries ``meta/bimanual_record.json`` (episode seeds, merged shard ids), so a merge interrupted at
any point is finished or undone by the next run on the same root (:func:`recover`), and a finished shard
is never merged twice nor lost. Upstream lerobot keeps a whole recording session unfinalized until the
end and loses it on a hard kill.

Layout next to ``root`` while recording: ``.<name>.bimanual/`` (:func:`work_dir`) with ``lock``,
``shards/``, ``merging/``, ``previous/`` (and ``ray/``, the Ray executor's); :func:`discard_scratch`
removes it when a run ends.

``meta/bimanual_record.json`` is read and written by :func:`read_record_meta` and
:func:`write_record_meta` only.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bimanual.artifacts import ArtifactError, RecordMeta
from bimanual.constants import EVAL_SEED_START, RECORD_META_FILE
from bimanual.errors import StageError
from bimanual.features import comparable
from bimanual.paths import exclusive_lock, nearest_existing, write_error

#: errno values that mean "the disk (or the user's quota) is full"
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class StoreError(StageError):
    """A dataset root that cannot be used as asked: foreign, damaged, incompatible, locked, not writable."""


# ---------------------------------------------------------------------------------------------
# record metadata (the only two functions that touch meta/bimanual_record.json)
# ---------------------------------------------------------------------------------------------


def read_record_meta(root: Path) -> dict[str, Any]:
    """Our bookkeeping of a dataset or shard (seeds per episode, merged shards, task variant).

    Read through the typed contract (``bimanual.artifacts.RecordMeta``: validated, schema-versioned);
    a dataset without the file (or a root without a dataset) gives empty bookkeeping; an unreadable or
    malformed file is a StoreError naming it.
    """
    try:
        return RecordMeta.read(Path(root)).to_dict()
    except ArtifactError as exc:
        raise StoreError(f"dataset at {root} is damaged: {_first_line(exc)}") from None


def write_record_meta(root: Path, meta: dict[str, Any]) -> None:
    """Write the bookkeeping of the dataset or shard at ``root`` atomically (a rename over the old file)."""
    RecordMeta.from_dict(meta, RecordMeta.path(root)).write(Path(root))


# ---------------------------------------------------------------------------------------------
# the root and its state
# ---------------------------------------------------------------------------------------------


def work_dir(root: Path) -> Path:
    """Sibling directory that holds the lock, shards and merge scratch space of ``root``."""
    root = Path(root)
    return root.parent / f".{root.name}.bimanual"


def has_dataset(root: Path) -> bool:
    """Whether ``root`` holds a (finalized) dataset; a missing or empty directory holds none."""
    return (Path(root) / "meta" / "info.json").is_file()


def total_episodes(root: Path) -> int:
    """Episodes in the dataset at ``root`` (0 where there is none)."""
    if not has_dataset(root):
        return 0
    return int(json.loads((Path(root) / "meta" / "info.json").read_text())["total_episodes"])


def check_root(root: Path) -> None:
    """StoreError if ``root`` cannot hold a dataset (a file, not writable, something else than a dataset).

    A missing root or an empty directory (as left by a failed ``LeRobotDataset(...)`` load) is a new
    dataset.
    """
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise StoreError(f"root {root} exists and is not a directory")
    if root.is_dir() and any(root.iterdir()) and not has_dataset(root):
        raise StoreError(
            f"root {root} exists, is not empty and is not a LeRobotDataset; choose another --root"
        )
    probe = nearest_existing(root)
    if not probe.is_dir():
        raise StoreError(f"cannot create root {root}: {probe} is not a directory")
    # The merge swaps copies next to the root, so its parent must take writes too.
    target = root.parent if root.exists() else probe
    reason = write_error(target)
    if reason:
        raise StoreError(f"root {root} is not writable ({target}: {reason})")


def check_compatible(root: Path, features: dict[str, dict[str, Any]]) -> None:
    """StoreError if ``root`` holds a dataset whose features differ from ``features``."""
    if not has_dataset(root):
        return
    info = json.loads((Path(root) / "meta" / "info.json").read_text())
    have, want = comparable(info["features"]), comparable(features)
    if have != want:
        diff = sorted(set(have.items()) ^ set(want.items()))
        keys = sorted({k for k, _ in diff})
        raise StoreError(
            f"root {root} holds a dataset with other features ({', '.join(keys)} differ); "
            "record it with the same task, cameras and image size, or choose another --root"
        )


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def find_damage(root: Path) -> str | None:
    """The first damaged or missing file of the dataset at ``root`` and what is wrong (None: intact).

    Checks what appending to or loading the dataset would read: ``meta/info.json``, the tasks and
    episode tables, every data file the episodes point to (readable, rows adding up to the frame
    count) and every video file (present and opening as a video). Footers and headers only: fast.
    """
    import av
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)

    def rel(path: Path) -> str:
        return str(path.relative_to(root))

    info_path = root / "meta" / "info.json"
    try:
        info = json.loads(info_path.read_text())
        features, n_frames = info["features"], int(info["total_frames"])
        data_tpl, video_tpl = info["data_path"], info.get("video_path")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"{rel(info_path)} is not a readable dataset description ({_first_line(exc)})"
    video_keys = [k for k, ft in features.items() if ft.get("dtype") == "video"]

    def unreadable_parquet(path: Path) -> str | None:
        if not path.is_file():
            return f"{rel(path)} is missing"
        try:
            pq.read_metadata(path)
        except (OSError, pa.ArrowException) as exc:
            return f"{rel(path)} is not a readable parquet file ({_first_line(exc)})"
        return None

    try:
        read_record_meta(root)
    except StoreError:
        return f"meta/{RECORD_META_FILE} is not readable JSON"
    tasks = root / "meta" / "tasks.parquet"
    if why := unreadable_parquet(tasks):
        return why
    episode_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not episode_files and int(info.get("total_episodes", 0)) > 0:
        return f"{rel(root / 'meta' / 'episodes')} is missing"
    data_files: set[tuple[int, int]] = set()
    video_files: set[tuple[str, int, int]] = set()
    for path in episode_files:
        if why := unreadable_parquet(path):
            return why
        columns = ["data/chunk_index", "data/file_index"]
        columns += [f"videos/{k}/{c}" for k in video_keys for c in ("chunk_index", "file_index")]
        try:
            table = pq.read_table(path, columns=columns).to_pydict()
        except (OSError, KeyError, pa.ArrowException) as exc:
            return f"{rel(path)} is not a readable episode table ({_first_line(exc)})"
        data_files |= set(zip(table["data/chunk_index"], table["data/file_index"], strict=True))
        for k in video_keys:
            chunks, files = table[f"videos/{k}/chunk_index"], table[f"videos/{k}/file_index"]
            video_files |= {(k, c, f) for c, f in zip(chunks, files, strict=True)}
    rows = 0
    for chunk, file in sorted(data_files):
        path = root / data_tpl.format(chunk_index=chunk, file_index=file)
        if why := unreadable_parquet(path):
            return why
        rows += pq.read_metadata(path).num_rows
    if data_files and rows != n_frames:
        return f"data/ holds {rows} frames, meta/info.json says {n_frames} (a data file was cut short)"
    for key, chunk, file in sorted(video_files):
        path = root / video_tpl.format(video_key=key, chunk_index=chunk, file_index=file)
        if not path.is_file():
            return f"{rel(path)} is missing"
        try:
            with av.open(str(path)) as container:
                if not container.streams.video:
                    return f"{rel(path)} holds no video stream"
        except (OSError, av.FFmpegError) as exc:
            return f"{rel(path)} is not a readable video ({_first_line(exc)})"
    return None


def check_intact(root: Path) -> None:
    """StoreError naming the damaged file if the dataset at ``root`` is damaged (nothing for a new root)."""
    if not has_dataset(root):
        return
    why = find_damage(root)
    if why:
        raise StoreError(f"dataset at {root} is damaged: {why}; restore or move it, or choose another --root")


# ---------------------------------------------------------------------------------------------
# file system helpers
# ---------------------------------------------------------------------------------------------


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` is (or was caused by) a full disk or an exhausted quota.

    Some writers (pyarrow, PyAV) raise errors without an errno that only say so in their message.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            return True
        if any(os.strerror(code) in str(exc) for code in DISK_FULL_ERRNOS):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def current_umask() -> int:
    """The process umask, read without changing it where Linux tells it (``/proc/self/status``)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def fix_permissions(tree: Path) -> None:
    """Give every file and directory under ``tree`` the mode a plain create would (0644 / 0755 under 022).

    lerobot encodes and concatenates videos in ``tempfile`` files (mode 0600) and moves them into the
    dataset, so without this another user of a shared directory reads the parquet files but not a video.
    """
    mask = current_umask()
    file_mode, dir_mode = 0o666 & ~mask, 0o777 & ~mask
    tree = Path(tree)
    os.chmod(tree, dir_mode)
    for dirpath, dirnames, filenames in os.walk(tree):
        for name in dirnames:
            os.chmod(os.path.join(dirpath, name), dir_mode)
        for name in filenames:
            os.chmod(os.path.join(dirpath, name), file_mode)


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


@contextlib.contextmanager
def offline_hub() -> Iterator[None]:
    """Keep lerobot off the network for the duration (it asks the Hub about a root it cannot read).

    huggingface_hub reads its offline flag at request time, so this holds even when ``HF_HUB_OFFLINE``
    was unset when it was imported.
    """
    from huggingface_hub import constants

    before = constants.HF_HUB_OFFLINE
    constants.HF_HUB_OFFLINE = True
    try:
        yield
    finally:
        constants.HF_HUB_OFFLINE = before


# ---------------------------------------------------------------------------------------------
# the lock, recovery, shards, merges
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold an exclusive lock on the dataset ``root`` (in its work dir): one recorder per root at a time."""
    with exclusive_lock(work_dir(root) / "lock", f"another bimanual-record is writing to {root}", StoreError):
        yield


def recover(root: Path, wdir: Path) -> None:
    """Finish or undo a merge that a crash interrupted, and drop half-written shards."""
    merging, previous, shards = wdir / "merging", wdir / "previous", wdir / "shards"
    merged_complete = (merging / "meta" / RECORD_META_FILE).is_file()
    if not has_dataset(root):
        with contextlib.suppress(OSError):
            root.rmdir()  # an empty directory stands for "no dataset yet"
        if not root.exists():
            if merged_complete:
                os.rename(merging, root)
            elif previous.exists():
                os.rename(previous, root)
    for stale in (merging, previous):
        if stale.exists():
            shutil.rmtree(stale)
    if shards.is_dir():
        done = set(read_record_meta(root)["shards"])
        for shard in shards.iterdir():
            if shard.name.endswith(".tmp") or shard.name in done:
                shutil.rmtree(shard, ignore_errors=True)


def shard_name(run_id: str, seed: int) -> str:
    """Directory name of the shard holding episode ``seed`` of run ``run_id`` (sorts by run, then seed)."""
    return f"{run_id}-{seed:07d}"


def shard_seed(shard: Path) -> int:
    """The episode seed a shard holds, read from its name (see :func:`shard_name`)."""
    return int(Path(shard).name.rsplit("-", 1)[1])


def finished_shards(wdir: Path) -> list[Path]:
    """Complete shards waiting to be merged, in run order and, within a run, by seed."""
    shards = wdir / "shards"
    if not shards.is_dir():
        return []
    return sorted(
        (p for p in shards.iterdir() if p.is_dir() and not p.name.endswith(".tmp")), key=lambda p: p.name
    )


def shard_frames(shard: Path) -> int:
    """Frames in a finished shard."""
    return int(json.loads((Path(shard) / "meta" / "info.json").read_text())["total_frames"])


@contextlib.contextmanager
def shard_writer(
    shard_dir: Path, *, vcodec: str, record_meta: dict[str, Any], **dataset: Any
) -> Iterator[Any]:
    """A new one-episode LeRobotDataset to fill; it becomes the shard ``shard_dir`` when the block ends.

    ``dataset`` is what ``LeRobotDataset.create`` is told the data is (``repo_id``, ``fps``, ``features``,
    ``robot_type``), passed through as given; the shard chooses where it lives and how its cameras are
    encoded (``vcodec``, streamed while recording where the features hold videos). The caller adds frames
    and saves the episode; on a clean exit the dataset is finalized, gets its ``record_meta`` and readable
    file modes, and is renamed into place (a shard exists whole or not at all). On an error its scratch
    copy is removed and the error propagates.
    """
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    tmp = shard_dir.with_name(shard_dir.name + ".tmp")
    if tmp.exists():  # left by a worker that died on this episode
        shutil.rmtree(tmp)
    videos = any(ft["dtype"] == "video" for ft in dataset["features"].values())
    encoder = RGBEncoderConfig(vcodec=vcodec)
    ds = LeRobotDataset.create(
        root=tmp, use_videos=videos, rgb_encoder=encoder, streaming_encoding=videos, **dataset
    )
    try:
        yield ds
        ds.finalize()
        write_record_meta(tmp, record_meta)
        fix_permissions(tmp)
        os.rename(tmp, shard_dir)
    except BaseException:
        with contextlib.suppress(Exception):
            ds.finalize()  # closes the parquet writer and video encoders before the files go
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _fix_bookkeeping_stats(root: Path) -> None:
    """Recompute the dataset-wide stats of the index columns from the merged data.

    lerobot 0.6.1's ``aggregate_datasets`` shifts ``episode_index`` and ``index`` in the data and in the
    per-episode stats, but builds ``meta/stats.json`` from the sources' own stats, so a merge of
    one-episode shards says ``episode_index`` min = max = 0 and ``index`` spans one episode (upstream
    huggingface/lerobot#3508; the fix of the global stats, #4399, is not in 0.6.1). ``task_index`` is
    relabeled by the merge the same way (#3788).
    """
    import numpy as np
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import get_feature_stats

    stats_path = root / "meta" / "stats.json"
    if not stats_path.is_file():
        return
    stats = json.loads(stats_path.read_text())
    keys = [k for k in ("episode_index", "index", "task_index") if k in stats]
    if not keys:
        return
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    columns = {k: np.concatenate([pq.read_table(f, columns=[k])[k].to_numpy() for f in files]) for k in keys}
    for key, values in columns.items():
        fresh = get_feature_stats(values.astype(np.float64).reshape(-1, 1), axis=0, keepdims=True)
        for stat, value in fresh.items():
            if stat in stats[key]:
                stats[key][stat] = np.asarray(value).reshape(-1).tolist()
    stats_path.write_text(json.dumps(stats, indent=4))


def merge_shards(root: Path, repo_id: str, shards: list[Path], wdir: Path) -> None:
    """Merge finished shards into ``root`` (created if missing), in the order given, through a copy and
    an atomic swap.

    On any error (a full disk included) the half-written copy is removed and ``root`` is as it was;
    the shards stay for a later merge.
    """
    if not shards:
        return
    from lerobot.datasets.aggregate import aggregate_datasets

    merging, previous = wdir / "merging", wdir / "previous"
    if merging.exists():
        shutil.rmtree(merging)
    existing = has_dataset(root)
    meta = read_record_meta(root)
    sources = ([root] if existing else []) + list(shards)
    try:
        # lerobot's aggregation draws its own progress bars; keep the recorder's output to one bar.
        with open(os.devnull, "w") as sink, contextlib.redirect_stderr(sink), offline_hub():
            aggregate_datasets(
                repo_ids=[repo_id] * len(sources), aggr_repo_id=repo_id, roots=sources, aggr_root=merging
            )
        _fix_bookkeeping_stats(merging)
        fix_permissions(merging)
        seeds = list(meta["episode_seeds"])
        noise = list(meta.get("episode_action_noise", []))
        rounds = list(meta.get("episode_dagger_round", []))
        variant: dict[str, Any] = {}
        for shard in shards:
            shard_meta = read_record_meta(shard)
            seeds += shard_meta["episode_seeds"]
            noise += shard_meta["episode_action_noise"]
            rounds += shard_meta["episode_dagger_round"]
            for key in ("task", "embodiment", "task_options"):
                if key in shard_meta:
                    variant.setdefault(key, shard_meta[key])
        meta = {
            **variant,
            **meta,
            "episode_seeds": seeds,
            "episode_action_noise": noise,
            "episode_dagger_round": rounds,
            "shards": list(meta["shards"]) + [s.name for s in shards],
            # seeds from the evaluation range up (DAgger rollouts) do not move the recorder's next seed
            "next_seed": max([meta.get("next_seed", 0), *(s + 1 for s in seeds if s < EVAL_SEED_START)]),
        }
        # The marker is written last: a merged copy without it is incomplete and is discarded on recovery.
        write_record_meta(merging, meta)
        _fsync_dir(merging / "meta")
    except BaseException:
        shutil.rmtree(merging, ignore_errors=True)
        raise
    if existing:
        if not _exchange(merging, root):
            os.rename(root, previous)
            os.rename(merging, root)
        else:
            os.rename(merging, previous)  # after the exchange, "merging" holds the old copy
    else:
        with contextlib.suppress(FileNotFoundError):
            root.rmdir()  # an empty directory left where the dataset goes
        os.rename(merging, root)
    _fsync_dir(root.parent)
    if previous.exists():
        shutil.rmtree(previous)
    for shard in shards:
        shutil.rmtree(shard, ignore_errors=True)


def discard_scratch(wdir: Path, keep_finished: bool = True) -> None:
    """Remove a run's scratch space: half-written shards, merge copies, the lock, ``wdir`` itself.

    Finished shards that are not merged yet are kept for the next run (``keep_finished``), unless the
    caller gives them up (a full disk, where they would make the next run fail the same way); ``wdir``
    goes only when nothing is left in it. Call it holding the lock, or after the run let it go.
    """
    if not wdir.is_dir():
        return
    for stale in ("merging", "previous", "ray"):  # ray: the Ray executor's marker and claims
        shutil.rmtree(wdir / stale, ignore_errors=True)
    shards = wdir / "shards"
    if shards.is_dir():
        for shard in shards.iterdir():
            if shard.name.endswith(".tmp") or not keep_finished:
                shutil.rmtree(shard, ignore_errors=True)
        with contextlib.suppress(OSError):
            shards.rmdir()
    with contextlib.suppress(OSError):
        (wdir / "lock").unlink()
        wdir.rmdir()
