"""A PPO run (``bimanual-ppo``): rsl-rl's ``OnPolicyRunner`` on a :class:`~bimanual.rl.vec_env.SimVecEnv`.

Starting points: a ``closed_loop`` checkpoint (``policy_path``; the actor is that policy, see
:mod:`bimanual.rl.models`) or, with a preset whose ``actor.type`` is ``mlp`` or ``rnn``, rsl-rl's own
networks from scratch (``parkour_ppo.yaml``: an LSTM actor-critic).

The output directory (``OUT``) is built in ``OUT.tmp`` and renamed when the run ends, so ``OUT`` is either
absent or complete:

- ``ppo.json``: the run's settings (preset included) and, at the end, its summary;
- ``ppo_log.jsonl``: one row per iteration (env steps, mean reward per step, finished episodes with their
  mean return, length, falls and blow-ups, collection / update time, steps/s, losses, action std);
- ``checkpoints/NNNNNN/ppo_state.pt`` every ``save_interval`` iterations and at the end (rsl-rl's
  ``runner.save``: actor, critic, optimizer, iteration), ``checkpoints/last`` -> the latest;
- from a ``closed_loop`` start, also ``checkpoints/NNNNNN/pretrained_model``: the fine-tuned policy as a
  lerobot checkpoint (the source's processors and config, the new weights) and ``bimanual_train.json`` (the
  source run's, with a ``ppo`` section), so ``bimanual-eval --policy.path=OUT`` evaluates it.

A run killed midway leaves ``OUT.tmp``; the same command again resumes from its last checkpoint (the settings
must match; ``iterations`` may grow). The envs restart from fresh episodes, so a resumed run is not
bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bimanual.artifacts import ArtifactError, Checkpoint, TaskSpec, TrainMeta
from bimanual.constants import CHECKPOINTS_DIR, LAST_CHECKPOINT, PRETRAINED_MODEL_DIR
from bimanual.errors import StageError

RUN_FILE = "ppo.json"
LOG_FILE = "ppo_log.jsonl"
STATE_FILE = "ppo_state.pt"
ACTOR_TYPES = ("closed_loop", "mlp", "rnn")
CRITIC_TYPES = ("mlp", "rnn")
#: settings that must agree for a rerun to resume an interrupted run
RESUME_KEYS = ("policy_path", "task", "preset", "num_envs", "seed")


def _network() -> dict[str, Any]:
    """The actor's and the critic's network defaults (the issue's [512, 256, 128], an LSTM when recurrent)."""
    return {
        "hidden_dims": [512, 256, 128],
        "activation": "elu",
        "obs_normalization": True,
        "rnn_type": "lstm",
        "rnn_hidden_dim": 256,
        "rnn_num_layers": 1,
    }


#: every preset key and its default; a preset overrides some of them (configs/rl/*.yaml)
PRESET_DEFAULTS: dict[str, Any] = {
    "task": None,
    "num_steps_per_env": 24,
    "save_interval": 50,
    "env": {"task_options": {}, "episode_steps": None, "action_scale": 0.25, "reward_scale": 1.0},
    "actor": {
        "type": "closed_loop",
        "init_std": 0.1,
        "learn_std": False,
        "std_type": "log",
        "history": 1,
        **_network(),
    },
    "critic": {"type": "mlp", **_network()},
    "algorithm": {
        "learning_rate": 1e-4,
        "num_learning_epochs": 5,
        "num_mini_batches": 4,
        "clip_param": 0.2,
        "entropy_coef": 0.01,
        "value_loss_coef": 1.0,
        "max_grad_norm": 1.0,
        "gamma": 0.99,
        "lam": 0.95,
        "schedule": "fixed",
        "desired_kl": 0.01,
        "use_clipped_value_loss": True,
        "bc_coef": 0.0,
        "critic_warmup_iterations": 0,
    },
}


class PPOError(StageError):
    """A bad request (one line, exit code 2) or a run that failed midway (``exit_code`` 1)."""


@dataclass
class PPORunConfig:
    """One ``bimanual-ppo`` run (the CLI's flags)."""

    output_dir: Path
    iterations: int
    policy_path: Path | None = None
    task: str | None = None
    config: Path | None = None
    num_envs: int = 4
    device: str = "cpu"
    seed: int = 0
    threads: int | None = None
    async_envs: bool = False
    save_interval: int | None = None
    #: stop after the iteration that passes this wall time (the run still ends complete)
    max_minutes: float | None = None

    def validate(self) -> None:
        for name, value in (("--iterations", self.iterations), ("--num_envs", self.num_envs)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PPOError(f"{name} must be an integer >= 1, got {value!r}")
        if self.save_interval is not None and self.save_interval < 1:
            raise PPOError(f"--save_interval must be >= 1, got {self.save_interval}")
        if self.threads is not None and self.threads < 1:
            raise PPOError(f"--threads must be >= 1, got {self.threads}")
        if self.seed < 0:
            raise PPOError(f"--seed must be >= 0, got {self.seed}")
        if self.max_minutes is not None and not (math.isfinite(self.max_minutes) and self.max_minutes > 0):
            raise PPOError(f"--max_minutes must be a positive number, got {self.max_minutes}")
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise PPOError(f"--device must be cpu, cuda or cuda:N, got {self.device!r}")
        if self.device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise PPOError(f"--device {self.device}: no CUDA device is available here")
        out = Path(self.output_dir)
        if out.exists():
            raise PPOError(f"--output_dir {out} already exists; choose a new directory")
        from bimanual.paths import check_writable

        check_writable(out, "--output_dir", PPOError)


# ---------------------------------------------------------------------------------------------
# presets
# ---------------------------------------------------------------------------------------------


def _merge(base: dict[str, Any], over: dict[str, Any], where: str) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if key not in base:
            raise PPOError(f"{where}: unknown key {key!r} (known: {', '.join(base)})")
        if isinstance(base[key], dict) and key != "task_options":
            if not isinstance(value, dict):
                raise PPOError(f"{where}: {key!r} must be a mapping")
            out[key] = _merge(base[key], value, f"{where}.{key}")
        else:
            out[key] = value
    return out


def load_preset(path: Path | None) -> dict[str, Any]:
    """The preset at ``path`` over ``PRESET_DEFAULTS`` (None: the defaults); PPOError for a bad file."""
    import yaml

    if path is None:
        return copy.deepcopy(PRESET_DEFAULTS)
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise PPOError(f"--config {path}: cannot read it ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise PPOError(f"--config {path}: must be a mapping")
    preset = _merge(PRESET_DEFAULTS, data, str(path))
    if preset["actor"]["type"] not in ACTOR_TYPES:
        raise PPOError(f"{path}: actor.type must be one of {', '.join(ACTOR_TYPES)}")
    if preset["critic"]["type"] not in CRITIC_TYPES:
        raise PPOError(f"{path}: critic.type must be one of {', '.join(CRITIC_TYPES)}")
    for key in ("num_steps_per_env", "save_interval"):
        if not isinstance(preset[key], int) or preset[key] < 1:
            raise PPOError(f"{path}: {key} must be an integer >= 1")
    if not isinstance(preset["env"]["task_options"], dict):
        raise PPOError(f"{path}: env.task_options must be a mapping")
    return preset


# ---------------------------------------------------------------------------------------------
# the rsl-rl configuration
# ---------------------------------------------------------------------------------------------


def _distribution(a: dict[str, Any]) -> dict[str, Any]:
    return {
        "class_name": "rsl_rl.modules.distribution:GaussianDistribution",
        "init_std": float(a["init_std"]),
        "std_type": a["std_type"],
        "learn_std": bool(a["learn_std"]),
    }


def _network(section: dict[str, Any], with_distribution: bool) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "class_name": "rsl_rl.models:RNNModel" if section["type"] == "rnn" else "rsl_rl.models:MLPModel",
        "hidden_dims": list(section["hidden_dims"]),
        "activation": section["activation"],
        "obs_normalization": bool(section["obs_normalization"]),
    }
    if section["type"] == "rnn":
        cfg.update(
            rnn_type=section["rnn_type"],
            rnn_hidden_dim=int(section["rnn_hidden_dim"]),
            rnn_num_layers=int(section["rnn_num_layers"]),
        )
    if with_distribution:
        cfg["distribution_cfg"] = _distribution(section)
    return cfg


def rsl_rl_config(preset: dict[str, Any], model_dir: Path | None) -> dict[str, Any]:
    """The ``train_cfg`` dict of ``OnPolicyRunner`` for a preset (and the ``closed_loop`` source)."""
    from bimanual.rl.models import ACTOR_CLASS, ALGORITHM_CLASS
    from bimanual.rl.vec_env import POLICY_GROUP

    a = preset["actor"]
    if a["type"] == "closed_loop":
        actor = {
            "class_name": ACTOR_CLASS,
            "policy_path": str(model_dir),
            "init_std": float(a["init_std"]),
            "learn_std": bool(a["learn_std"]),
            "std_type": a["std_type"],
        }
    else:
        actor = _network(a, with_distribution=True)
    return {
        "num_steps_per_env": preset["num_steps_per_env"],
        "save_interval": preset["save_interval"],
        "obs_groups": {"actor": [POLICY_GROUP], "critic": [POLICY_GROUP]},
        "algorithm": {"class_name": ALGORITHM_CLASS, **preset["algorithm"]},
        "actor": actor,
        "critic": _network(preset["critic"], with_distribution=False),
        "check_for_nan": True,
    }


# ---------------------------------------------------------------------------------------------
# what the run starts from
# ---------------------------------------------------------------------------------------------


@dataclass
class _Start:
    spec: TaskSpec
    preset: dict[str, Any]
    checkpoint: Checkpoint | None
    source_meta: TrainMeta | None
    history: int
    action_offset: np.ndarray | None
    action_scale: np.ndarray | None


def check_start(cfg: PPORunConfig) -> _Start:
    """Everything a run needs that can be checked before any env is built or file written."""
    cfg.validate()
    preset = load_preset(cfg.config)
    from sim_tasks import TASKS

    for name in (cfg.task, preset["task"]):
        if name is not None and name not in TASKS:
            raise PPOError(f"unknown task {name!r} (known: {', '.join(TASKS.names())})")
    from_policy = preset["actor"]["type"] == "closed_loop"
    if from_policy and cfg.policy_path is None:
        raise PPOError(
            "give --policy.path=RUN (a closed_loop checkpoint), or a preset with actor.type mlp|rnn"
        )
    if not from_policy and cfg.policy_path is not None:
        raise PPOError(
            f"the preset trains actor.type={preset['actor']['type']} from scratch; drop --policy.path"
        )
    ckpt = meta = None
    history, offset, scale = int(preset["actor"]["history"]), None, None
    trained: TaskSpec | None = None
    if from_policy:
        if preset["algorithm"]["bc_coef"] < 0:
            raise PPOError("algorithm.bc_coef must be >= 0")
        ckpt, meta = Checkpoint.open(cfg.policy_path, PPOError)
        if meta is None:
            raise PPOError(
                f"{cfg.policy_path}: no bimanual_train.json in its run dir (pass a bimanual-train or "
                "bimanual-dagger run), so its task is unknown"
            )
        trained = meta.task
        if cfg.task is not None and cfg.task != trained.name:
            raise PPOError(
                f"the checkpoint was trained on task {trained.name!r}, not {cfg.task!r}; "
                "fine-tune it on its task"
            )
        from bimanual.rl.models import PolicyLoadError, affine, load_closed_loop, norm_mode

        try:
            policy, stats = load_closed_loop(ckpt.model_dir)
        except PolicyLoadError as exc:
            raise PPOError(str(exc)) from None
        from bimanual.constants import ACTION

        n_act = policy.config.output_features[ACTION].shape[0]
        off, sc = affine(norm_mode(policy.config, "ACTION"), stats.get(ACTION), n_act, inverse=True)
        history, offset, scale = policy.config.n_obs_steps, off.double().numpy(), sc.double().numpy()
    elif preset["algorithm"]["bc_coef"] > 0:
        raise PPOError("algorithm.bc_coef > 0 needs a starting policy (actor.type closed_loop)")
    name = cfg.task or (trained.name if trained else None) or preset["task"]
    if name is None:
        raise PPOError("give --task=NAME (or a preset that names its task)")
    options = {**(trained.options if trained else {}), **preset["env"]["task_options"]}
    try:
        spec = TaskSpec.resolve(name, trained.embodiment if trained else None, options)
    except ArtifactError as exc:
        raise PPOError(str(exc)) from None
    return _Start(spec, preset, ckpt, meta, history, offset, scale)


def settings(cfg: PPORunConfig, start: _Start) -> dict[str, Any]:
    """What ``ppo.json`` records of the run (and what a resume compares)."""
    return {
        "policy_path": str(start.checkpoint.model_dir.resolve()) if start.checkpoint else None,
        "task": start.spec.to_dict(),
        "preset": start.preset,
        "config_file": str(Path(cfg.config).resolve()) if cfg.config else None,
        "num_envs": cfg.num_envs,
        "seed": cfg.seed,
        "iterations": cfg.iterations,
        "device": cfg.device,
        "async_envs": cfg.async_envs,
    }


# ---------------------------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------------------------


def export_closed_loop(actor, source_model_dir: Path, dest_model_dir: Path) -> None:
    """The actor's network as a lerobot ``closed_loop`` checkpoint in ``dest_model_dir``: the source's
    processors (normalization) and train config copied, its weights replaced (``save_pretrained``)."""
    from bimanual.rl.models import load_closed_loop

    tmp = dest_model_dir.with_name(dest_model_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(source_model_dir, tmp)
    policy, _ = load_closed_loop(source_model_dir)
    policy.load_state_dict(actor.policy_state_dict())
    policy.save_pretrained(tmp)
    tmp.rename(dest_model_dir)


def _link_last(checkpoints: Path, name: str) -> None:
    link = checkpoints / LAST_CHECKPOINT
    tmp = checkpoints / f".{LAST_CHECKPOINT}.tmp"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    tmp.symlink_to(name)
    os.replace(tmp, link)


def save_checkpoint(runner, work: Path, iteration: int, start: _Start) -> Path:
    """``checkpoints/NNNNNN`` (rsl-rl state, and a lerobot checkpoint from a closed_loop start); ``last``
    points at it once it is complete."""
    checkpoints = work / CHECKPOINTS_DIR
    name = f"{iteration:06d}"
    final = checkpoints / name
    part = checkpoints / f"{name}.part"
    shutil.rmtree(part, ignore_errors=True)
    part.mkdir(parents=True)
    runner.save(str(part / STATE_FILE))
    if start.checkpoint is not None:
        export_closed_loop(runner.alg.get_policy(), start.checkpoint.model_dir, part / PRETRAINED_MODEL_DIR)
    shutil.rmtree(final, ignore_errors=True)
    part.rename(final)
    _link_last(checkpoints, name)
    return final


def _last_saved(work: Path) -> tuple[int, Path] | None:
    last = work / CHECKPOINTS_DIR / LAST_CHECKPOINT
    if not (last / STATE_FILE).is_file():
        return None
    return int(last.resolve().name), last / STATE_FILE


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


def _row(
    it: int,
    episodes,
    reward_sum: float,
    steps: int,
    total_steps: int,
    wall: float,
    update_s: float,
    losses: dict[str, float],
    std: float,
) -> dict[str, Any]:
    n = len(episodes)

    def mean(values) -> float | None:
        return float(np.mean(values)) if n else None

    return {
        "iteration": it,
        "env_steps": total_steps,
        "mean_step_reward": reward_sum / max(steps, 1),
        "episodes": n,
        "mean_return": mean([e.ret for e in episodes]),
        "mean_length": mean([e.length for e in episodes]),
        "falls": sum(e.fallen for e in episodes),
        "physics_unstable": sum(e.physics_unstable for e in episodes),
        "successes": sum(e.success for e in episodes),
        "collect_s": round(wall - update_s, 4),
        "update_s": round(update_s, 4),
        "steps_per_s": steps / wall if wall > 0 else None,
        "action_std": std,
        "losses": {k: float(v) for k, v in losses.items()},
    }


def _timed_update(alg) -> dict[str, float]:
    """Wraps ``alg.update`` so each call records its wall time (the rest of an iteration collects)."""
    inner = alg.update
    record: dict[str, float] = {"s": 0.0}

    def update():
        t = time.perf_counter()
        out = inner()
        record["s"] = time.perf_counter() - t
        record["losses"] = out  # type: ignore[assignment]
        return out

    alg.update = update
    return record


def summarize_log(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals of a run's log: steps, episodes, falls and throughput."""
    if not rows:
        return {"iterations": 0}
    wall = sum(r["collect_s"] + r["update_s"] for r in rows)
    episodes = sum(r["episodes"] for r in rows)
    steps = rows[-1]["env_steps"]
    return {
        "iterations": rows[-1]["iteration"] + 1,
        "env_steps": steps,
        "episodes": episodes,
        "falls": sum(r["falls"] for r in rows),
        "physics_unstable": sum(r["physics_unstable"] for r in rows),
        "wall_s": wall,
        "steps_per_s": steps / wall if wall > 0 else None,
        "update_share": sum(r["update_s"] for r in rows) / wall if wall > 0 else None,
    }


def _prepare_work(work: Path, run_settings: dict[str, Any]) -> tuple[int, list[dict[str, Any]], Path | None]:
    """Create ``OUT.tmp`` or find the interrupted run in it: (first iteration, log rows, state to load)."""
    if not work.exists():
        work.mkdir(parents=True)
        (work / RUN_FILE).write_text(json.dumps({"settings": run_settings}, indent=1) + "\n")
        return 0, [], None
    try:
        old = json.loads((work / RUN_FILE).read_text())["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        raise PPOError(
            f"{work} holds something else than an interrupted bimanual-ppo run; remove it"
        ) from None
    diff = [k for k in RESUME_KEYS if old.get(k) != run_settings.get(k)]
    if diff:
        raise PPOError(f"{work} holds an interrupted run with other settings ({', '.join(diff)}); remove it")
    saved = _last_saved(work)
    if saved is None:
        shutil.rmtree(work)
        return _prepare_work(work, run_settings)
    done, state = saved
    rows = []
    log = work / LOG_FILE
    if log.is_file():
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        rows = [r for r in rows if r["iteration"] <= done]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    (work / RUN_FILE).write_text(json.dumps({"settings": run_settings}, indent=1) + "\n")
    return done + 1, rows, state


def run_ppo(cfg: PPORunConfig, log=print) -> dict[str, Any]:
    """Run PPO as ``cfg`` says; returns ``ppo.json``'s content (see the module docstring)."""
    start = check_start(cfg)
    from bimanual.runtime import set_torch_threads

    set_torch_threads(cfg.threads)
    import torch
    from rsl_rl.runners import OnPolicyRunner

    from bimanual.rl.vec_env import PPO_SEED_START, SimVecEnv

    torch.manual_seed(cfg.seed)
    preset = start.preset
    try:
        env = SimVecEnv(
            start.spec,
            cfg.num_envs,
            history=start.history,
            action_offset=start.action_offset,
            action_scale=start.action_scale,
            device=cfg.device,
            seed=PPO_SEED_START + cfg.seed * 10_000,
            async_envs=cfg.async_envs,
            episode_steps=preset["env"]["episode_steps"],
            reward_scale=float(preset["env"]["reward_scale"]),
        )
    except (KeyError, ValueError, TypeError) as exc:
        raise PPOError(str(exc).strip("'\"")) from None
    if start.checkpoint is None:  # from scratch: legged_gym's home pose + action_scale * a
        env.action_offset = env.home_action()
        env.action_scale[:] = float(preset["env"]["action_scale"])
    train_cfg = rsl_rl_config(preset, start.checkpoint.model_dir if start.checkpoint else None)
    out = Path(cfg.output_dir)
    work = out.with_name(out.name + ".tmp")
    models_txt = io.StringIO()
    try:
        with contextlib.redirect_stdout(models_txt):  # rsl-rl prints the models and observation sets
            runner = OnPolicyRunner(env, train_cfg, log_dir=None, device=cfg.device)
    except ValueError as exc:  # a policy that does not fit the env (PolicyLoadError is a ValueError)
        env.close()
        raise PPOError(str(exc).splitlines()[0]) from None
    run_settings = settings(cfg, start)
    try:
        first, rows, state = _prepare_work(work, run_settings)
    except PPOError:
        env.close()
        raise
    (work / "ppo_models.txt").write_text(models_txt.getvalue())
    if state is not None:
        runner.load(str(state), map_location=cfg.device)
        log(f"resuming {work} after iteration {first - 1}")
    upd = _timed_update(runner.alg)
    save_every = cfg.save_interval or preset["save_interval"]
    total_steps = rows[-1]["env_steps"] if rows else 0
    t_run = time.perf_counter()
    stopped_early = False
    it = first - 1
    try:
        with (work / LOG_FILE).open("a") as log_file:
            for it in range(first, cfg.iterations):
                runner.current_learning_iteration = it
                t = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):
                    runner.learn(1)
                wall = time.perf_counter() - t
                episodes, reward_sum, steps = env.pop_finished()
                total_steps += steps
                std = float(runner.alg.get_policy().output_std.detach().mean())
                row = _row(it, episodes, reward_sum, steps, total_steps, wall, upd["s"], upd["losses"], std)
                row["learning_rate"] = float(runner.alg.learning_rate)  # moves with schedule: adaptive
                rows.append(row)
                log_file.write(json.dumps(row) + "\n")
                log_file.flush()
                log(_progress(row, cfg.iterations))
                runner.current_learning_iteration = it + 1
                last = it == cfg.iterations - 1
                over = cfg.max_minutes is not None and time.perf_counter() - t_run > 60 * cfg.max_minutes
                if (it + 1) % save_every == 0 or last or over:
                    save_checkpoint(runner, work, it, start)
                if over and not last:
                    stopped_early = True
                    break
    except FloatingPointError as exc:
        raise PPOError(f"{exc}; {work} keeps the checkpoints so far", exit_code=1) from None
    finally:
        env.close()
    if _last_saved(work) is None or int((work / CHECKPOINTS_DIR / LAST_CHECKPOINT).resolve().name) != it:
        save_checkpoint(runner, work, it, start)
    summary = summarize_log(rows)
    summary["stopped_early"] = stopped_early
    result = {"settings": run_settings, "summary": summary}
    if start.checkpoint is not None and start.source_meta is not None:
        meta = copy.deepcopy(start.source_meta)
        meta.task = start.spec
        meta.extra = {
            **meta.extra,
            "ppo": {
                "source": run_settings["policy_path"],
                "iterations": summary["iterations"],
                "env_steps": summary["env_steps"],
            },
        }
        meta.write(work)
    (work / RUN_FILE).write_text(json.dumps(result, indent=1) + "\n")
    work.rename(out)
    return result


def _progress(row: dict[str, Any], total: int) -> str:
    ep = (
        f"{row['episodes']} ep, return {row['mean_return']:.1f}, len {row['mean_length']:.0f}, "
        f"falls {row['falls']}"
        if row["episodes"]
        else "no episode ended"
    )
    return (
        f"it {row['iteration'] + 1}/{total}: {row['env_steps']} steps, reward/step "
        f"{row['mean_step_reward']:.3f}, {ep}, {row['steps_per_s']:.0f} steps/s"
    )
