"""bimanual-eval: roll a checkpoint (or the task's scripted expert) out; write ``eval_info.json`` + videos.

Seeds come from ``EVAL_SEED_START`` upwards, disjoint from recording seeds. Several envs run at
once (a gymnasium vector env, processes with ``async_envs``) and the actor (a policy, or one expert
per env) acts on the whole batch; policy and expert go through the same episode loop (``_rollouts``)
and the same result builder (``_result``). Success of an episode: the env reported ``is_success`` at
any step. The success rate comes with a 95% Wilson score interval; latency is measured around the
actor's step (per step) and, for a policy, around its ``predict_action_chunk`` (per chunk, when the
policy actually runs its network; an expert has no chunks and its result has no ``per_chunk``).

With ``executor="ray"`` each seed is one Ray task instead (:func:`eval_episode` through
:meth:`bimanual.executors.Executor.map_seeds`): a worker builds one env and the actor once, runs the
same episode loop on a batch of one, and returns the episode's row, its step (and chunk) latencies and
its video's path; the driver merges the rows in seed order and summarizes them like a local run, so
``--executor ray`` gives the episodes of a local run with ``batch_size=1``. Torch is seeded with the
first seed of each batch (each episode, on Ray), so sampling policies do not depend on which worker ran.

The env is rebuilt from the training run: task, embodiment and task options from its
``bimanual_train.json`` (found through lerobot's checkpoint layout, ``bimanual.artifacts.Checkpoint``),
the observation setup (state, or which cameras at what size) from the policy's input features.
"""

from __future__ import annotations

import functools
import json
import math
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.artifacts import (
    EVAL_INFO_FILE,
    ArtifactError,
    CameraSetup,
    Checkpoint,
    EvalInfo,
    TaskSpec,
    TrainMeta,
)
from bimanual.constants import ACTION, EVAL_SEED_START, OBS_ENV_STATE, OBS_STATE
from bimanual.errors import StageError
from bimanual.runtime import best_device, set_torch_threads

__all__ = [
    "EVAL_INFO_FILE",
    "EvalConfig",
    "EvalError",
    "evaluate",
    "eval_episode",
    "evaluate_expert",
    "load_policy",
    "percentiles_ms",
    "trace_for_inference",
    "summarize",
    "wilson_interval",
]


class EvalError(StageError):
    """A bad evaluation request (reported as a one-line error)."""


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default)."""
    if n <= 0:
        raise ValueError("n must be positive")
    if not 0 <= successes <= n:
        raise ValueError("successes must be in [0, n]")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # exact ends at 0 and n (rounding would otherwise leave e.g. 5e-17 below a 0% rate)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def percentiles_ms(samples_s: list[float]) -> dict[str, float | int]:
    if not samples_s:
        return {"p50": float("nan"), "p95": float("nan"), "n": 0}
    arr = np.asarray(samples_s) * 1000.0
    return {"p50": float(np.percentile(arr, 50)), "p95": float(np.percentile(arr, 95)), "n": int(arr.size)}


@dataclass
class EvalConfig:
    """One evaluation run (of ``policy_path``, or of the task's expert with ``evaluate_expert``)."""

    policy_path: Path | None
    output_dir: Path
    task: str | None = None
    n_episodes: int = 50
    batch_size: int = 10
    seed_start: int = EVAL_SEED_START
    videos: int = 2
    temporal_ensemble_coeff: float | None = None
    async_envs: bool = False
    device: str | None = None
    episode_length: int | None = None
    #: task config changes as a JSON object, applied to the options the training demos were recorded with
    #: (null: a field back to its default); None: those options as they are
    task_options: str | None = None
    #: robot; None: the one the policy was trained with (else the task's first supported one)
    embodiment: str | None = None
    #: torch threads; None: ``bimanual.runtime.default_threads()``
    threads: int | None = None
    #: where episodes run: ``local`` (vector envs here) or ``ray`` (one Ray task per episode)
    executor: str = "local"
    #: the Ray cluster (``HOST:PORT`` or ``auto``); None with ``executor="ray"``: start Ray here
    ray_address: str | None = None
    #: an action group of the robot (``arms``, ``legs``: ``Embodiment.action_groups``) that the task's
    #: expert drives while the policy drives the rest (a leg policy evaluated under the expert's arms)
    expert_actions: str | None = None
    #: run Diffusion Policy's UNet as a TorchScript trace (``trace_for_inference``); False: eager
    trace: bool = True

    def validate(self) -> None:
        if self.n_episodes < 1:
            raise EvalError(f"--n_episodes must be at least 1, got {self.n_episodes}")
        if self.batch_size < 1:
            raise EvalError(f"--batch_size must be at least 1, got {self.batch_size}")
        if self.seed_start < EVAL_SEED_START:
            raise EvalError(f"--seed_start must be >= {EVAL_SEED_START} (lower seeds are for recording)")
        if self.videos < 0:
            raise EvalError("--videos must be >= 0")
        if self.episode_length is not None and self.episode_length < 1:
            raise EvalError(f"--episode_length must be at least 1, got {self.episode_length}")
        if self.threads is not None and self.threads < 1:
            raise EvalError(f"--threads must be at least 1, got {self.threads}")
        from bimanual.executors import ExecutorError, check_flags

        try:
            check_flags(self.executor, self.ray_address)
        except ExecutorError as exc:
            raise EvalError(str(exc)) from None
        if self.expert_actions is not None and self.async_envs:
            raise EvalError("--expert_actions runs the expert here: it cannot be used with --async_envs")
        if self.executor == "ray" and self.async_envs:
            raise EvalError("--async_envs is for --executor local: on Ray each episode is a task of its own")
        out = Path(self.output_dir)
        if out.exists() and not out.is_dir():
            raise EvalError(f"--output_dir {out} exists and is not a directory")
        from bimanual.paths import check_writable

        check_writable(out, "--output_dir", EvalError)
        if (out / EVAL_INFO_FILE).exists():
            raise EvalError(f"--output_dir {out} already holds an {EVAL_INFO_FILE}; choose another directory")

    def options(self) -> dict[str, Any] | None:
        """``task_options`` parsed (None when not given)."""
        if self.task_options is None:
            return None
        try:
            return TaskSpec.parse_options(self.task_options)
        except ArtifactError as exc:
            raise EvalError(str(exc)) from None


def merge_options(base: dict[str, Any], changes: dict[str, Any] | None) -> dict[str, Any]:
    """``base`` with ``changes`` applied; a change to null drops the field (the task's default again)."""
    merged = {**base, **(changes or {})}
    return {k: v for k, v in merged.items() if v is not None}


def load_policy(ckpt: Path, device: str, temporal_ensemble_coeff: float | None, trace: bool = True):
    """Policy + processors from a lerobot ``pretrained_model`` directory (offline); ``trace``: run the
    modules that pay for it as TorchScript traces (``trace_for_inference``)."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies import make_pre_post_processors
    from lerobot.policies.factory import get_policy_class

    import bimanual.policies.act_sync  # noqa: F401  (registers act_sync checkpoints)

    overrides = [f"--device={device}"]
    if temporal_ensemble_coeff is not None:
        overrides += [f"--temporal_ensemble_coeff={temporal_ensemble_coeff}", "--n_action_steps=1"]
    try:
        cfg = PreTrainedConfig.from_pretrained(ckpt, cli_overrides=overrides)
    except Exception as exc:  # draccus raises several types for bad overrides
        raise EvalError(f"cannot load policy config from {ckpt}: {exc}") from None
    if temporal_ensemble_coeff is not None and cfg.type not in ("act", "act_sync", "closed_loop"):
        raise EvalError(f"temporal ensembling applies to ACT and closed_loop policies, not {cfg.type!r}")
    cfg.pretrained_path = ckpt
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg)
    policy.eval()
    if trace:
        trace_for_inference(policy)
    pre, post = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=str(ckpt),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    return policy, pre, post, cfg


class TracedUnet:
    """Diffusion Policy's denoising UNet run as a frozen TorchScript trace, one per input shape.

    At batch 1 on a CPU the 1-D UNet of a state-mode Diffusion Policy is bound by Python and dispatch
    overhead (hundreds of small ops per denoising step, ten steps a chunk); the trace runs the same aten
    ops in the same order without it (README: 1.75x off the median chunk; outputs equal eager ones: tested).
    Inference only: the trace is built on the first call of each input shape, device and dtype (that chunk
    includes the tracing, tens of milliseconds). A trace holds a frozen copy of the weights, so the traces
    are dropped and rebuilt when any weight changes in place (an optimizer step, ``load_state_dict``: the
    tensors' version counters) or moves; a call with gradients enabled (training) runs the eager UNet.
    """

    def __init__(self, unet: Any) -> None:
        self.unet = unet
        self._traces: dict[tuple, Any] = {}
        self._weights: tuple | None = None
        # the Parameter objects stay the same through load_state_dict and .to() (their data changes): listed
        # once, not on every denoising step
        self._params = list(unet.parameters())

    def _weights_key(self) -> tuple:
        first = self._params[0]
        return first.device, first.data_ptr(), sum(p._version for p in self._params)

    def __call__(self, x: Any, timestep: Any, global_cond: Any = None) -> Any:
        import torch

        if torch.is_grad_enabled():  # a trace has no gradients to the weights
            return self.unet(x, timestep, global_cond=global_cond)
        weights = self._weights_key()
        if weights != self._weights:
            self._traces.clear()
            self._weights = weights
        args = tuple(a for a in (x, timestep, global_cond) if a is not None)
        key = tuple((tuple(a.shape), a.device, a.dtype) for a in args) + ((global_cond is None),)
        trace = self._traces.get(key)
        if trace is None:
            # traced outside inference mode (TorchScript records no inference tensors), on clones
            with torch.inference_mode(False), torch.no_grad():
                clones = tuple(a.clone() for a in args)
                trace = torch.jit.freeze(torch.jit.trace(self.unet.eval(), clones, check_trace=False))
            self._traces[key] = trace
        return trace(*args)


def trace_for_inference(policy: Any) -> None:
    """Swap in traced inference modules where they pay (Diffusion Policy's UNet); other policies are
    left as they are."""
    inner = getattr(policy, "diffusion", None)
    unet = getattr(inner, "unet", None)
    if unet is not None and not isinstance(unet, TracedUnet):
        # set in the instance dict, not through nn.Module.__setattr__: the eager UNet stays the registered
        # submodule (state_dict, parameters, to() unchanged) and attribute lookup finds the wrapper first
        object.__setattr__(inner, "unet", TracedUnet(unet))


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """Encode RGB frames as an H.264 mp4 with PyAV."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height = w - w % 2, h - h % 2
        stream.pix_fmt = "yuv420p"
        for frame in frames:
            vf = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(frame[: stream.height, : stream.width]), format="rgb24"
            )
            for packet in stream.encode(vf):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _metric_value(value: Any) -> float | None:
    if isinstance(value, (bool, np.bool_)):
        return float(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    return None


def episode_record(final_info: dict[str, Any], seed: int, success: bool, steps: int) -> dict[str, Any]:
    """One episode's entry of ``eval_info.json`` from its last step's info."""
    metrics = {k: v for k, v in ((k, _metric_value(v)) for k, v in final_info.items()) if v is not None}
    for k in ("is_success", "success", "physics_unstable"):
        metrics.pop(k, None)
    tags = [] if success else list(final_info.get("failure_tags", []) or [])
    if final_info.get("physics_unstable"):
        tags.append("physics_unstable")
    return {
        "seed": seed,
        "success": success,
        "steps": steps,
        "failure_tags": sorted(set(tags)),
        "metrics": metrics,
    }


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate with its 95% Wilson interval, mean task metrics and failure-tag shares."""
    n_succ = sum(e["success"] for e in episodes)
    n_ep = len(episodes)
    lo, hi = wilson_interval(n_succ, n_ep)
    metric_names = sorted({k for e in episodes for k in e["metrics"]})
    tag_counts = Counter(t for e in episodes for t in e["failure_tags"])
    return {
        "success_rate": n_succ / n_ep,
        "success_ci95": [lo, hi],
        "n_episodes": n_ep,
        "n_success": n_succ,
        "metrics": {
            m: float(np.mean([e["metrics"][m] for e in episodes if m in e["metrics"]])) for m in metric_names
        },
        "failure_tags": {t: c / n_ep for t, c in sorted(tag_counts.items())},
    }


# ----- what the env is -----


@dataclass(frozen=True)
class _EnvSetup:
    """The evaluation env: task spec, observation setup, episode length, rate and feature shapes."""

    spec: TaskSpec
    cams: CameraSetup
    episode_length: int
    fps: int
    shapes: dict[str, tuple[int, ...]]
    available_cameras: tuple[str, ...]


def _probe(spec: TaskSpec, cams: CameraSetup, episode_length: int | None) -> _EnvSetup:
    """Build the task's env once (no rendering) to read its rate, length and feature shapes."""
    from sim_tasks.env import BimanualEnv

    try:
        env = BimanualEnv(**spec.env_kwargs(), obs_type="state", render_mode=None)
    except (KeyError, ValueError) as exc:
        raise EvalError(str(exc).strip("'\"")) from None
    try:
        setup = _EnvSetup(
            spec=spec,
            cams=cams,
            episode_length=episode_length or env.episode_steps,
            fps=round(1.0 / env.control_dt),
            shapes={
                OBS_STATE: tuple(env.observation_space["agent_pos"].shape),
                OBS_ENV_STATE: tuple(env.observation_space["environment_state"].shape),
                ACTION: tuple(env.action_space.shape),
            },
            available_cameras=tuple(env.available_cameras),
        )
    finally:
        env.close()
    unknown = [c for c in cams.cameras if c not in setup.available_cameras]
    if unknown:
        raise EvalError(
            f"the policy reads camera(s) {', '.join(unknown)}, which task {spec.name!r} on "
            f"{spec.embodiment!r} does not have (cameras: {', '.join(setup.available_cameras)})"
        )
    return setup


def _vector_env(setup: _EnvSetup, n_envs: int, use_async: bool):
    """``n_envs`` copies of the env (worker processes with ``use_async``), auto-reset in the same step."""
    import gymnasium as gym

    from bimanual.lerobot_env import make_sim_env
    from sim_tasks import gym_id

    length = setup.episode_length
    kwargs = {
        **setup.cams.env_kwargs(),
        "embodiment": setup.spec.embodiment,
        "max_episode_steps": length,
        # the task's own length too: the env truncates there, and tasks whose success needs a full
        # episode (walking) judge it by that length
        "task_options": {**setup.spec.options, "episode_steps": length},
    }
    factory = functools.partial(make_sim_env, gym_id(setup.spec.name), kwargs)
    mode = gym.vector.AutoresetMode.SAME_STEP
    if use_async and n_envs > 1:
        return gym.vector.AsyncVectorEnv([factory] * n_envs, context="forkserver", autoreset_mode=mode)
    return gym.vector.SyncVectorEnv([factory] * n_envs, autoreset_mode=mode)


def _check_policy_fits(pcfg, setup: _EnvSetup, trained: TaskSpec | None) -> None:
    """EvalError naming both tasks and shapes when the policy's features are not the env's."""
    inputs = pcfg.input_features
    pairs = [(k, tuple(inputs[k].shape)) for k in (OBS_STATE, OBS_ENV_STATE) if k in inputs]
    pairs.append((ACTION, tuple(pcfg.output_features[ACTION].shape)))
    spec = setup.spec
    for key, have in pairs:
        want = setup.shapes[key]
        if have != want:
            origin = f"trained on {trained.name!r} ({trained.embodiment})" if trained else "in the checkpoint"
            raise EvalError(
                f"the policy {origin} has {key} of shape {have}, task {spec.name!r} ({spec.embodiment}) "
                f"gives {want}; evaluate it on the task it was trained on"
            )


# ----- who acts -----


class _ChunkTimer:
    """Times the policy's ``predict_action_chunk`` calls (the steps where it runs its network)."""

    def __init__(self, policy) -> None:
        self.samples: list[float] = []
        inner = policy.predict_action_chunk

        def timed(*args, **kwargs):
            t = time.perf_counter()
            out = inner(*args, **kwargs)
            self.samples.append(time.perf_counter() - t)
            return out

        policy.predict_action_chunk = timed


class _PolicyActor:
    """A lerobot policy acting on a whole batch of envs at once."""

    def __init__(self, policy, pre, post) -> None:
        self.policy, self.pre, self.post = policy, pre, post
        self.timer = _ChunkTimer(policy)
        self.step_times: list[float] = []

    @property
    def chunk_times(self) -> list[float] | None:
        return self.timer.samples

    def reset(self, vec, seed: int) -> None:
        import torch

        self.policy.reset()
        torch.manual_seed(seed)  # diffusion sampling noise: same seeds, same rollouts, on any worker

    def act(self, obs: dict[str, Any], vec, active: np.ndarray) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation

        batch = preprocess_observation(obs)
        batch["task"] = list(vec.call("task_description"))
        batch = self.pre(batch)
        t = time.perf_counter()
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        self.step_times.append(time.perf_counter() - t)
        return self.post(action).to("cpu").numpy()


def _sub_obs(obs: Any, i: int) -> Any:
    """Env ``i``'s observation out of a vector env's batched one."""
    if isinstance(obs, dict):
        return {k: _sub_obs(v, i) for k, v in obs.items()}
    return obs[i]


class _ExpertActor:
    """One scripted expert per env (it plans from its env's state, so the envs run in this process)."""

    chunk_times = None  # an expert predicts no chunks

    def __init__(self, expert_cls: type) -> None:
        self.expert_cls = expert_cls
        self.experts: list[Any] = []
        self.last: list[np.ndarray | None] = []
        self.step_times: list[float] = []

    def reset(self, vec, seed: int) -> None:
        self.experts = []
        for sub in vec.envs:
            env = sub.unwrapped
            expert = self.expert_cls(env)
            expert.reset(env.np_random)  # right after the env's reset, as the recorder does
            self.experts.append(expert)
        self.last = [None] * len(self.experts)

    def act(self, obs: dict[str, Any], vec, active: np.ndarray) -> np.ndarray:
        t = time.perf_counter()
        for i, expert in enumerate(self.experts):
            # an env whose episode ended was auto-reset: hold its last action instead of asking an
            # expert whose plan belongs to the finished episode
            if active[i] or self.last[i] is None:
                self.last[i] = np.asarray(expert.act(_sub_obs(obs, i)))
        self.step_times.append(time.perf_counter() - t)
        return np.stack(self.last)


class _MixedActor:
    """The policy on every action except ``index``, which the task's expert drives (in the same envs)."""

    def __init__(self, policy: _PolicyActor, expert: _ExpertActor, index: np.ndarray) -> None:
        self.policy, self.expert, self.index = policy, expert, index
        self.step_times = policy.step_times

    @property
    def chunk_times(self) -> list[float] | None:
        return self.policy.chunk_times

    def reset(self, vec, seed: int) -> None:
        self.policy.reset(vec, seed)
        self.expert.reset(vec, seed)

    def act(self, obs: dict[str, Any], vec, active: np.ndarray) -> np.ndarray:
        action = np.array(self.policy.act(obs, vec, active), copy=True)
        action[:, self.index] = self.expert.act(obs, vec, active)[:, self.index]
        return action


def expert_action_index(spec: TaskSpec, group: str) -> np.ndarray:
    """Indices of the robot's action group ``group`` (EvalError naming the groups it has)."""
    from sim_tasks.registry import EMBODIMENTS

    groups = EMBODIMENTS.get(spec.embodiment)().action_groups()
    if group not in groups:
        raise EvalError(
            f"--expert_actions: robot {spec.embodiment!r} has no action group {group!r} "
            f"(it has: {', '.join(sorted(groups))})"
        )
    return groups[group]


def _policy_actor(policy, pre, post, spec: TaskSpec, expert_actions: str | None):
    actor = _PolicyActor(policy, pre, post)
    if expert_actions is None:
        return actor
    from sim_tasks.registry import expert_for

    expert = _ExpertActor(expert_for(spec.name, spec.embodiment))
    return _MixedActor(actor, expert, expert_action_index(spec, expert_actions))


# ----- the episode loop and the result, shared by policies and experts -----


def _render_first(vec) -> np.ndarray:
    """A frame of env 0 (only env 0 renders in-process; worker processes are asked all at once)."""
    import gymnasium as gym

    if isinstance(vec, gym.vector.SyncVectorEnv):
        return vec.envs[0].render()
    return vec.call("render")[0]


def _episode_batch(
    vec, actor, seeds: list[int], n: int, episode_length: int, record: bool
) -> tuple[list[dict[str, Any]], list[np.ndarray]]:
    """One batch: the envs reset with ``seeds`` (one each) and run until every episode ended or
    ``episode_length`` steps; the records of the first ``n`` episodes, and env 0's frames if ``record``."""
    n_envs = len(seeds)
    obs, info = vec.reset(seed=seeds)
    actor.reset(vec, seeds[0])
    done = np.zeros(n_envs, dtype=bool)
    success = np.zeros(n_envs, dtype=bool)
    steps = np.zeros(n_envs, dtype=int)
    final: list[dict[str, Any] | None] = [None] * n_envs
    frames: list[np.ndarray] = []
    for _ in range(episode_length):
        action = actor.act(obs, vec, ~done)
        if not np.all(np.isfinite(action)):
            raise EvalError("the policy produced NaN or inf actions")
        obs, _, terminated, truncated, info = vec.step(action)
        if record and not done[0]:
            frames.append(_render_first(vec))
        ended = (terminated | truncated) & ~done
        step_info = info.get("final_info", info) if np.any(ended) else info
        is_succ = np.asarray(info.get("is_success", np.zeros(n_envs, bool)), dtype=bool)
        if "final_info" in info:
            fin = np.asarray(info["final_info"].get("is_success", np.zeros(n_envs, bool)), dtype=bool)
            is_succ = is_succ | (fin & ended)
        success |= is_succ & ~done
        steps += ~done
        for i in np.flatnonzero(ended):
            final[i] = _env_info(step_info, i)
        done |= ended
        if done.all():
            break
    for i in range(n_envs):
        if final[i] is None:
            final[i] = _env_info(info, i)
    records = [episode_record(final[i] or {}, seeds[i], bool(success[i]), int(steps[i])) for i in range(n)]
    return records, frames


def _save_video(out_dir: Path, index: int, seed: int, frames: list[np.ndarray], fps: int) -> str:
    """Episode ``index`` (its place in the run) as an mp4 under ``out_dir/videos``; the path relative to
    ``out_dir``."""
    path = out_dir / "videos" / f"episode_{index:04d}_seed_{seed}.mp4"
    write_video(path, frames, fps)
    return str(path.relative_to(out_dir))


def _rollouts(
    vec, actor, cfg: EvalConfig, setup: _EnvSetup, out_dir: Path, n_envs: int, desc: str, progress: bool
) -> tuple[list[dict[str, Any]], list[str]]:
    """``cfg.n_episodes`` episodes in batches of ``n_envs``: one record per episode, and video paths."""
    from tqdm import tqdm

    episodes: list[dict[str, Any]] = []
    videos: list[str] = []
    bar = tqdm(total=cfg.n_episodes, desc=desc, unit="ep", disable=not progress)
    try:
        for batch_start in range(0, cfg.n_episodes, n_envs):
            n = min(n_envs, cfg.n_episodes - batch_start)
            seeds = [cfg.seed_start + batch_start + i for i in range(n_envs)]
            record = len(videos) < cfg.videos
            records, frames = _episode_batch(vec, actor, seeds, n, setup.episode_length, record)
            episodes += records
            if record and frames:
                videos.append(_save_video(out_dir, batch_start, seeds[0], frames, setup.fps))
            bar.update(n)
            bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.0%}")
    finally:
        bar.close()
        vec.close()
    return episodes, videos


# ----- the same episodes as Ray tasks -----


@dataclass
class _EvalWorker:
    """What one worker process builds once for the evaluation it serves (see ``worker_state``)."""

    setup: _EnvSetup
    actor: Any
    vec: Any
    device: str


def _build_worker(payload: dict[str, Any]) -> _EvalWorker:
    from bimanual.record_worker import _quiet_worker

    _quiet_worker()
    set_torch_threads(payload["threads"])
    spec = TaskSpec(payload["task"], payload["embodiment"], dict(payload["task_options"]))
    cams = CameraSetup.parse(payload["cameras"], payload["image_size"])
    setup = _probe(spec, cams, payload["episode_length"])
    if payload["policy"] is None:
        from sim_tasks.registry import expert_for

        actor, device = _ExpertActor(expert_for(spec.name, spec.embodiment)), "cpu"
    else:
        device = payload["device"] or best_device()
        coeff = payload["temporal_ensemble_coeff"]
        policy, pre, post, _ = load_policy(Path(payload["policy"]), device, coeff, payload.get("trace", True))
        actor = _policy_actor(policy, pre, post, spec, payload.get("expert_actions"))
    return _EvalWorker(setup, actor, _vector_env(setup, 1, False), device)


def _drain(samples: list[float] | None) -> list[float] | None:
    """The latencies gathered so far, and an empty list for the next episode."""
    if samples is None:
        return None
    out = list(samples)
    samples.clear()
    return out


def eval_episode(payload: dict[str, Any], seed: int) -> dict[str, Any]:
    """One evaluation episode on a worker: ``episode`` (its ``eval_info.json`` row), ``step_s`` and
    ``chunk_s`` (latencies, s; ``chunk_s`` None for an expert), ``video`` (its path relative to the
    output directory, where the worker wrote it, or None) and ``device``.

    ``payload`` (JSON) names the task, the observation setup, the policy or the expert, the output
    directory and the seeds to film; the env and the actor are built once per worker process.
    """
    from bimanual.executors import worker_state

    w = worker_state(json.dumps(payload, sort_keys=True), lambda: _build_worker(payload))
    record = seed in payload["video_seeds"]
    (row,), frames = _episode_batch(w.vec, w.actor, [seed], 1, w.setup.episode_length, record)
    video = None
    if record and frames:
        index = seed - payload["seed_start"]
        video = _save_video(Path(payload["output_dir"]), index, seed, frames, w.setup.fps)
    step_s, chunk_s = _drain(w.actor.step_times), _drain(w.actor.chunk_times)
    return {"episode": row, "step_s": step_s, "chunk_s": chunk_s, "video": video, "device": w.device}


def _check_visible(ex, out_dir: Path, readable: list[tuple[Path, str]]) -> None:
    """ExecutorError unless every Ray node sees ``out_dir`` (where workers write videos) and ``readable``;
    leaves ``out_dir`` as it was (a probe directory inside it comes and goes)."""
    probe = out_dir / ".ray-check"
    try:
        ex.check_shared(probe, flag="--output_dir", readable=readable)
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def _ray_rollouts(
    cfg: EvalConfig, setup: _EnvSetup, worker: dict[str, Any], desc: str, progress: bool
) -> tuple[list[dict[str, Any]], list[str], dict[str, Any], dict[str, Any]]:
    """The episodes as Ray tasks: records, video paths, latency and the executor's section of the result.

    Ray is started (or joined) and the output directory's visibility checked before anything is
    written; an output directory this run created is removed again when it fails.
    """
    from tqdm import tqdm

    from bimanual.executors import ExecutorError, make_executor

    out_dir = Path(cfg.output_dir).resolve()
    created = not out_dir.exists()
    seeds = [cfg.seed_start + i for i in range(cfg.n_episodes)]
    spec = setup.spec
    payload = {
        **worker,
        "task": spec.name,
        "embodiment": spec.embodiment,
        "task_options": dict(spec.options),
        "cameras": list(setup.cams.cameras),
        "image_size": list(setup.cams.size.hw) if setup.cams.size else None,
        "episode_length": setup.episode_length,
        "threads": cfg.threads,
        "output_dir": str(out_dir),
        "seed_start": cfg.seed_start,
        "video_seeds": seeds[: cfg.videos],
    }
    readable = [(Path(worker["policy"]), "--policy.path")] if worker["policy"] else []
    outcomes: list[bool] = []

    def arrived(_seed: int, row: dict[str, Any]) -> None:
        outcomes.append(row["episode"]["success"])
        bar.update(1)
        bar.set_postfix(success=f"{np.mean(outcomes):.0%}")

    try:
        with make_executor(cfg.executor, cfg.ray_address) as ex:
            workers, _ = ex.start(cfg.batch_size, cfg.n_episodes)
            _check_visible(ex, out_dir, readable)
            # the bar only once the checks passed: a bad address prints one line, no bar
            with tqdm(total=cfg.n_episodes, desc=desc, unit="ep", disable=not progress) as bar:
                rows = ex.map_seeds(eval_episode, payload, seeds, on_row=arrived)
            nodes = [n.to_dict() for n in ex.nodes()]
    except ExecutorError as exc:
        if created:  # nothing of this run stays behind (videos of episodes that finished)
            shutil.rmtree(out_dir, ignore_errors=True)
        raise EvalError(str(exc)) from None
    latency: dict[str, Any] = {"per_step": percentiles_ms([t for r in rows for t in r["step_s"]])}
    if rows[0]["chunk_s"] is not None:
        latency["per_chunk"] = percentiles_ms([t for r in rows for t in r["chunk_s"]])
    latency.update(batch_size=1, device=",".join(sorted({r["device"] for r in rows})))
    section = {"name": cfg.executor, "address": cfg.ray_address, "workers": workers, "nodes": nodes}
    return [r["episode"] for r in rows], [r["video"] for r in rows if r["video"]], latency, section


def _run(
    cfg: EvalConfig,
    setup: _EnvSetup,
    actor,
    policy_info: dict[str, Any],
    device: str,
    train_meta: TrainMeta | None,
    progress: bool,
    worker: dict[str, Any],
) -> dict[str, Any]:
    """Roll ``actor`` out on the evaluation seeds and write ``eval_info.json``; returns its content.

    With ``cfg.executor == "ray"`` Ray workers build their own actor from ``worker`` (``policy``: the
    checkpoint's model directory or None for the expert, ``device``, ``temporal_ensemble_coeff``).
    """
    desc = f"eval {setup.spec.name}" + (" expert" if policy_info["type"] == "expert" else "")
    out_dir = Path(cfg.output_dir)
    extra: dict[str, Any] = {}
    if cfg.executor == "ray":
        episodes, videos, latency, extra["executor"] = _ray_rollouts(cfg, setup, worker, desc, progress)
    else:
        n_envs = min(cfg.batch_size, cfg.n_episodes)
        try:
            vec = _vector_env(setup, n_envs, cfg.async_envs)
        except (KeyError, ValueError) as exc:
            raise EvalError(str(exc).strip("'\"")) from None
        out_dir.mkdir(parents=True, exist_ok=True)
        episodes, videos = _rollouts(vec, actor, cfg, setup, out_dir, n_envs, desc, progress)
        latency = {"per_step": percentiles_ms(actor.step_times)}
        if actor.chunk_times is not None:
            latency["per_chunk"] = percentiles_ms(actor.chunk_times)
        latency.update(batch_size=n_envs, device=device)
    info = EvalInfo(
        task=setup.spec,
        policy=policy_info,
        overall=summarize(episodes),
        latency_ms=latency,
        seeds=[cfg.seed_start, cfg.seed_start + cfg.n_episodes - 1],
        train=train_meta.to_dict() if train_meta is not None else {},
        videos=videos,
        episodes=episodes,
        extra=extra,
    )
    info.write(out_dir)
    return info.to_dict()


def evaluate(cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Evaluate the policy at ``cfg.policy_path``: writes ``output_dir/eval_info.json``, returns it."""
    cfg.validate()
    if cfg.policy_path is None:
        raise EvalError("give --policy.path=DIR (or evaluate the scripted expert with --expert)")
    ckpt, train_meta = Checkpoint.open(cfg.policy_path, EvalError)
    trained = train_meta.task if train_meta is not None else None
    name = cfg.task or (trained.name if trained else None)
    if name is None:
        raise EvalError("the checkpoint does not say its task; pass --task=NAME")
    same_task = trained is not None and name == trained.name
    # --task_options changes fields of the variant the demos were recorded with (on their task)
    options = merge_options(trained.options if same_task else {}, cfg.options())
    try:
        spec = TaskSpec.resolve(name, cfg.embodiment or (trained.embodiment if same_task else None), options)
    except ArtifactError as exc:
        raise EvalError(str(exc)) from None
    if cfg.expert_actions is not None:
        expert_action_index(spec, cfg.expert_actions)  # a bad group fails before the policy loads
    set_torch_threads(cfg.threads)
    device = cfg.device or best_device()
    policy, pre, post, pcfg = load_policy(ckpt.model_dir, device, cfg.temporal_ensemble_coeff, cfg.trace)
    try:
        cams = CameraSetup.from_policy_features(pcfg.input_features)
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    setup = _probe(spec, cams, cfg.episode_length)
    _check_policy_fits(pcfg, setup, trained)
    policy_info = {
        "type": pcfg.type,
        "path": str(ckpt.model_dir),
        "obs_mode": train_meta.obs_mode if train_meta else ("pixels" if cams.cameras else "state"),
        "temporal_ensemble_coeff": cfg.temporal_ensemble_coeff,
        "expert_actions": cfg.expert_actions,
        "trace": cfg.trace,
    }
    worker = {
        "policy": str(ckpt.model_dir),
        "device": cfg.device,
        "temporal_ensemble_coeff": cfg.temporal_ensemble_coeff,
        "expert_actions": cfg.expert_actions,
        "trace": cfg.trace,
    }
    actor = _policy_actor(policy, pre, post, spec, cfg.expert_actions)
    return _run(cfg, setup, actor, policy_info, device, train_meta, progress, worker)


def evaluate_expert(cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """The task's scripted expert on the evaluation seeds, written like a policy's ``eval_info.json``.

    The baseline row of a report: same seeds, episode loop, metrics, failure tags and videos as
    ``evaluate``; ``policy_path`` is ignored, ``task`` is required; ``embodiment`` picks the robot
    (default: the task's first), its expert from ``sim_tasks.registry.expert_for``. Latency is the
    experts' ``act`` time per step; there is no per-chunk latency.
    """
    from sim_tasks.registry import expert_for

    cfg.validate()
    if cfg.task is None:
        raise EvalError("--expert needs --task=NAME")
    if cfg.async_envs and min(cfg.batch_size, cfg.n_episodes) > 1:
        raise EvalError("--async_envs is for policies: a scripted expert plans from its env in this process")
    try:
        spec = TaskSpec.resolve(cfg.task, cfg.embodiment, merge_options({}, cfg.options()))
        expert_cls = expert_for(spec.name, spec.embodiment)
    except (ArtifactError, KeyError) as exc:
        raise EvalError(str(exc).strip("'\"")) from None
    setup = _probe(spec, CameraSetup(), cfg.episode_length)
    policy_info = {
        "type": "expert",
        "path": None,
        "obs_mode": "privileged",
        "temporal_ensemble_coeff": None,
        "expert_actions": None,
    }
    worker = {"policy": None, "device": "cpu", "temporal_ensemble_coeff": None, "expert_actions": None}
    return _run(cfg, setup, _ExpertActor(expert_cls), policy_info, "cpu", None, progress, worker)


def _env_info(info: dict[str, Any], i: int) -> dict[str, Any]:
    """The info of sub-env ``i`` from a vector env's batched info dict."""
    out: dict[str, Any] = {}
    for key, val in info.items():
        if key.startswith("_") or key in ("final_info", "final_obs"):
            continue
        mask = info.get(f"_{key}")
        if mask is not None and not bool(np.asarray(mask)[i]):
            continue
        if isinstance(val, dict):
            out[key] = _env_info(val, i)
        else:
            try:
                out[key] = val[i]
            except (IndexError, TypeError, KeyError):
                continue
    return out
