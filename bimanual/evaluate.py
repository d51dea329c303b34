"""bimanual-eval: roll a checkpoint out in its task's env and write ``eval_info.json`` (+ videos).

Seeds come from ``EVAL_SEED_START`` upwards, disjoint from recording seeds. Several envs run at
once (a gymnasium vector env, processes with ``async_envs``) and the policy acts on the whole batch.
Success of an episode: the env reported ``is_success`` at any step. The success rate comes with a
95% Wilson score interval; latency is measured around ``select_action`` (per step) and around the
policy's ``predict_action_chunk`` (per chunk, when the policy actually runs its network).
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.constants import EVAL_SEED_START, OBS_IMAGES

EVAL_INFO_FILE = "eval_info.json"


class EvalError(Exception):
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
    """One evaluation run."""

    policy_path: Path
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
    #: task config overrides as a JSON object; None: the ones the training demos were recorded with
    task_options: str | None = None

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
        out = Path(self.output_dir)
        if out.exists() and not out.is_dir():
            raise EvalError(f"--output_dir {out} exists and is not a directory")
        from bimanual.paths import check_writable

        check_writable(out, "--output_dir", EvalError)
        if (out / EVAL_INFO_FILE).exists():
            raise EvalError(f"--output_dir {out} already holds an {EVAL_INFO_FILE}; choose another directory")


def _observation_setup(policy_cfg) -> dict[str, Any]:
    """Env kwargs that produce what the policy was trained on (state or cameras at their size)."""
    cams, size = [], None
    for key, feat in policy_cfg.input_features.items():
        if key.startswith(OBS_IMAGES + "."):
            cams.append(key.split(".", 2)[2])
            size = (int(feat.shape[1]), int(feat.shape[2]))
    if cams:
        return {
            "obs_type": "pixels_agent_pos",
            "cameras": ",".join(cams),
            "image_height": size[0],
            "image_width": size[1],
        }
    return {"obs_type": "state"}


def load_policy(ckpt: Path, device: str, temporal_ensemble_coeff: float | None):
    """Policy + processors from a lerobot ``pretrained_model`` directory (offline)."""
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
    if temporal_ensemble_coeff is not None and cfg.type not in ("act", "act_sync"):
        raise EvalError(f"temporal ensembling applies to ACT policies, not {cfg.type!r}")
    cfg.pretrained_path = ckpt
    policy = get_policy_class(cfg.type).from_pretrained(ckpt, config=cfg)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=str(ckpt),
        preprocessor_overrides={"device_processor": {"device": device}},
    )
    return policy, pre, post, cfg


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


def evaluate(cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Run the evaluation; writes ``output_dir/eval_info.json`` and returns its content."""
    import torch
    from lerobot.envs.utils import preprocess_observation
    from tqdm import tqdm

    from bimanual.lerobot_env import BimanualEnvConfig
    from bimanual.train import checkpoint_dir, default_device, run_meta_for_checkpoint

    cfg.validate()
    try:
        ckpt = checkpoint_dir(Path(cfg.policy_path))
    except FileNotFoundError as exc:
        raise EvalError(str(exc)) from None
    train_meta = run_meta_for_checkpoint(ckpt)
    task = cfg.task or train_meta.get("task")
    if task is None:
        raise EvalError("the checkpoint does not say its task; pass --task=NAME")
    device = cfg.device or default_device()
    policy, pre, post, pcfg = load_policy(ckpt, device, cfg.temporal_ensemble_coeff)
    obs_setup = _observation_setup(pcfg)
    if cfg.task_options is not None:
        options_json = cfg.task_options
    elif cfg.task is None or cfg.task == train_meta.get("task"):
        options_json = json.dumps(train_meta.get("task_options") or {}, sort_keys=True)
    else:
        options_json = ""
    try:
        env_cfg = BimanualEnvConfig(
            task=task, episode_length=cfg.episode_length, task_options=options_json, **obs_setup
        )
    except (KeyError, ValueError) as exc:
        raise EvalError(str(exc).strip("'\"")) from None
    n_state = env_cfg.features["agent_pos"].shape
    want_state = pcfg.input_features.get("observation.state")
    if want_state is not None and tuple(want_state.shape) != tuple(n_state):
        raise EvalError(
            f"policy expects observation.state {tuple(want_state.shape)}, task {task!r} gives {n_state}"
        )
    if tuple(pcfg.output_features["action"].shape) != tuple(env_cfg.features["action"].shape):
        raise EvalError(
            f"policy actions {tuple(pcfg.output_features['action'].shape)} do not fit task {task!r}"
        )

    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed_start)  # diffusion sampling noise: same seeds, same rollouts
    n_envs = min(cfg.batch_size, cfg.n_episodes)
    vec = env_cfg.create_envs(n_envs, use_async_envs=cfg.async_envs)[env_cfg.type][0]
    timer = _ChunkTimer(policy)
    step_times: list[float] = []
    episodes: list[dict[str, Any]] = []
    videos: list[str] = []
    fps = env_cfg.fps
    max_steps = env_cfg.episode_length
    bar = tqdm(total=cfg.n_episodes, desc=f"eval {task}", unit="ep", disable=not progress)
    try:
        for batch_start in range(0, cfg.n_episodes, n_envs):
            n = min(n_envs, cfg.n_episodes - batch_start)
            seeds = [cfg.seed_start + batch_start + i for i in range(n_envs)]
            obs, info = vec.reset(seed=seeds)
            policy.reset()
            done = np.zeros(n_envs, dtype=bool)
            success = np.zeros(n_envs, dtype=bool)
            steps = np.zeros(n_envs, dtype=int)
            final: list[dict[str, Any] | None] = [None] * n_envs
            record = len(videos) < cfg.videos
            frames: list[np.ndarray] = []
            for _ in range(max_steps):
                batch = preprocess_observation(obs)
                batch["task"] = list(vec.call("task_description"))
                batch = pre(batch)
                t = time.perf_counter()
                with torch.inference_mode():
                    action = policy.select_action(batch)
                step_times.append(time.perf_counter() - t)
                action = post(action).to("cpu").numpy()
                if not np.all(np.isfinite(action)):
                    raise EvalError("the policy produced NaN or inf actions")
                obs, _, terminated, truncated, info = vec.step(action)
                if record and not done[0]:
                    frames.append(vec.call("render")[0])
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
            for i in range(n):
                episodes.append(episode_record(final[i] or {}, seeds[i], bool(success[i]), int(steps[i])))
            if record and frames:
                path = out_dir / "videos" / f"episode_{batch_start:04d}_seed_{seeds[0]}.mp4"
                write_video(path, frames, fps)
                videos.append(str(path.relative_to(out_dir)))
            bar.update(n)
            bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.0%}")
    finally:
        bar.close()
        vec.close()

    result = {
        "task": task,
        "task_options": env_cfg.task_options_dict,
        "policy": {
            "type": pcfg.type,
            "path": str(ckpt),
            "obs_mode": train_meta.get("obs_mode", "pixels" if obs_setup["obs_type"] != "state" else "state"),
            "temporal_ensemble_coeff": cfg.temporal_ensemble_coeff,
        },
        "overall": summarize(episodes),
        "latency_ms": {
            "per_step": percentiles_ms(step_times),
            "per_chunk": percentiles_ms(timer.samples),
            "batch_size": n_envs,
            "device": device,
        },
        "seeds": [cfg.seed_start, cfg.seed_start + cfg.n_episodes - 1],
        "train": train_meta,
        "videos": videos,
        "episodes": episodes,
    }
    (out_dir / EVAL_INFO_FILE).write_text(json.dumps(result, indent=1))
    return result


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


def evaluate_expert(cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """The task's scripted expert on the evaluation seeds, written like a policy's ``eval_info.json``.

    The baseline row of a report: same seeds, metrics, failure tags and videos as ``evaluate``;
    ``policy_path`` is ignored, ``task`` is required, latency is the expert's ``act`` time.
    """
    from tqdm import tqdm

    from sim_tasks import EXPERTS
    from sim_tasks.env import BimanualEnv

    cfg.validate()
    if cfg.task is None:
        raise EvalError("--expert needs --task=NAME")
    options = _parse_options(cfg.task_options)
    env_options = {**options, **({"episode_steps": cfg.episode_length} if cfg.episode_length else {})}
    try:
        expert_cls = EXPERTS.get(cfg.task)
        env = BimanualEnv(cfg.task, obs_type="state", task_options=env_options)
    except (KeyError, ValueError) as exc:
        raise EvalError(str(exc).strip("'\"")) from None
    max_steps = env.episode_steps
    fps = round(1.0 / env.control_dt)
    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes: list[dict[str, Any]] = []
    videos: list[str] = []
    act_times: list[float] = []
    bar = tqdm(total=cfg.n_episodes, desc=f"eval {cfg.task} expert", unit="ep", disable=not progress)
    try:
        for k in range(cfg.n_episodes):
            seed = cfg.seed_start + k
            obs, info = env.reset(seed=seed)
            expert = expert_cls(env)
            expert.reset(env.np_random)
            record = len(videos) < cfg.videos
            frames, success, steps = [], False, 0
            for _ in range(max_steps):
                t = time.perf_counter()
                action = expert.act(obs)
                act_times.append(time.perf_counter() - t)
                obs, _, terminated, truncated, info = env.step(action)
                steps += 1
                success |= bool(info["is_success"])
                if record:
                    frames.append(env.render())
                if terminated or truncated:
                    break
            episodes.append(episode_record(info, seed, success, steps))
            if record and frames:
                path = out_dir / "videos" / f"episode_{k:04d}_seed_{seed}.mp4"
                write_video(path, frames, fps)
                videos.append(str(path.relative_to(out_dir)))
            bar.update(1)
            bar.set_postfix(success=f"{np.mean([e['success'] for e in episodes]):.0%}")
    finally:
        bar.close()
        env.close()
    lat = percentiles_ms(act_times)
    result = {
        "task": cfg.task,
        "task_options": options,
        "policy": {"type": "expert", "path": None, "obs_mode": "privileged", "temporal_ensemble_coeff": None},
        "overall": summarize(episodes),
        "latency_ms": {"per_step": lat, "per_chunk": lat, "batch_size": 1, "device": "cpu"},
        "seeds": [cfg.seed_start, cfg.seed_start + cfg.n_episodes - 1],
        "train": {},
        "videos": videos,
        "episodes": episodes,
    }
    (out_dir / EVAL_INFO_FILE).write_text(json.dumps(result, indent=1))
    return result


def _parse_options(text: str | None) -> dict[str, Any]:
    if not text or not text.strip():
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise EvalError(f"--task_options must be a JSON object, got {text!r}") from None
    if not isinstance(value, dict):
        raise EvalError(f"--task_options must be a JSON object, got {text!r}")
    return value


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
