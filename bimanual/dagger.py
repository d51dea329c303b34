"""bimanual-dagger: DAgger (Ross et al. 2011) from a checkpoint and its dataset, one atomic round at a time.

A round K (1, 2, ...):

1. **roll out** the current policy (round 0: ``--policy.path``; round K: round K-1's checkpoint) for
   ``episodes`` episodes on seeds ``ROLLOUT_SEED_START + K * ROLLOUT_SEED_STRIDE + i`` (disjoint from the
   recording seeds below ``EVAL_SEED_START`` and from the evaluation seeds just above it). At every step
   the expert runs in *shadow*: ``expert.act(obs)`` on the state the policy reached is the step's label;
   the env executes the policy's action, or the expert's with probability ``beta_K`` (drawn per step
   from a generator seeded by the episode seed). An episode the physics blows up in ends there and is
   not labelled; a fall ends it too, and its states up to the fall are labelled (they are the ones BC
   never saw). Episodes run through ``bimanual.executors`` (``local`` processes or ``ray`` tasks), one
   env, expert and policy per worker process;
2. **append** the labelled episodes to the same LeRobotDataset through the recorder's crash-safe store
   (one finalized shard per episode, merged under the dataset's lock with an atomic swap): executed
   actions are replayed, the expert's labels recorded as ``action``, ``dagger_round`` = K per frame and
   in ``meta/bimanual_record.json``. An episode whose seed the dataset holds is not rolled again (a rerun
   after an interrupt appends nothing twice);
3. **fine-tune** the previous checkpoint on the grown dataset for ``steps`` steps (``bimanual.train``,
   the previous run's policy settings and batch size, its weights as the init);
4. **evaluate** it (``bimanual.evaluate``, ``eval_episodes`` episodes) on the evaluation seeds, or with
   ``eval_seeds="validation"`` on the validation seeds (``VALIDATION_SEED_START``): a run that chooses a
   round by these numbers (``--target_success``, ``dagger_best.json``) then leaves the evaluation seeds
   for the chosen checkpoint's one honest measurement.

Round K is built in ``OUT/round_K.tmp`` and renamed to ``OUT/round_K`` when its checkpoint, its
``eval_info.json`` and its ``round.json`` row are written: ``kill -9`` loses at most the round in flight,
and the same command again resumes after the last complete round (the dataset keeps the episodes the
lost round appended; they are not rolled again). ``OUT/dagger.json`` holds the run's settings (a rerun
with another checkpoint or dataset is refused), ``OUT/dagger_rounds.json`` and ``OUT/dagger_rounds.md``
the per-round table (round 0: the starting checkpoint, evaluated the same way), ``OUT/dagger_best.json``
the round that evaluated best (success, then fewer falls, then the later round) and its checkpoint.

The beta schedule: ``beta_K = beta * beta_decay ** (K - 1)`` (default 0.5, 0.25, 0.125, ...). Ross et
al. start at beta 1 (pure expert); here round 0 is already a policy trained on expert demos, so a pure
expert round would only add more clean demos. Half expert in round 1 keeps a learner that falls after
a few seconds upright long enough to visit (and have labelled) states along the whole episode, and the
decay hands the later rounds to the learner's own state distribution, which is what DAgger corrects.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import time
import traceback
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.artifacts import (
    ArtifactError,
    CameraSetup,
    Checkpoint,
    EvalInfo,
    RecordMeta,
    TaskSpec,
    TrainMeta,
    read_dataset_info,
)
from bimanual.constants import (
    ACTION,
    CHECKPOINTS_DIR,
    DAGGER_ROUND,
    EVAL_INFO_FILE,
    EVAL_SEED_START,
    LAST_CHECKPOINT,
    PRETRAINED_MODEL_DIR,
    VALIDATION_SEED_START,
)
from bimanual.errors import StageError
from bimanual.paths import exclusive_lock, write_text_atomic

#: first rollout seed; round K uses ROLLOUT_SEED_START + K * ROLLOUT_SEED_STRIDE + i
ROLLOUT_SEED_START = 2_000_000
ROLLOUT_SEED_STRIDE = 10_000
#: second word of the generator that draws whether the expert acts (the first is the episode seed)
BETA_STREAM = 0xBE7A
RUN_FILE = "dagger.json"
ROUNDS_JSON = "dagger_rounds.json"
ROUNDS_MD = "dagger_rounds.md"
BEST_FILE = "dagger_best.json"
#: --eval_seeds -> the first seed of the per-round evaluations
EVAL_SEEDS = {"evaluation": EVAL_SEED_START, "validation": VALIDATION_SEED_START}
ROUND_FILE = "round.json"
#: held (flock) while a run works in its output dir
LOCK_FILE = "dagger.lock"
#: the fields of dagger.json that must agree for a rerun to resume the run in the same output dir
RESUME_KEYS = (
    "policy_path",
    "repo_id",
    "root",
    "episodes",
    "steps",
    "beta",
    "beta_decay",
    "eval_episodes",
    "expert_actions",
    "policy_overrides",
    "round_offset",
    "eval_seeds",
)


class DaggerError(StageError):
    """A bad DAgger request (a one-line error, exit code 2); ``exit_code`` 1 for a run that failed midway."""


@dataclass
class DaggerConfig:
    """One DAgger run. ``policy_path``: a bimanual-train run (or checkpoint) of the dataset's task;
    ``root``: the dataset it was trained on (grown in place); ``output_dir``: the run's rounds."""

    policy_path: Path
    repo_id: str
    root: Path
    output_dir: Path
    rounds: int = 3
    episodes: int = 10
    steps: int = 1000
    beta: float = 0.5
    beta_decay: float = 0.5
    target_success: float | None = None
    eval_episodes: int = 20
    eval_batch_size: int = 10
    device: str | None = None
    executor: str = "local"
    ray_address: str | None = None
    workers: int = 1
    threads: int | None = None
    #: an action group of the robot (``arms``, ``legs``) that the expert always drives in the rollouts and
    #: the evaluations, the policy the rest (a leg policy learning under the expert's arms); None: none
    expert_actions: str | None = None
    #: policy settings changed for the fine-tuning (``{"train_parts": "all", "optimizer_lr": 1e-4}``)
    policy_overrides: dict[str, Any] = field(default_factory=dict)
    #: round K of this run is ``dagger_round`` offset + K in the dataset, with that round's seeds: a
    #: second DAgger run on a dataset an earlier run grew by N rounds continues with offset N
    round_offset: int = 0
    #: the seeds of the per-round evaluations: ``evaluation`` (from EVAL_SEED_START) or ``validation``
    #: (from VALIDATION_SEED_START, for a run whose round is chosen by them)
    eval_seeds: str = "evaluation"

    def beta_of(self, round_k: int) -> float:
        """Probability that the expert's action is executed at a step of round ``round_k`` (1-based)."""
        return float(self.beta * self.beta_decay ** (round_k - 1))

    def data_round(self, round_k: int) -> int:
        """The ``dagger_round`` that round ``round_k`` of this run writes (``round_offset`` + K)."""
        return self.round_offset + round_k

    def seeds_of(self, round_k: int) -> list[int]:
        """Rollout seeds of round ``round_k`` (by its data round: two runs on one dataset never share)."""
        start = ROLLOUT_SEED_START + self.data_round(round_k) * ROLLOUT_SEED_STRIDE
        return list(range(start, start + self.episodes))

    def validate(self) -> None:
        """DaggerError for bad numbers, before anything is read or written."""
        for name, value, low in (
            ("--rounds", self.rounds, 1),
            ("--episodes", self.episodes, 1),
            ("--steps", self.steps, 1),
            ("--eval_episodes", self.eval_episodes, 1),
            ("--workers", self.workers, 1),
            ("--round_offset", self.round_offset, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise DaggerError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.episodes > ROLLOUT_SEED_STRIDE:
            raise DaggerError(f"--episodes must be at most {ROLLOUT_SEED_STRIDE} a round")
        if (self.rounds + self.round_offset) * ROLLOUT_SEED_STRIDE > ROLLOUT_SEED_START:
            raise DaggerError(
                f"--rounds + --round_offset must be at most {ROLLOUT_SEED_START // ROLLOUT_SEED_STRIDE}"
            )
        for name, value in (("--beta", self.beta), ("--beta_decay", self.beta_decay)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value <= 1):
                raise DaggerError(f"{name} must be a number in [0, 1], got {value!r}")
        t = self.target_success
        if t is not None and not (math.isfinite(t) and 0 < t <= 1):
            raise DaggerError(f"--target_success must be in (0, 1], got {t!r}")
        if self.eval_seeds not in EVAL_SEEDS:
            raise DaggerError(f"--eval_seeds must be one of {', '.join(EVAL_SEEDS)}, got {self.eval_seeds!r}")
        if self.executor not in ("local", "ray"):
            raise DaggerError(f"--executor must be local or ray, got {self.executor!r}")
        if self.ray_address is not None and self.executor != "ray":
            raise DaggerError("--ray-address is for --executor ray")

    def settings(self) -> dict[str, Any]:
        """What ``dagger.json`` records (paths as given, resolved)."""
        out = asdict(self)
        for key in ("policy_path", "root", "output_dir"):
            out[key] = str(Path(out[key]).resolve())
        return out


@dataclass
class RoundRow:
    """One row of the per-round table (round 0: the starting checkpoint, nothing added or trained)."""

    round: int
    success: float
    falls: float | None
    frames_added: int
    total_frames: int
    episodes_added: int
    train_min: float
    beta: float | None
    rollout_falls: float | None = None
    expert_share: float | None = None
    checkpoint: str = ""
    eval_info: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out.update(out.pop("extra"))
        return out


# ---------------------------------------------------------------------------------------------
# what the run starts from
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Start:
    spec: TaskSpec
    train_meta: TrainMeta
    checkpoint: Checkpoint
    features: dict[str, Any]


def _has_dataset(root: Path) -> bool:
    return (Path(root) / "meta" / "info.json").is_file()


def check_start(cfg: DaggerConfig) -> _Start:
    """DaggerError unless the checkpoint, the dataset, the expert and the output dir fit together."""
    from sim_tasks.registry import expert_for

    cfg.validate()
    ckpt, train_meta = Checkpoint.open(cfg.policy_path, DaggerError)
    if train_meta is None:
        raise DaggerError(f"{cfg.policy_path} has no bimanual_train.json (train it with bimanual-train)")
    root = Path(cfg.root)
    if not _has_dataset(root):
        raise DaggerError(f"--dataset.root {root} holds no LeRobotDataset")
    try:
        info = read_dataset_info(root)
        record_meta = RecordMeta.read(root)
    except ArtifactError as exc:
        raise DaggerError(str(exc)) from None
    spec = train_meta.task
    if record_meta.task is not None and record_meta.task != spec.name:
        raise DaggerError(
            f"the checkpoint was trained on task {spec.name!r}, the dataset at {root} holds "
            f"{record_meta.task!r} demos"
        )
    if record_meta.embodiment is not None and record_meta.embodiment != spec.embodiment:
        raise DaggerError(
            f"the checkpoint was trained on embodiment {spec.embodiment!r}, the dataset at {root} holds "
            f"{record_meta.embodiment!r} demos"
        )
    if record_meta.task_options is not None and record_meta.task_options != spec.options:
        raise DaggerError(
            f"the checkpoint was trained with task options {json.dumps(spec.options, sort_keys=True)}, the "
            f"dataset at {root} was recorded with {json.dumps(record_meta.task_options, sort_keys=True)}"
        )
    _check_features(info["features"], spec, root, ckpt)
    try:
        expert_cls = expert_for(spec.name, spec.embodiment)
    except KeyError as exc:
        raise DaggerError(str(exc).strip("'\"")) from None
    if not getattr(expert_cls, "labels_any_state", False):
        raise DaggerError(
            f"the expert of task {spec.name!r} ({expert_cls.__name__}) cannot label states off its own plan "
            "(labels_any_state is False); DAgger needs one that can"
        )
    if cfg.expert_actions is not None:
        from bimanual.evaluate import EvalError, expert_action_index

        try:
            expert_action_index(spec, cfg.expert_actions)
        except EvalError as exc:
            raise DaggerError(str(exc)) from None
    _check_output_dir(cfg)
    return _Start(spec=spec, train_meta=train_meta, checkpoint=ckpt, features=info["features"])


def _check_features(have: dict[str, Any], spec: TaskSpec, root: Path, ckpt: Checkpoint) -> None:
    from bimanual.features import comparable, dataset_features
    from sim_tasks.env import BimanualEnv

    try:
        env = BimanualEnv(**spec.env_kwargs(), obs_type="state", render_mode=None)
    except (KeyError, ValueError) as exc:
        raise DaggerError(str(exc).strip("'\"")) from None
    try:
        want = comparable(dataset_features(env))
    finally:
        env.close()
    got = comparable(have)
    if DAGGER_ROUND not in got:
        raise DaggerError(
            f"the dataset at {root} has no {DAGGER_ROUND!r} feature (recorded before bimanual-record wrote "
            "it); record the demos again to run DAgger on them"
        )
    diff = sorted(
        k
        for k in set(want) | set(got)
        if not k.startswith("observation.images.") and want.get(k) != got.get(k)
    )
    if diff:
        raise DaggerError(
            f"the dataset at {root} has other features than task {spec.name!r} on {spec.embodiment!r} "
            f"({', '.join(diff)} differ)"
        )
    model_cfg = json.loads((ckpt.model_dir / "config.json").read_text())
    shape = list((model_cfg.get("output_features") or {}).get(ACTION, {}).get("shape", []))
    if shape and shape != list(have[ACTION]["shape"]):
        raise DaggerError(f"the checkpoint's action has shape {shape}, the dataset's {have[ACTION]['shape']}")


def _check_output_dir(cfg: DaggerConfig) -> None:
    from bimanual.paths import check_writable

    out = Path(cfg.output_dir)
    if out.exists() and not out.is_dir():
        raise DaggerError(f"--output_dir {out} exists and is not a directory")
    check_writable(out, "--output_dir", DaggerError)
    # the lock alone: a run killed before it wrote its settings
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        run_file = out / RUN_FILE
        if not run_file.is_file():
            raise DaggerError(f"--output_dir {out} is not empty and holds no DAgger run; choose another")
        try:
            have = json.loads(run_file.read_text())
        except (OSError, ValueError) as exc:
            raise DaggerError(f"--output_dir {out}: cannot read {RUN_FILE}: {exc}") from None
        want = cfg.settings()
        # a setting added after the run was written reads as its default (runs of older versions resume)
        defaults = {f.name: f.default for f in fields(DaggerConfig) if f.default is not MISSING}
        defaults["policy_overrides"] = {}
        clash = [k for k in RESUME_KEYS if have.get(k, defaults.get(k)) != want[k]]
        if clash:
            raise DaggerError(
                f"--output_dir {out} holds a DAgger run with other settings ({', '.join(clash)} differ); "
                "rerun it as it was to resume, or choose another --output_dir"
            )


# ---------------------------------------------------------------------------------------------
# rollouts (run in worker processes through bimanual.executors)
# ---------------------------------------------------------------------------------------------


@dataclass
class _WorkerState:
    env: Any
    rec: Any
    expert_cls: Any
    policy: Any
    pre: Any
    post: Any


def _build_worker(payload: dict[str, Any]) -> _WorkerState:
    import torch

    from bimanual.evaluate import load_policy
    from bimanual.record_worker import _quiet_worker
    from sim_tasks.env import BimanualEnv
    from sim_tasks.registry import expert_for

    _quiet_worker()
    torch.set_num_threads(1)  # one worker per core: more threads only contend
    policy, pre, post, pcfg = load_policy(Path(payload["model_dir"]), payload["device"], None)
    common = {"embodiment": payload["embodiment"], "task_options": payload["task_options"]}
    pcams = CameraSetup.from_policy_features(pcfg.input_features)
    env = BimanualEnv(payload["task"], **pcams.env_kwargs(), **common)
    dcams = CameraSetup.parse(payload["cameras"], payload["image_size"])
    if dcams.env_kwargs() == pcams.env_kwargs():
        rec = env
    else:
        rec = BimanualEnv(payload["task"], **dcams.env_kwargs(), **common)
    return _WorkerState(env, rec, expert_for(payload["task"], payload["embodiment"]), policy, pre, post)


def _policy_action(state: _WorkerState, obs: dict[str, Any], task: str) -> np.ndarray:
    import torch
    from lerobot.envs.utils import preprocess_observation

    batch = preprocess_observation(_add_batch_dim(obs))
    batch["task"] = [task]
    batch = state.pre(batch)
    with torch.inference_mode():
        action = state.policy.select_action(batch)
    return state.post(action).to("cpu").numpy()[0].astype(np.float32)


def _add_batch_dim(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: _add_batch_dim(v) for k, v in obs.items()}
    return np.asarray(obs)[None]


def dagger_rollout(
    state: _WorkerState, seed: int, beta: float, round_k: int, expert_index: list[int] | None = None
):
    """One DAgger episode: the policy (or, with probability ``beta``, the expert) acts, the expert labels.
    ``expert_index``: actions the expert always drives (the policy's values there are not executed).

    Returns a ``bimanual.record_worker.Rollout`` (executed actions, expert labels) and the number of
    steps the expert's action was executed.
    """
    from bimanual.record_worker import Rollout, step_episode

    env = state.env
    obs, info = env.reset(seed=seed)
    expert = state.expert_cls(env)
    expert.reset(env.np_random)
    state.policy.reset()
    coin = np.random.default_rng([seed, BETA_STREAM])
    actions: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    unstable, by_expert = None, 0
    for _ in range(env.episode_steps):
        label = np.asarray(expert.act(obs), dtype=np.float32)
        learner = _policy_action(state, obs, env.task_description)  # every step: the policy keeps its history
        use_expert = beta > 0 and coin.random() < beta
        action = label if use_expert else learner
        if expert_index and not use_expert:
            action = learner.copy()
            action[expert_index] = label[expert_index]
        if not np.all(np.isfinite(action)):
            raise RuntimeError("the policy produced NaN or inf actions")
        by_expert += int(use_expert)
        labels.append(label)
        actions.append(action)
        obs, info, unstable, ended = step_episode(env, action)
        if ended:
            break
    success = bool(info["is_success"]) and unstable is None
    rollout = Rollout(seed, actions, success, unstable, info, labels=labels, dagger_round=round_k)
    return rollout, by_expert


def _expert_index(cfg: DaggerConfig, start: _Start) -> list[int]:
    if cfg.expert_actions is None:
        return []
    from bimanual.evaluate import expert_action_index

    return [int(i) for i in expert_action_index(start.spec, cfg.expert_actions)]


def dagger_episode(payload: dict[str, Any], seed: int) -> dict[str, Any]:
    """Roll episode ``seed`` out and write its shard (module-level: an executor's ``map_seeds`` fn).

    The row: ``kind`` (kept / dropped / error), ``frames``, ``success``, ``fallen`` (None where the task
    does not say), ``expert_steps``, ``reason``.
    """
    from bimanual.dataset_store import shard_name
    from bimanual.executors import worker_state
    from bimanual.record_worker import write_episode_shard

    try:
        state = worker_state(json.dumps(payload, sort_keys=True), lambda: _build_worker(payload))
        rollout, by_expert = dagger_rollout(
            state, seed, payload["beta"], payload["round"], payload.get("expert_index")
        )
        fallen = rollout.info.get("fallen")
        row = {
            "seed": seed,
            "frames": len(rollout.actions),
            "success": rollout.success,
            "fallen": None if fallen is None else bool(fallen),
            "expert_steps": by_expert,
        }
        if rollout.unstable:
            return {**row, "kind": "dropped", "frames": 0, "reason": f"physics unstable ({rollout.unstable})"}
        shard = Path(payload["shard_root"]) / shard_name(payload["run_id"], seed)
        record_meta = {k: payload[k] for k in ("task", "embodiment", "task_options")}
        write_episode_shard(state.rec, rollout, payload["repo_id"], shard, payload["vcodec"], record_meta)
        return {**row, "kind": "kept", "reason": ""}
    except Exception:  # noqa: BLE001 - reported per episode, the driver decides
        return {"seed": seed, "kind": "error", "frames": 0, "reason": traceback.format_exc(limit=4)}


# ---------------------------------------------------------------------------------------------
# the dataset append (the recorder's store: shards, lock, merge, atomic swap)
# ---------------------------------------------------------------------------------------------


def append_round(
    cfg: DaggerConfig, start: _Start, model_dir: Path, round_k: int, executor, log
) -> dict[str, Any]:
    """Roll round ``round_k`` out and merge its labelled episodes into the dataset; returns its stats.

    Seeds the dataset already holds are not rolled again. Under the dataset's lock: an interrupted
    merge is finished or undone and finished shards of an interrupted run are merged first.
    """
    from bimanual.dataset_store import (
        StoreError,
        check_intact,
        discard_scratch,
        finished_shards,
        locked,
        merge_shards,
        read_record_meta,
        recover,
        work_dir,
    )

    root = Path(cfg.root)
    wdir = work_dir(root)
    cams = CameraSetup.from_dataset_features(start.features)
    rows: list[dict[str, Any]] = []
    try:
        with locked(root):
            try:
                executor.check_shared(wdir)
                recover(root, wdir)
                check_intact(root)
                leftovers = finished_shards(wdir)
                if leftovers:
                    merge_shards(root, cfg.repo_id, leftovers, wdir)
                    log(f"merged {len(leftovers)} finished episode(s) of an interrupted run into {root}")
                held = set(read_record_meta(root)["episode_seeds"])
                todo = [s for s in cfg.seeds_of(round_k) if s not in held]
                if todo:
                    shard_root = wdir / "shards"
                    shard_root.mkdir(parents=True, exist_ok=True)
                    payload = {
                        "task": start.spec.name,
                        "embodiment": start.spec.embodiment,
                        "task_options": dict(start.spec.options),
                        "repo_id": cfg.repo_id,
                        "cameras": list(cams.cameras),
                        "image_size": list(cams.size.hw) if cams.size is not None else [],
                        "vcodec": "h264",
                        "model_dir": str(model_dir),
                        "device": "cpu",
                        "beta": cfg.beta_of(round_k),
                        "round": cfg.data_round(round_k),
                        "expert_index": _expert_index(cfg, start),
                        "shard_root": str(shard_root),
                        "run_id": f"dagger{round_k:03d}-{time.strftime('%Y%m%d%H%M%S')}-{os.getpid()}",
                    }
                    rows = executor.map_seeds(dagger_episode, payload, todo)
                    merge_shards(root, cfg.repo_id, finished_shards(wdir), wdir)
            finally:
                discard_scratch(wdir)
    except StoreError as exc:
        raise DaggerError(str(exc), exit_code=1) from None
    errors = [r for r in rows if r["kind"] == "error"]
    for r in errors[:3]:
        log(f"seed {r['seed']}: {r['reason'].strip().splitlines()[-1]}")
    if rows and len(errors) == len(rows):
        raise DaggerError(
            f"every rollout of round {round_k} failed; last: {errors[-1]['reason'].strip().splitlines()[-1]}",
            1,
        )
    done = [r for r in rows if r["kind"] != "error"]
    falls = [r["fallen"] for r in done if r.get("fallen") is not None]
    steps = sum(r["frames"] for r in done if r["kind"] == "kept")
    return {
        "rolled": len(rows),
        "dropped": sum(r["kind"] == "dropped" for r in rows),
        "errors": len(errors),
        "rollout_falls": float(np.mean(falls)) if falls else None,
        "expert_share": (sum(r["expert_steps"] for r in done if r["kind"] == "kept") / steps)
        if steps
        else None,
    }


def round_frames(root: Path, round_k: int) -> tuple[int, int, int]:
    """(frames of round ``round_k``, all frames, episodes of round ``round_k``) in the dataset."""
    import pyarrow.parquet as pq

    files = sorted((Path(root) / "data").glob("chunk-*/file-*.parquet"))
    rounds = (
        np.concatenate(
            [
                np.ravel(
                    pq.read_table(f, columns=[DAGGER_ROUND])[DAGGER_ROUND]
                    .to_numpy(zero_copy_only=False)
                    .tolist()
                )
                for f in files
            ]
        )
        if files
        else np.zeros(0)
    )
    meta = RecordMeta.read(Path(root))
    return (
        int(np.sum(rounds == round_k)),
        int(rounds.size),
        sum(r == round_k for r in meta.episode_dagger_round),
    )


# ---------------------------------------------------------------------------------------------
# fine-tuning and evaluation
# ---------------------------------------------------------------------------------------------


def finetune(cfg: DaggerConfig, start: _Start, prev: Checkpoint, run_dir: Path) -> Path:
    """Train ``prev``'s policy further on the grown dataset (its settings and weights as the start)."""
    import yaml

    from bimanual.train import TrainError, train

    model_cfg = json.loads((prev.model_dir / "config.json").read_text())
    policy = {k: v for k, v in model_cfg.items() if k not in ("input_features", "output_features")}
    policy.update(cfg.policy_overrides)
    policy["pretrained_path"] = str(prev.model_dir)
    policy["push_to_hub"] = False
    if cfg.device is not None:
        policy["device"] = cfg.device
    else:
        policy.pop("device", None)  # bimanual-train picks the best one here
    batch_size = start.train_meta.batch_size
    tcfg = prev.model_dir / "train_config.json"
    if tcfg.is_file():
        with contextlib.suppress(ValueError, KeyError):
            batch_size = int(json.loads(tcfg.read_text())["batch_size"])
    preset = {
        "task": start.spec.name,
        "obs_mode": start.train_meta.obs_mode,
        "policy": policy,
        "batch_size": batch_size,
        "steps": cfg.steps,
        "save_freq": cfg.steps,
        "log_freq": max(1, min(100, cfg.steps)),
    }
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    preset_path = run_dir.parent / "finetune.yaml"
    preset_path.write_text(yaml.safe_dump(preset, sort_keys=False))
    argv = [
        f"--config={preset_path}",
        f"--embodiment={start.spec.embodiment}",
        f"--dataset.repo_id={cfg.repo_id}",
        f"--dataset.root={Path(cfg.root).resolve()}",
        f"--output_dir={run_dir}",
    ]
    if cfg.threads is not None:
        argv.append(f"--threads={cfg.threads}")
    try:
        return train(argv)
    except TrainError as exc:
        raise DaggerError(f"fine-tuning failed: {exc}", exit_code=1) from None


def evaluate_checkpoint(
    cfg: DaggerConfig, policy_path: Path, out_dir: Path, progress: bool
) -> dict[str, Any]:
    """``bimanual.evaluate`` on the run's ``eval_seeds``; returns the eval_info content."""
    from bimanual.evaluate import EvalConfig, EvalError, evaluate

    ecfg = EvalConfig(
        policy_path=policy_path,
        output_dir=out_dir,
        n_episodes=cfg.eval_episodes,
        batch_size=min(cfg.eval_batch_size, cfg.eval_episodes),
        seed_start=EVAL_SEEDS[cfg.eval_seeds],
        videos=0,
        device=cfg.device,
        threads=cfg.threads,
        expert_actions=cfg.expert_actions,
    )
    try:
        return evaluate(ecfg, progress=progress)
    except EvalError as exc:
        raise DaggerError(f"evaluation failed: {exc}", exit_code=1) from None


def _falls(info: dict[str, Any]) -> float | None:
    value = info.get("overall", {}).get("metrics", {}).get("fallen")
    return None if value is None else float(value)


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


def complete_rounds(out: Path) -> list[int]:
    """Rounds whose directory is complete (renamed from its temp name), in order."""
    found = []
    for p in Path(out).glob("round_*"):
        if p.is_dir() and p.name[6:].isdigit() and (p / ROUND_FILE).is_file():
            found.append(int(p.name[6:]))
    return sorted(found)


def best_round(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The row that evaluated best: highest success, then fewest falls, then the later round."""
    return max(rows, key=lambda r: (r["success"], -(r["falls"] or 0.0), r["round"]))


def write_tables(out: Path, rows: list[dict[str, Any]], eval_seeds: str = "evaluation") -> None:
    """``dagger_rounds.json``, ``dagger_rounds.md`` and ``dagger_best.json`` from the rows (atomically,
    each)."""
    write_text_atomic(out / ROUNDS_JSON, json.dumps(rows, indent=2))
    best = best_round(rows)
    doc = {"round": best["round"], "checkpoint": best["checkpoint"], "success": best["success"],
           "falls": best["falls"], "eval_seeds": eval_seeds, "seed_start": EVAL_SEEDS[eval_seeds]}
    write_text_atomic(out / BEST_FILE, json.dumps(doc, indent=2))
    lines = [
        "| round | beta | episodes added | frames added | total frames | train (min) | success | falls | "
        "rollout falls |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.0f}%"

    for r in rows:
        beta = "-" if r["beta"] is None else f"{r['beta']:.3g}"
        lines.append(
            f"| {r['round']} | {beta} | {r['episodes_added']} | {r['frames_added']} | {r['total_frames']} | "
            f"{r['train_min']:.1f} | {pct(r['success'])} | {pct(r['falls'])} | "
            f"{pct(r.get('rollout_falls'))} |"
        )
    seeds = f"the {eval_seeds} seeds (from {EVAL_SEEDS[eval_seeds]:,})"
    lines += ["", f"Success and falls on {seeds}; best: round {best['round']} ({BEST_FILE})."]
    write_text_atomic(out / ROUNDS_MD, "\n".join(lines) + "\n")


def _rows(out: Path) -> list[dict[str, Any]]:
    rows = []
    for k in complete_rounds(out):
        path = out / f"round_{k}" / ROUND_FILE
        if path.is_file():
            rows.append(json.loads(path.read_text()))
    return rows


def _finish_round(tmp: Path, final: Path, row: RoundRow) -> None:
    """Write the round's row, point its files at the final name, and rename it into place."""
    info_path = tmp / EVAL_INFO_FILE
    if info_path.is_file():  # the policy path eval_info records is the checkpoint's final place
        info = EvalInfo.read(info_path).to_dict()
        text = json.dumps(info).replace(str(tmp), str(final))
        EvalInfo.from_dict(json.loads(text), info_path).write(tmp)
    (tmp / ROUND_FILE).write_text(json.dumps(row.to_dict(), indent=2).replace(str(tmp), str(final)))
    if final.exists():
        shutil.rmtree(final)
    os.rename(tmp, final)


def run_dagger(cfg: DaggerConfig, progress: bool = True, log=print) -> list[dict[str, Any]]:
    """Run (or resume) the DAgger rounds; returns the per-round rows (round 0 first). One run at a time in
    an output dir (DaggerError while another holds it)."""
    start = check_start(cfg)
    out = Path(cfg.output_dir)
    # a second run in the same dir would take the first one's round in flight for a killed one and remove it
    busy = f"another bimanual-dagger is running in {out}; wait for it, or choose another --output_dir"
    with exclusive_lock(out / LOCK_FILE, busy, DaggerError):
        return _run_rounds(cfg, start, out, progress, log)


def _run_rounds(cfg: DaggerConfig, start: _Start, out: Path, progress: bool, log) -> list[dict[str, Any]]:
    from bimanual.executors import ExecutorError, make_executor
    from bimanual.runtime import set_torch_threads

    (out / RUN_FILE).write_text(json.dumps(cfg.settings(), indent=2))
    set_torch_threads(cfg.threads)
    for stale in out.glob("round_*.tmp"):  # the round a kill interrupted: built again from its start
        shutil.rmtree(stale)
    if not (out / "round_0" / ROUND_FILE).is_file():
        tmp = out / "round_0.tmp"
        log(f"round 0: evaluating the starting checkpoint {start.checkpoint.model_dir}")
        info = evaluate_checkpoint(cfg, start.checkpoint.model_dir, tmp, progress)
        _, total, _ = round_frames(cfg.root, 0)
        row = RoundRow(
            round=0,
            success=float(info["overall"]["success_rate"]),
            falls=_falls(info),
            frames_added=0,
            total_frames=total,
            episodes_added=0,
            train_min=start.train_meta.train_time_s / 60.0,
            beta=None,
            checkpoint=str(start.checkpoint.model_dir),
            eval_info=str(out / "round_0" / EVAL_INFO_FILE),
        )
        _finish_round(tmp, out / "round_0", row)
    rows = _rows(out)
    write_tables(out, rows, cfg.eval_seeds)
    try:
        executor = make_executor(cfg.executor, cfg.ray_address)
        executor.start(cfg.workers, cfg.episodes)
    except ExecutorError as exc:
        raise DaggerError(str(exc)) from None
    try:
        for k in range(1, cfg.rounds + 1):
            if (out / f"round_{k}" / ROUND_FILE).is_file():
                continue
            if cfg.target_success is not None and rows and rows[-1]["success"] >= cfg.target_success:
                log(f"round {rows[-1]['round']} reached --target_success {cfg.target_success:.0%}; stopping")
                break
            prev = start.checkpoint if k == 1 else Checkpoint.locate(out / f"round_{k - 1}" / "train")
            tmp, final = out / f"round_{k}.tmp", out / f"round_{k}"
            tmp.mkdir()
            log(f"round {k}: {cfg.episodes} rollouts (beta {cfg.beta_of(k):.3g}) of {prev.model_dir}")
            try:
                stats = append_round(cfg, start, prev.model_dir, k, executor, log)
            except ExecutorError as exc:
                raise DaggerError(f"round {k}: {exc}", exit_code=1) from None
            added, total, episodes = round_frames(cfg.root, cfg.data_round(k))
            log(
                f"round {k}: dataset has {episodes} round-{cfg.data_round(k)} episode(s), {added} frames; "
                f"fine-tuning {cfg.steps} steps"
            )
            run_dir = finetune(cfg, start, prev, tmp / "train")
            log(f"round {k}: evaluating on {cfg.eval_episodes} episodes")
            ckpt = Checkpoint.locate(run_dir)
            info = evaluate_checkpoint(cfg, ckpt.model_dir, tmp, progress)
            tmeta = TrainMeta.read(run_dir)
            row = RoundRow(
                round=k,
                success=float(info["overall"]["success_rate"]),
                falls=_falls(info),
                frames_added=added,
                total_frames=total,
                episodes_added=episodes,
                train_min=tmeta.train_time_s / 60.0,
                beta=cfg.beta_of(k),
                rollout_falls=stats["rollout_falls"],
                expert_share=stats["expert_share"],
                checkpoint=str(final / "train" / CHECKPOINTS_DIR / LAST_CHECKPOINT / PRETRAINED_MODEL_DIR),
                eval_info=str(final / EVAL_INFO_FILE),
                extra={"dropped": stats["dropped"], "errors": stats["errors"]},
            )
            _finish_round(tmp, final, row)
            rows = _rows(out)
            write_tables(out, rows, cfg.eval_seeds)
            falls = "" if row.falls is None else f", falls {row.falls:.0%}"
            log(f"round {k}: success {row.success:.0%}{falls} ({row.train_min:.1f} min training)")
    finally:
        executor.close()
    return rows
