"""Record scripted-expert demonstrations into a LeRobotDataset v3, crash-safely and in parallel.

The recorder hands episode seeds to a pool of workers (:mod:`bimanual.executors`: worker processes on
this machine, :mod:`bimanual.record_pool`, or Ray tasks on a cluster), each of which runs the expert,
replays the kept episodes with rendering and writes each into a shard (:mod:`bimanual.record_worker`);
the recorder merges finished shards into the dataset in seed order (:mod:`bimanual.dataset_store` holds
the crash-safe store). A worker that dies (OOM, a renderer segfault, ``kill -9``) is replaced and its
episode redone once (on Ray, by Ray's task retry); Ctrl-C, SIGTERM and SIGHUP stop the workers at once
and keep every finished episode.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import signal
import socket
import statistics
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from bimanual.constants import DAGGER_ROUND, DEFAULT_DATASETS_DIR, EVAL_SEED_START
from bimanual.dataset_store import (
    StoreError,
    check_compatible,
    check_intact,
    check_root,
    discard_scratch,
    find_damage,
    finished_shards,
    has_dataset,
    is_disk_full,
    locked,
    merge_shards,
    read_record_meta,
    recover,
    shard_frames,
    shard_name,
    shard_seed,
    total_episodes,
    work_dir,
)
from bimanual.errors import StageError
from bimanual.executors import EXECUTORS, EpisodePool, Executor, ExecutorError, NodeTally, make_executor
from bimanual.features import dataset_features
from bimanual.paths import repo_id_error
from bimanual.record_pool import WorkerPool, describe_exit, plan_workers

__all__ = [
    "RecordConfig",
    "RecordError",
    "RecordInterrupted",
    "RecordSummary",
    "WorkerPool",
    "plan_workers",
    "read_record_meta",
    "record",
    "work_dir",
]

VCODECS = ("h264", "libsvtav1")
_HOST = socket.gethostname()
#: largest image side: MuJoCo's offscreen buffer and the video encoders take this on every machine here
MAX_IMAGE_SIDE = 4096


class RecordError(StageError):
    """A bad recording request or an unusable output location (reported as a one-line error).

    ``exit_code`` is what the CLI exits with: 2 for a bad request, 1 for a run that failed midway.
    """


@dataclass(frozen=True)
class RecordConfig:
    """One recording run. ``root`` is the dataset directory itself (lerobot's ``root``).

    ``embodiment`` None means the task's first supported embodiment. ``executor`` is where episodes
    run (``local`` worker processes or ``ray`` tasks); ``ray_address`` the Ray cluster's (None: start
    Ray on this machine, with one CPU per worker).

    ``action_noise`` (DART): sigma of the Gaussian noise added to the expert's action before the env
    executes it, per joint in radians (grippers scaled by ``Embodiment.action_noise_scale``); the
    dataset's ``action`` stays the expert's clean label.
    """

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
    action_noise: float = 0.0
    vcodec: str = "h264"
    merge_every_s: float = 30.0
    max_attempts: int | None = None
    task_options: dict[str, Any] = field(default_factory=dict)
    embodiment: str | None = None
    executor: str = "local"
    ray_address: str | None = None

    @property
    def dataset_root(self) -> Path:
        return Path(self.root) if self.root is not None else Path(DEFAULT_DATASETS_DIR) / self.repo_id

    def validate(self) -> None:
        """Raise RecordError for any bad value, before anything touches the disk."""
        from sim_tasks import TASKS

        if self.task not in TASKS:
            raise RecordError(f"unknown task {self.task!r} (known: {', '.join(TASKS.names())})")
        self._validate_embodiment()
        if self.episodes < 1:
            raise RecordError(f"--episodes must be at least 1, got {self.episodes}")
        if self.workers < 1:
            raise RecordError(f"--workers must be at least 1, got {self.workers}")
        why = repo_id_error(self.repo_id)
        if why:
            raise RecordError(f"--repo-id {why}")
        if len(self.image_size) != 2 or min(self.image_size) <= 0:
            raise RecordError(f"--image-size must be two positive integers HxW, got {self.image_size}")
        if max(self.image_size) > MAX_IMAGE_SIDE:
            h, w = self.image_size
            raise RecordError(f"--image-size must be at most {MAX_IMAGE_SIDE} pixels a side, got {h}x{w}")
        if self.seed is not None and not 0 <= self.seed < EVAL_SEED_START:
            raise RecordError(f"--seed must be in [0, {EVAL_SEED_START}) (higher seeds are for evaluation)")
        if not (math.isfinite(self.noise_m) and self.noise_m >= 0):
            raise RecordError(f"--noise must be a finite number >= 0, got {self.noise_m}")
        if not (math.isfinite(self.action_noise) and self.action_noise >= 0):
            raise RecordError(f"--action-noise must be a finite number >= 0, got {self.action_noise}")
        if not (math.isfinite(self.merge_every_s) and self.merge_every_s >= 0):
            raise RecordError(f"--merge-every-s must be a finite number >= 0, got {self.merge_every_s}")
        if self.vcodec not in VCODECS:
            raise RecordError(f"--vcodec must be one of {', '.join(VCODECS)}, got {self.vcodec!r}")
        if self.max_attempts is not None and self.max_attempts < self.episodes:
            raise RecordError("--max-attempts must be at least --episodes")
        if self.executor not in EXECUTORS:
            raise RecordError(f"--executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.ray_address is not None and self.executor != "ray":
            raise RecordError("--ray-address is for --executor ray")
        if self.ray_address is not None and not self.ray_address.strip():
            raise RecordError("--ray-address must not be empty")
        try:
            check_root(self.dataset_root)
        except StoreError as exc:
            raise RecordError(str(exc)) from None

    def _validate_embodiment(self) -> None:
        from sim_tasks import EMBODIMENTS, TASKS
        from sim_tasks.registry import UnknownNameError, expert_for

        supported = TASKS.get(self.task).supported_embodiments
        if self.embodiment is not None:
            if self.embodiment not in EMBODIMENTS:
                raise RecordError(
                    f"unknown embodiment {self.embodiment!r} (known: {', '.join(EMBODIMENTS.names())})"
                )
            if self.embodiment not in supported:
                raise RecordError(
                    f"task {self.task!r} does not support embodiment {self.embodiment!r} "
                    f"(supported: {', '.join(supported)})"
                )
        try:
            expert_for(self.task, self.embodiment)
        except UnknownNameError as exc:
            raise RecordError(str(exc)) from None

    def resolved(self) -> RecordConfig:
        """This config with the embodiment filled in (the task's first when none was asked for)."""
        from sim_tasks import TASKS

        return dataclasses.replace(
            self, embodiment=self.embodiment or TASKS.get(self.task).supported_embodiments[0]
        )


@dataclass
class RecordSummary:
    """What a run did; ``dropped`` maps a reason to a count.

    ``skipped_seeds``: seeds passed over because the dataset already held them; ``redone_seeds``:
    episodes recorded again after their worker died; ``notes``: one-line remarks for the user
    (workers capped, workers died). ``nodes``: per node (``node`` id, ``host``) the ``episodes`` it
    kept and its ``episodes_per_min`` over the recording (from its start to the node's last episode).
    ``episode_s``: median time of a kept episode on its worker as the driver saw it (handed out to
    finished); ``merge_s``: time spent merging shards into the dataset, in ``merges`` merges.
    """

    root: str
    repo_id: str
    embodiment: str = ""
    kept: int = 0
    attempted: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    kept_seeds: list[int] = field(default_factory=list)
    skipped_seeds: list[int] = field(default_factory=list)
    redone_seeds: list[int] = field(default_factory=list)
    frames_recorded: int = 0
    total_episodes: int = 0
    recovered_shards: int = 0
    workers: int = 0
    worker_deaths: int = 0
    notes: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    executor: str = "local"
    nodes: list[dict[str, Any]] = field(default_factory=list)
    episode_s: float | None = None
    merge_s: float = 0.0
    merges: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class RecordInterrupted(Exception):
    """A run stopped by Ctrl-C or a termination signal, after keeping its finished episodes."""

    def __init__(self, signum: int, summary: RecordSummary) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum, self.summary = signum, summary


# ---------------------------------------------------------------------------------------------
# checks before recording
# ---------------------------------------------------------------------------------------------


def dataset_has_feature(root: Path, key: str) -> bool:
    """True unless ``root`` holds a dataset (with a readable info.json) that lacks the feature ``key``."""
    if not has_dataset(root):
        return True
    try:
        return key in json.loads((Path(root) / "meta" / "info.json").read_text())["features"]
    except (OSError, ValueError, KeyError):
        return True  # a damaged root is reported under the lock


def probe_features(cfg: RecordConfig) -> dict[str, dict[str, Any]]:
    """Features the run will write (builds the env once, renders nothing); RecordError on bad options.

    The expert is built once on it too, so that an option the expert refuses (``--noise`` for one that
    takes none) fails here with one line, not in every worker.
    """
    from sim_tasks.env import BimanualEnv
    from sim_tasks.registry import expert_for

    try:
        env = BimanualEnv(
            cfg.task,
            embodiment=cfg.embodiment,
            obs_type="pixels_agent_pos" if cfg.cameras else "state",
            cameras=cfg.cameras,
            image_size=cfg.image_size,
            task_options=cfg.task_options,
        )
    except (ValueError, TypeError) as exc:
        raise RecordError(str(exc)) from None
    try:
        expert_for(cfg.task, cfg.embodiment)(env, noise_m=cfg.noise_m)
        return dataset_features(env)
    except (ValueError, TypeError) as exc:
        raise RecordError(str(exc)) from None
    finally:
        env.close()


def check_same_variant(root: Path, meta: dict[str, Any], cfg: RecordConfig) -> None:
    """RecordError if ``root`` was recorded for another task, embodiment or task options than this run's."""
    if "task" in meta and meta["task"] != cfg.task:
        raise RecordError(
            f"root {root} holds {meta['task']!r} demos, not {cfg.task!r}; choose another --root"
        )
    have_emb = meta.get("embodiment")
    if have_emb is None and has_dataset(root):  # recorded before embodiments were stored
        have_emb = json.loads((root / "meta" / "info.json").read_text()).get("robot_type")
    if have_emb is not None and have_emb != cfg.embodiment:
        raise RecordError(
            f"root {root} holds demos of embodiment {have_emb!r}, this run records {cfg.embodiment!r}; "
            "choose another --root"
        )
    have = meta.get("task_options")
    if have is not None and have != json.loads(json.dumps(cfg.task_options)):
        raise RecordError(
            f"root {root} was recorded with task options {json.dumps(have, sort_keys=True)}, this run asks "
            f"for {json.dumps(cfg.task_options, sort_keys=True)}; choose another --root"
        )


# ---------------------------------------------------------------------------------------------
# the recording run
# ---------------------------------------------------------------------------------------------


class SeedPlan:
    """Episode seeds in increasing order from ``start``, passing over seeds the dataset already holds."""

    def __init__(self, start: int, used: set[int]) -> None:
        self._next, self._used = start, used
        self.skipped: list[int] = []

    def take(self) -> int:
        seed = self._next
        while seed in self._used:
            self.skipped.append(seed)
            seed += 1
        if seed >= EVAL_SEED_START:
            raise RecordError(f"no recording seeds left below {EVAL_SEED_START} (they are for evaluation)")
        self._next = seed + 1
        return seed


class _Recording:
    """The main loop of one run: hand out seeds, collect results, redo episodes of dead workers,
    merge finished shards in seed order, show progress."""

    def __init__(
        self,
        cfg: RecordConfig,
        root: Path,
        wdir: Path,
        run_id: str,
        pool: EpisodePool,
        plan: SeedPlan,
        summary: RecordSummary,
        say: Callable[[str], None],
    ) -> None:
        self.cfg, self.root, self.wdir, self.run_id = cfg, root, wdir, run_id
        self.pool, self.plan, self.summary, self.say = pool, plan, summary, say
        self.max_attempts = cfg.max_attempts or (3 * cfg.episodes + 10)
        self.outstanding: set[int] = set()  # handed out (or waiting to be redone), not settled
        self.redo: deque[int] = deque()
        self.deaths: Counter[int] = Counter()
        self.dropped: Counter[str] = Counter()
        self.errors: list[str] = []
        self.merged_new = 0
        self.last_merge = time.monotonic()
        self.handed_out: dict[int, float] = {}  # seed -> when it went to a worker
        self.episode_s: list[float] = []
        self.per_node = NodeTally()  # kept episodes per node

    # --- scheduling ---
    def _may_start_new(self) -> bool:
        n = len(self.outstanding)
        return self.summary.kept + n < self.cfg.episodes and self.summary.attempted + n < self.max_attempts

    def done(self) -> bool:
        return not self.outstanding and not self._may_start_new()

    def dispatch(self) -> None:
        for worker in self.pool.idle():
            if self.redo:
                seed = self.redo.popleft()
            elif self._may_start_new():
                seed = self.plan.take()
                self.outstanding.add(seed)
            else:
                return
            self.handed_out[seed] = time.monotonic()
            self.pool.assign(worker, seed)

    # --- results ---
    def _settle(self, seed: int) -> None:
        self.outstanding.discard(seed)
        self.summary.attempted += 1

    def _keep(self, seed: int, frames: int, data: dict[str, Any] | None = None) -> None:
        self._settle(seed)
        self.summary.kept += 1
        self.summary.kept_seeds.append(seed)
        self.summary.frames_recorded += frames
        now = time.monotonic()
        if seed in self.handed_out:
            self.episode_s.append(now - self.handed_out[seed])
        data = data or {}
        self.per_node.add(data.get("node", "local"), data.get("host", _HOST))

    def node_rates(self) -> list[dict[str, Any]]:
        """Kept episodes and episodes per minute of each node, over this recording."""
        return [n.to_dict() for n in self.per_node.counts()]

    def handle(self, kind: str, seed: int | None, data: Any) -> None:
        if kind == "fatal":
            raise RecordError(f"recording worker failed to start: {data}", exit_code=1)
        if kind == "disk_full":
            raise OSError(errno.ENOSPC, f"no space left (seed {seed}: {data})")
        if kind == "died":
            self._worker_died(seed, data)
            return
        assert seed is not None
        if kind == "redone":
            self._count_death(f"on {data}")
            self.summary.redone_seeds.append(seed)
            self.say(f"a Ray worker died on seed {seed}; Ray ran that episode again (on {data})")
            return
        if kind == "lost":
            self._count_death(data)
            self._settle(seed)
            self.dropped[f"Ray task failed after its retry ({data})"] += 1
            self.say(f"the Ray task of seed {seed} failed after its retry ({data}); dropped that episode")
            return
        if kind == "kept":
            self._keep(seed, data["frames"], data)
        elif kind == "dropped":
            self._settle(seed)
            self.dropped[data] += 1
        else:
            self._settle(seed)
            self.dropped["error"] += 1
            self.errors.append(f"seed {seed}: {data.strip().splitlines()[-1]}")
            if len(self.errors) >= max(3, self.cfg.episodes):
                raise RecordError(f"too many episode errors; last: {self.errors[-1]}", exit_code=1)

    def _count_death(self, how: str) -> None:
        self.summary.worker_deaths += 1
        if self.summary.worker_deaths > 2 * self.summary.workers + 2:
            raise RecordError(
                f"recording workers keep dying ({self.summary.worker_deaths} so far, last {how})", exit_code=1
            )

    def _worker_died(self, seed: int | None, exitcode: int) -> None:
        how = describe_exit(exitcode)
        self._count_death(how)
        self.pool.spawn()
        if seed is None:
            self.say(f"a recording worker died ({how}); started another")
            return
        shard = self.wdir / "shards" / shard_name(self.run_id, seed)
        if shard.is_dir():  # it died after its shard was in place: the episode is done
            self._keep(seed, shard_frames(shard))
            self.say(f"a recording worker died ({how}) after finishing seed {seed}; started another")
            return
        self.deaths[seed] += 1
        if self.deaths[seed] == 1:
            self.redo.appendleft(seed)
            self.summary.redone_seeds.append(seed)
            self.say(f"a recording worker died ({how}) on seed {seed}; started another, redoing that episode")
        else:
            self._settle(seed)
            self.dropped[f"worker died twice ({how})"] += 1
            self.say(f"a recording worker died ({how}) on seed {seed} again; dropped that episode")

    # --- merging ---
    def merge(self, final: bool) -> None:
        """Merge finished shards: all of them at the end, else those below the lowest unsettled seed
        (so that the dataset holds this run's episodes in seed order whatever order they finish in)."""
        shards = finished_shards(self.wdir)
        if not final:
            bound = min(self.outstanding, default=EVAL_SEED_START)
            shards = [s for s in shards if shard_seed(s) < bound]
        start = time.monotonic()
        merge_shards(self.root, self.cfg.repo_id, shards, self.wdir)
        self.merged_new += len(shards)
        self.last_merge = time.monotonic()
        if shards:
            self.summary.merge_s += self.last_merge - start
            self.summary.merges += 1

    def maybe_merge(self) -> None:
        if time.monotonic() - self.last_merge >= self.cfg.merge_every_s:
            self.merge(final=False)

    # --- progress ---
    def status(self) -> str:
        """The progress bar's postfix: what each worker is doing."""
        text = self.pool.describe()
        dropped = sum(self.dropped.values())
        return text + (f"; dropped {dropped}" if dropped else "")

    def run(self, bar) -> None:
        while not self.done():
            self.dispatch()
            for event in self.pool.poll(timeout=0.5):
                self.handle(*event)
            bar.n = self.summary.kept
            bar.set_postfix_str(self.status(), refresh=False)
            bar.refresh()
            self.maybe_merge()


class _Signalled(KeyboardInterrupt):
    """A termination signal, raised in the main thread and handled like Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _signals_as_interrupts() -> Iterator[None]:
    """SIGTERM and SIGHUP stop the run like Ctrl-C (once: a repeat while stopping is ignored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = False

    def handler(signum: int, frame) -> None:
        nonlocal fired
        if not fired:
            fired = True
            raise _Signalled(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _prepare_root(
    cfg: RecordConfig, root: Path, wdir: Path, features: dict, summary: RecordSummary, log
) -> dict[str, Any]:
    """Under the lock: finish an interrupted merge, refuse a damaged dataset, merge an interrupted run's
    finished episodes, then refuse a dataset of other features or another task variant.

    Returns the dataset's record metadata. Nothing is recorded before these checks pass.
    """
    recover(root, wdir)
    check_intact(root)
    leftovers = []
    for shard in finished_shards(wdir):
        # Shards were recorded for this root, so they match it; one that does not is no use to anyone.
        why = find_damage(shard)
        if why is None and has_dataset(root):
            try:
                check_compatible(root, json.loads((shard / "meta" / "info.json").read_text())["features"])
            except StoreError:
                why = "features differ from the dataset's"
        if why:
            log(f"dropped an interrupted run's finished episode that cannot be merged ({shard.name}: {why})")
            os.rename(shard, shard.with_name(shard.name + ".tmp"))  # scratch, removed at the end
            continue
        leftovers.append(shard)
    if leftovers:
        merge_shards(root, cfg.repo_id, leftovers, wdir)
        summary.recovered_shards = len(leftovers)
        log(f"recovered {len(leftovers)} finished episode(s) of an interrupted run into {root}")
    check_compatible(root, features)
    meta = read_record_meta(root)
    check_same_variant(root, meta, cfg)
    return meta


def _worker_payload(cfg: RecordConfig) -> dict[str, Any]:
    return {
        "task": cfg.task,
        "embodiment": cfg.embodiment,
        "repo_id": cfg.repo_id,
        "cameras": list(cfg.cameras),
        "image_size": list(cfg.image_size),
        "noise_m": cfg.noise_m,
        "action_noise": cfg.action_noise,
        "keep_failed": cfg.keep_failed,
        "vcodec": cfg.vcodec,
        "task_options": dict(cfg.task_options),
    }


def _preload_merge() -> None:
    with contextlib.suppress(Exception):
        import lerobot.datasets.aggregate  # noqa: F401


def _record_episodes(
    cfg: RecordConfig,
    root: Path,
    wdir: Path,
    meta: dict,
    summary: RecordSummary,
    executor: Executor,
    progress: bool,
    log,
    dagger_feature: bool = True,
) -> int | None:
    """Run the workers until ``cfg.episodes`` are kept (or the attempts run out), merging as they finish.

    Whatever finished is merged also after an error or an interrupt; returns the signal number of an
    interrupt (None when the run ended by itself).
    """
    from tqdm import tqdm

    start = cfg.seed if cfg.seed is not None else int(meta.get("next_seed", 0))
    plan = SeedPlan(start, set(meta["episode_seeds"]))
    shard_root = wdir / "shards"
    shard_root.mkdir(exist_ok=True)
    run_id = time.strftime("%Y%m%d%H%M%S") + f"-{os.getpid()}"
    payload = {**_worker_payload(cfg), "dagger_feature": dagger_feature}
    pool = executor.record_pool(payload, shard_root, run_id)
    bar = tqdm(total=cfg.episodes, desc=f"recording {cfg.task}", unit="ep", disable=not progress)
    say = bar.write if progress else log
    rec = _Recording(cfg, root, wdir, run_id, pool, plan, summary, say)
    interrupted, failed = None, True
    try:
        for _ in range(summary.workers):
            pool.spawn()
        # Import the merge's lerobot modules while the workers start, not when Ctrl-C asks for a merge.
        threading.Thread(target=_preload_merge, daemon=True).start()
        bar.set_postfix_str(f"starting {summary.workers} worker{'s' if summary.workers != 1 else ''}")
        rec.run(bar)
        failed = False
    except KeyboardInterrupt as exc:
        interrupted = getattr(exc, "signum", signal.SIGINT)
    finally:
        pool.stop(now=failed)
        bar.close()
        summary.dropped = dict(rec.dropped)
        summary.skipped_seeds = list(plan.skipped)
        summary.nodes = rec.node_rates()
        summary.episode_s = statistics.median(rec.episode_s) if rec.episode_s else None
        rec.merge(final=True)  # whatever finished is kept, also after Ctrl-C or an error
    for line in rec.errors[:5]:
        log(f"episode error: {line}")
    return interrupted


def _disk_full_message(root: Path, before: int) -> str:
    now = total_episodes(root)
    if now == before:
        kept = f"the dataset is as it was before this run ({before} episodes)" if before else "nothing kept"
    else:
        kept = f"kept {now - before} new episode(s), the dataset now has {now}"
    return f"no space left on the device of {root}: {kept}; scratch files removed"


def record(cfg: RecordConfig, progress: bool = True, log: Callable[[str], Any] = print) -> RecordSummary:
    """Record ``cfg.episodes`` kept episodes into ``cfg.dataset_root`` (appending to what is there).

    Raises RecordError for a bad request, a foreign or damaged root (before any episode is recorded)
    and a full disk (the dataset is left whole); RecordInterrupted after Ctrl-C or SIGTERM, once the
    finished episodes are merged.
    """
    cfg.validate()
    cfg = cfg.resolved()
    features = probe_features(cfg)
    root, wdir = cfg.dataset_root, work_dir(cfg.dataset_root)
    if not dataset_has_feature(root, DAGGER_ROUND):
        # a dataset recorded before the feature existed keeps its features when appended to
        features.pop(DAGGER_ROUND, None)
    summary = RecordSummary(
        root=str(root), repo_id=cfg.repo_id, embodiment=cfg.embodiment or "", executor=cfg.executor
    )
    start = time.monotonic()
    executor = make_executor(cfg.executor, cfg.ray_address)
    try:
        # Ray is connected to (or started) before anything is written: an unreachable cluster leaves no trace.
        summary.workers, note = executor.start(cfg.workers, cfg.episodes)
        if note:
            summary.notes.append(note)
            log(note)
        interrupted = _record_under_lock(cfg, root, wdir, features, summary, executor, progress, log)
    except ExecutorError as exc:
        raise RecordError(str(exc)) from None
    finally:
        executor.close()
    summary.elapsed_s = time.monotonic() - start
    summary.total_episodes = total_episodes(root)
    if interrupted is not None:
        raise RecordInterrupted(interrupted, summary)
    return summary


def _record_under_lock(
    cfg: RecordConfig,
    root: Path,
    wdir: Path,
    features: dict,
    summary: RecordSummary,
    executor: Executor,
    progress: bool,
    log,
) -> int | None:
    """Take the root's lock, check it, record; returns the signal number of an interrupt (or None)."""
    before = 0
    with contextlib.suppress(OSError, ValueError, KeyError):  # a damaged root is reported under the lock
        before = total_episodes(root)
    interrupted = None
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        with locked(root), _signals_as_interrupts():
            disk_full = False
            try:
                # Workers must see the scratch space before the root is touched (a leftover merge included).
                executor.check_shared(wdir)
                meta = _prepare_root(cfg, root, wdir, features, summary, log)
                interrupted = _record_episodes(
                    cfg, root, wdir, meta, summary, executor, progress, log, DAGGER_ROUND in features
                )
            except KeyboardInterrupt as exc:  # before the workers started, or during the final merge
                interrupted = getattr(exc, "signum", signal.SIGINT)
            except OSError as exc:
                disk_full = is_disk_full(exc)
                if not disk_full:
                    raise
            finally:
                # Finished shards survive an error for the next run, but not a full disk: there they
                # would fill it again.
                discard_scratch(wdir, keep_finished=not disk_full)
            if disk_full:
                raise RecordError(_disk_full_message(root, before), exit_code=1)
    except StoreError as exc:
        raise RecordError(str(exc)) from None
    except OSError as exc:
        if is_disk_full(exc):  # before the lock was ours: at most an empty lock file of ours is there
            with contextlib.suppress(OSError):
                (wdir / "lock").unlink()
                wdir.rmdir()
            raise RecordError(_disk_full_message(root, before), exit_code=1) from None
        raise
    return interrupted
