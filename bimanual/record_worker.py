"""The part of bimanual-record that runs inside worker processes: expert rollouts and episode shards.

A worker talks to the recorder over its own pipe (no queue shared between workers, so a worker killed
in the middle of a message cannot block the others). The recorder sends an episode seed, or None to
stop; the worker answers with ``(kind, seed, data)`` messages:

========== ======================================================================
kind       data
========== ======================================================================
ready      None: envs and expert built
progress   ``(phase, step, steps)``: phase ``rollout`` (the expert, no rendering) or ``writing`` (the
           replay that renders and writes a kept episode), a few a second
kept       ``{"frames": n, "success": bool}``: the episode's shard is in place
dropped    the reason (expert failed, physics unstable)
error      a short traceback
disk_full  the error message (no space left or quota exceeded)
fatal      why the worker could not start (seed None)
========== ======================================================================
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.dataset_store import is_disk_full, shard_name, shard_writer
from bimanual.features import dataset_features, dataset_frame

#: ``on_step(phase, step, steps)``, called after every env step of a rollout or a replay
StepCallback = Callable[[str, int, int], None]


#: second word of the action-noise generator's seed (the first is the episode seed): a stream of its own,
#: so that the expert's plan (drawn from the env's generator) is the same with and without noise
ACTION_NOISE_STREAM = 0xDA27


@dataclass
class Rollout:
    """An episode run without rendering: the actions the env executed and how it ended.

    ``labels`` are the actions the dataset records as ``action`` for those steps (the expert's, clean);
    None means the executed ones. They differ under action noise (DART: the env executes the expert's
    action plus noise) and in a DAgger episode (the env executes the learner's action, or the expert's
    with probability beta; the expert labels every state). ``action_noise`` (the sigma) and
    ``dagger_round`` (0 for expert demos) go into the dataset with the episode.
    """

    seed: int
    actions: list[np.ndarray]
    success: bool
    unstable: str | None
    info: dict[str, Any]
    labels: list[np.ndarray] | None = None
    action_noise: float = 0.0
    dagger_round: int = 0

    @property
    def label_actions(self) -> list[np.ndarray]:
        """What the dataset records as ``action``, one per executed step."""
        return self.actions if self.labels is None else self.labels


def action_noise_rng(seed: int) -> np.random.Generator:
    """The generator of an episode's action noise, seeded from the episode seed (bit-reproducible)."""
    return np.random.default_rng([seed, ACTION_NOISE_STREAM])


def noisy_action(env, label: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``label`` plus N(0, (sigma * scale_j)^2) per dimension (``Embodiment.action_noise_scale``), clipped
    to the action box: what the env executes while ``label`` stays the recorded action."""
    emb = env.embodiment
    noise = rng.normal(0.0, 1.0, len(label)) * (sigma * emb.action_noise_scale())
    low, high = emb.action_bounds()
    return np.clip(np.asarray(label, dtype=np.float64) + noise, low, high).astype(np.float32)


def step_episode(env, action: np.ndarray) -> tuple[Any, dict[str, Any], str | None, bool]:
    """One env step of a rollout: (obs, info, why the physics blew up or None, whether the episode ended)."""
    obs, _, terminated, truncated, info = env.step(action)
    if info["physics_unstable"]:
        return obs, info, info.get("physics_error", "physics unstable"), True
    return obs, info, None, bool(terminated or truncated)


def expert_rollout(
    env,
    expert_cls,
    seed: int,
    noise_m: float,
    on_step: StepCallback | None = None,
    action_noise: float = 0.0,
) -> Rollout:
    """Run the task's expert for one episode on a state-only env.

    ``action_noise`` > 0: the env executes the expert's action plus Gaussian noise of that sigma per
    joint (radians; grippers scaled, see ``Embodiment.action_noise_scale``), drawn from
    :func:`action_noise_rng`; the rollout's labels are the expert's clean actions.
    """
    obs, info = env.reset(seed=seed)
    expert = expert_cls(env, noise_m=noise_m)
    expert.reset(env.np_random)
    rng = action_noise_rng(seed) if action_noise > 0 else None
    actions: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    unstable = None
    steps = env.episode_steps
    for step in range(steps):
        label = np.asarray(expert.act(obs), dtype=np.float32)
        action = label if rng is None else noisy_action(env, label, action_noise, rng)
        labels.append(label)
        actions.append(action)
        obs, info, unstable, ended = step_episode(env, action)
        if on_step is not None:
            on_step("rollout", step + 1, steps)
        if ended:
            break
    success = bool(info["is_success"]) and unstable is None
    return Rollout(
        seed,
        actions,
        success,
        unstable,
        info,
        labels=labels if rng is not None else None,
        action_noise=float(action_noise),
    )


def drop_reason(r: Rollout) -> str:
    """Why a rollout is not kept, as the summary groups it."""
    if r.unstable:
        return f"physics unstable ({r.unstable})"
    tags = ",".join(r.info.get("failure_tags", [])) or "no tag"
    return f"expert failed (final stage {r.info.get('stage', '?')}, {tags})"


def write_episode_shard(
    env,
    rollout: Rollout,
    repo_id: str,
    shard_dir: Path,
    vcodec: str,
    record_meta: dict[str, Any],
    on_step: StepCallback | None = None,
    dagger_feature: bool = True,
) -> int:
    """Replay a rollout with rendering into a new one-episode shard; returns its frame count.

    The replay executes the rollout's executed actions and records its labels as ``action``.
    ``record_meta`` (task, embodiment, task options: what the env was built with) goes into the
    shard's record metadata with the episode's seed, action noise and DAgger round, so that training and
    evaluation rebuild the same task variant. ``dagger_feature`` False leaves the ``dagger_round`` frame
    feature out (appending to a dataset recorded before it existed).
    """
    meta = {
        **record_meta,
        "episode_seeds": [rollout.seed],
        "episode_action_noise": [rollout.action_noise],
        "episode_dagger_round": [rollout.dagger_round],
        "shards": [],
        "next_seed": rollout.seed + 1,
    }
    labels = rollout.label_actions
    with shard_writer(
        shard_dir,
        repo_id=repo_id,
        fps=round(1.0 / env.control_dt),
        features=dataset_features(env, dagger_round=dagger_feature),
        robot_type=env.embodiment.name,
        vcodec=vcodec,
        record_meta=meta,
    ) as ds:
        obs, _ = env.reset(seed=rollout.seed)
        success = False
        steps = len(rollout.actions)
        for step, action in enumerate(rollout.actions):
            next_obs, reward, _, _, info = env.step(action)
            success = bool(info["is_success"])
            round_k = rollout.dagger_round if dagger_feature else None
            frame = dataset_frame(env, obs, labels[step], reward, success, rollout.seed, round_k)
            ds.add_frame(frame)
            obs = next_obs
            if on_step is not None:
                on_step("writing", step + 1, steps)
        if success != rollout.success:
            raise RuntimeError(
                f"seed {rollout.seed}: replay diverged from the expert run (non-deterministic physics)"
            )
        ds.save_episode()
    return len(rollout.actions)


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM this worker when the recorder dies (even by SIGKILL)."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _quiet_worker() -> None:
    """Headless, offline and quiet: the recorder draws the only progress bar."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ["HF_HUB_OFFLINE"] = "1"  # a worker only writes local shards; never ask the Hub
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    import logging
    import warnings

    logging.disable(logging.WARNING)
    warnings.filterwarnings("ignore", message="Cannot enable progress bars")
    import threading

    from tqdm import tqdm

    # tqdm's default lock is a multiprocessing semaphore, registered with the recorder's resource
    # tracker; a worker stopped mid-episode would leave it to be reported as "leaked" at exit.
    tqdm.set_lock(threading.RLock())
    from bimanual.runtime import quiet_ffmpeg

    quiet_ffmpeg()


class _Throttle:
    """Send step progress at most every ``period_s`` (and always the last step of a phase)."""

    def __init__(self, send: Callable[[tuple], None], seed: int, period_s: float = 0.5) -> None:
        self.send, self.seed, self.period_s, self.last = send, seed, period_s, 0.0

    def __call__(self, phase: str, step: int, steps: int) -> None:
        now = time.monotonic()
        if now - self.last >= self.period_s or step == steps:
            self.last = now
            self.send(("progress", self.seed, (phase, step, steps)))


@dataclass
class RecorderEnvs:
    """What a worker builds once and reuses for every episode: a state-only env for the expert's
    rollouts, the env that renders kept episodes (the same one when no camera is recorded), the expert."""

    dry: Any
    rec: Any
    expert_cls: Any


def build_envs(cfg: dict[str, Any]) -> RecorderEnvs:
    """The envs and expert class for a recorder payload (``task``, ``embodiment``, ``cameras`` ...)."""
    from sim_tasks.env import BimanualEnv
    from sim_tasks.registry import expert_for

    common = {"embodiment": cfg["embodiment"], "task_options": cfg["task_options"]}
    dry = BimanualEnv(cfg["task"], obs_type="state", **common)
    if cfg["cameras"]:
        rec = BimanualEnv(
            cfg["task"],
            obs_type="pixels_agent_pos",
            cameras=cfg["cameras"],
            image_size=cfg["image_size"],
            **common,
        )
    else:
        rec = dry
    return RecorderEnvs(dry, rec, expert_for(cfg["task"], cfg["embodiment"]))


def record_seed(
    envs: RecorderEnvs,
    cfg: dict[str, Any],
    shard_root: Path,
    run_id: str,
    seed: int,
    on_step: StepCallback | None = None,
) -> tuple[str, Any]:
    """Record episode ``seed`` into its shard; returns ``(kind, data)`` as the table above says
    (``kept``, ``dropped``, ``error`` or ``disk_full``). Every executor records an episode through this."""
    try:
        noise = float(cfg.get("action_noise", 0.0))
        rollout = expert_rollout(envs.dry, envs.expert_cls, seed, cfg["noise_m"], on_step, action_noise=noise)
        if not rollout.success and not cfg["keep_failed"]:
            return "dropped", drop_reason(rollout)
        shard = Path(shard_root) / shard_name(run_id, seed)
        record_meta = {k: cfg[k] for k in ("task", "embodiment", "task_options")}
        n = write_episode_shard(
            envs.rec,
            rollout,
            cfg["repo_id"],
            shard,
            cfg["vcodec"],
            record_meta,
            on_step,
            dagger_feature=cfg.get("dagger_feature", True),
        )
        return "kept", {"frames": n, "success": rollout.success}
    except Exception as exc:
        if is_disk_full(exc):
            return "disk_full", f"{type(exc).__name__}: {exc}"
        return "error", traceback.format_exc(limit=4)


def worker_main(cfg: dict[str, Any], shard_root: str, run_id: str, conn) -> None:
    """Entry point of a worker process: build the envs once, then record the seeds the recorder sends."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the recorder handles Ctrl-C and stops the workers
    _quiet_worker()
    try:
        envs = build_envs(cfg)
    except Exception as exc:  # report set-up failures instead of dying silently
        conn.send(("fatal", None, f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None, None))
    while True:
        try:
            seed = conn.recv()
        except (EOFError, OSError):  # the recorder is gone
            return
        if seed is None:
            return
        kind, data = record_seed(envs, cfg, Path(shard_root), run_id, seed, _Throttle(conn.send, seed))
        conn.send((kind, seed, data))
